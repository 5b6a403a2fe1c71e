#!/usr/bin/env python3
"""The corpus that the extractor's defaults are judged on (docs/accuracy.md §8): rain from
sparse to very dense, over static and live backgrounds, 4 to 30 frames, each with its truth.

    python scripts/data/make_corpus.py CLEAN_DIR OUT_DIR

CLEAN_DIR is a folder of consecutive frames of a fixed camera without rain, with things
that move (8-bit sRGB PNGs, e.g. 120 frames of a traffic camera): the live backgrounds.
The static backgrounds are scikit-image's CC0 photographs, as in scripts/data/make_sample_data.py,
with its sensor noise. For each clip, OUT_DIR/<clip>/ gets frame_NNNN.png and
OUT_DIR/truth/<clip>/ the truth:
- alpha_NNNN.png (16-bit, α = value/65535) and truth.json, for every clip;
- background.png (16-bit sRGB of the linear background) for a static clip;
- for a live clip, clean_NNNN.png (the clean frame) and moving_NNNN.png (255 where the clean
  frame differs from the clean footage's temporal median: scripts/data/make_live_clips.py's rule),
  and background.png: the per-pixel temporal median of this clip's clean frames, which is
  the clip's static plate wherever no car passes (score it there: truth.json's
  `static_mask` names static.png, 255 where no frame of the clip moves).

The rain is scripts/data/make_sample_data.py's generator (OpenCV streaks, fixed seeds),
composited in linear light by docs/math.md §1's model; nothing of rainbake is used.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, for linear_io
sys.path.insert(0, str(Path(__file__).resolve().parent))  # scripts/data/, for its neighbours
import linear_io  # noqa: E402
import make_live_clips as mlc  # noqa: E402
import make_sample_data as msd  # noqa: E402

SPARSE = replace(msd.LIGHT, fresh_streaks=18)
LIGHT = replace(msd.LIGHT, fresh_streaks=60, length=(30.0, 90.0))
MEDIUM = replace(msd.HEAVY, persistent_drops=80, fresh_streaks=80)
HEAVY = msd.HEAVY
# About half to two thirds of the pixels wet in every frame: very dense rain.
DENSE = replace(msd.HEAVY, persistent_drops=200, fresh_streaks=150, length=(45.0, 110.0))
# The streak counts above are for 320×240; a larger frame gets as many per unit area.
BASE_AREA = 320 * 240

# (name, background: a scikit-image photo or "live:<first frame>", frames, rain, seed)
CLIPS = [
    ("static-sparse-20", "coffee", 20, SPARSE, 8101),
    ("static-light-30", "chelsea", 30, LIGHT, 8102),
    ("static-medium-10", "coffee", 10, MEDIUM, 8103),
    ("static-heavy-4", "chelsea", 4, HEAVY, 8104),
    ("static-dense-10", "chelsea", 10, DENSE, 8105),
    ("static-dense-20", "coffee", 20, DENSE, 8106),
    ("live-sparse-20", "live:24", 20, SPARSE, 8201),
    ("live-light-4", "live:60", 4, LIGHT, 8202),
    ("live-light-30", "live:70", 30, LIGHT, 8203),
    ("live-medium-10", "live:28", 10, MEDIUM, 8204),
    ("live-heavy-20", "live:40", 20, HEAVY, 8205),
    ("live-dense-10", "live:90", 10, DENSE, 8206),
]


def static_clip(out: Path, name: str, image: str, frames: int, rain, seed: int) -> str:
    msd.WIDTH, msd.HEIGHT = 320, 240
    msd.DATA = out
    p = replace(rain, name=name, image=image, frames=frames, seed=seed)
    stats = msd.make_clip(p)
    return f"{name}: {frames} frames, rain on {stats['alpha_coverage_mean']:.1%} of pixels"


def live_clip(out: Path, name: str, stack8, median8, first: int, frames: int, rain, seed):
    h, w = stack8.shape[1:3]
    msd.WIDTH, msd.HEIGHT = w, h
    if first + frames > len(stack8):
        raise SystemExit(f"{name} needs clean frames {first}..{first + frames - 1}")
    scale = w * h / BASE_AREA
    p = replace(rain, name=name, frames=frames, seed=seed,
                persistent_drops=round(rain.persistent_drops * scale),
                fresh_streaks=round(rain.fresh_streaks * scale))
    alphas = msd.make_alphas(p)
    C = np.round(np.array(p.rain_color) * 65535.0) / 65535.0
    clip_dir, truth_dir = out / name, out / "truth" / name
    msd.clear_dir(clip_dir, "*.png")
    msd.clear_dir(truth_dir, "*")
    clean_lin, still = [], np.ones((h, w), bool)
    for k, a in enumerate(alphas):
        b8 = stack8[first + k]
        frame8, moving, lin = mlc.rainy_frame(b8, a, C, median8)
        still &= moving == 0
        clean_lin.append(lin)
        mlc.write_frame(clip_dir, truth_dir, k + 1, frame8, a, moving, b8)
    plate = np.median(np.stack(clean_lin), axis=0)
    msd.write_png(truth_dir / "background.png",
                  np.round(linear_io.linear_to_srgb(plate) * 65535.0).astype(np.uint16))
    # The static pixels, shrunk by 2 px so a car's blurred edge is not scored as plate.
    still = cv2.erode(still.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    msd.write_png(truth_dir / "static.png", still.astype(np.uint8) * 255)
    cover = float(np.mean([(a > msd.COVER_EPS).mean() for a in alphas]))
    msd.write_json(truth_dir / "truth.json", {
        "rain_color": [float(c) for c in C],
        "direction_deg": p.direction_deg,
        "frames": frames,
        "width": w,
        "height": h,
        "alpha_coverage_mean": round(cover, 4),
        "static_share": round(float(still.mean()), 4),
        "static_mask": "static.png",
        "background": "temporal median of this clip's clean frames (linear light)",
        "seed": seed,
    })
    return f"{name}: {frames} frames, rain on {cover:.1%}, static plate {still.mean():.1%}"


def parse_args():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("clean_dir", type=Path, metavar="CLEAN_DIR",
                    help="consecutive clean frames of a fixed camera (8-bit sRGB PNGs, "
                    "at least 100): the live backgrounds")
    ap.add_argument("out", type=Path, metavar="OUT_DIR",
                    help="where the clips and their truth (OUT_DIR/truth/) are written")
    return ap.parse_args()


def main() -> None:
    args = parse_args()
    clean_dir, out = args.clean_dir, args.out
    _, stack8, median8 = mlc.clean_footage(clean_dir, 100)
    lines = []
    for name, bg, frames, rain, seed in CLIPS:
        if bg.startswith("live:"):
            lines.append(live_clip(out, name, stack8, median8, int(bg[5:]), frames, rain, seed))
        else:
            lines.append(static_clip(out, name, bg, frames, rain, seed))
        print(lines[-1], flush=True)


if __name__ == "__main__":
    main()
