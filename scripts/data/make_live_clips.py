#!/usr/bin/env python3
"""Rain drawn over live footage (moving cars) with its ground truth: the development set
for extraction on scenes that move (docs/math.md §19, docs/live-footage.md).

    python scripts/data/make_live_clips.py CLEAN_DIR OUT_DIR

CLEAN_DIR is a folder of consecutive frames of a fixed camera without rain, with things
that move (8-bit sRGB PNGs, e.g. 120 frames of a traffic camera). For each clip below,
OUT_DIR/<clip>/ gets the rainy frames and OUT_DIR/truth/<clip>/ the truth:
alpha_NNNN.png (16-bit, α = value/65535), moving_NNNN.png (8-bit, 255 where the clean
frame differs from the clean footage's temporal median: a moving object), clean_NNNN.png
(the clean frame itself) and truth.json.

The rain is made by scripts/data/make_sample_data.py's generator (OpenCV streaks, fixed seeds),
at this footage's size, and composited in linear light by docs/math.md §1's model,
I = (1 − α) B_k + α C, over each clean frame B_k; nothing of rainbake is used.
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
sys.path.insert(0, str(Path(__file__).resolve().parent))  # scripts/data/, for make_sample_data
import linear_io  # noqa: E402
import make_sample_data as msd  # noqa: E402

# A pixel moves when its clean frame differs from the clean median by more than this many
# 8-bit code values in some channel (the footage's noise and compression stay below it).
MOVING_CODES = 12

# (name, first frame index into CLEAN_DIR's sorted frames, frame count, rain)
CLIPS = [
    (
        "live-light",
        24,
        20,
        replace(msd.LIGHT, name="live-light", seed=7101, fresh_streaks=60, length=(30.0, 110.0)),
    ),
    (
        "live-heavy",
        40,
        20,
        replace(
            msd.HEAVY,
            name="live-heavy",
            seed=7102,
            persistent_drops=400,
            fresh_streaks=260,
            length=(45.0, 110.0),
        ),
    ),
    (
        "live-short",
        28,
        10,
        replace(msd.LIGHT, name="live-short", seed=7103, fresh_streaks=120, length=(30.0, 90.0)),
    ),
]


def read_srgb8(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise SystemExit(f"{path}: not an image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def rainy_frame(b8: np.ndarray, a: np.ndarray, C: np.ndarray, median8: np.ndarray):
    """One clean 8-bit frame with rain α of colour C composited in linear light (docs/math.md
    §1), the 8-bit result, and its moving mask (MOVING_CODES against the clean median,
    opened by 3×3): (frame8, moving as 0/1 uint8, clean frame in linear light)."""
    lin = linear_io.srgb_to_linear(b8 / 255.0)
    rainy = (1.0 - a[..., None]) * lin + a[..., None] * C
    frame8 = np.clip(np.round(linear_io.linear_to_srgb(rainy) * 255.0), 0, 255).astype(np.uint8)
    diff = np.abs(b8.astype(np.float64) - median8).max(axis=-1)
    moving = (diff > MOVING_CODES).astype(np.uint8)
    moving = cv2.morphologyEx(moving, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    return frame8, moving, lin


def write_frame(clip_dir: Path, truth_dir: Path, n: int, frame8, a, moving, b8) -> None:
    """Frame n's rainy frame and its truth (α, moving mask, clean frame)."""
    msd.write_png(clip_dir / f"frame_{n:04d}.png", frame8)
    msd.write_png(truth_dir / f"alpha_{n:04d}.png", np.round(a * 65535.0).astype(np.uint16))
    msd.write_png(truth_dir / f"moving_{n:04d}.png", moving * 255)
    msd.write_png(truth_dir / f"clean_{n:04d}.png", b8)


def clean_footage(clean_dir: Path, min_frames: int):
    """The PNG frames of `clean_dir` in name order, as 8-bit sRGB (frames, h, w, 3), and
    their per-pixel temporal median; at least `min_frames` of them."""
    names = sorted(p for p in clean_dir.iterdir() if p.suffix.lower() == ".png")
    if len(names) < min_frames:
        raise SystemExit(f"{clean_dir}: needs at least {min_frames} PNG frames, found {len(names)}")
    stack8 = np.stack([read_srgb8(p) for p in names])
    return names, stack8, np.median(stack8.astype(np.float64), axis=0)


def parse_args():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("clean_dir", type=Path, metavar="CLEAN_DIR",
                    help="consecutive clean frames of a fixed camera (8-bit sRGB PNGs)")
    ap.add_argument("out", type=Path, metavar="OUT_DIR",
                    help="where the rainy clips and their truth (OUT_DIR/truth/) are written")
    return ap.parse_args()


def main() -> None:
    args = parse_args()
    clean_dir, out = args.clean_dir, args.out
    names, stack8, median8 = clean_footage(clean_dir, 8)
    h, w = stack8.shape[1:3]
    msd.WIDTH, msd.HEIGHT = w, h
    summary = []
    for name, first, count, rain in CLIPS:
        if first + count > len(names):
            raise SystemExit(f"{clean_dir}: {name} needs frames {first}..{first + count - 1}")
        p = replace(rain, frames=count)
        alphas = msd.make_alphas(p)
        C = np.round(np.array(p.rain_color) * 65535.0) / 65535.0
        clip_dir, truth_dir = out / name, out / "truth" / name
        msd.clear_dir(clip_dir, "*.png")
        msd.clear_dir(truth_dir, "*")
        moving_share = []
        for k, a in enumerate(alphas):
            b8 = stack8[first + k]
            frame8, moving, _ = rainy_frame(b8, a, C, median8)
            moving_share.append(float(moving.mean()))
            write_frame(clip_dir, truth_dir, k + 1, frame8, a, moving, b8)
        cover = float(np.mean([(a > msd.COVER_EPS).mean() for a in alphas]))
        truth = {
            "clean_frames": [names[first + k].name for k in range(count)],
            "rain_color": [float(c) for c in C],
            "direction_deg": p.direction_deg,
            "frames": count,
            "width": w,
            "height": h,
            "alpha_coverage_mean": round(cover, 4),
            "moving_share_mean": round(float(np.mean(moving_share)), 4),
            "moving_rule": f"max channel |clean - median of all clean frames| > {MOVING_CODES} "
            "8-bit codes, opened by 3x3",
            "seed": p.seed,
        }
        msd.write_json(truth_dir / "truth.json", truth)
        summary.append(f"{name}: {count} frames, rain on {cover:.1%} of pixels, "
                       f"moving {np.mean(moving_share):.1%}")
    print("\n".join(summary))


if __name__ == "__main__":
    main()
