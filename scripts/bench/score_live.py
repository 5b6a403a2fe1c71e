#!/usr/bin/env python3
"""Extraction on live footage, scored against its truth (docs/live-footage.md).

    python scripts/bench/score_live.py LIVE_DIR [RAINBAKE_BINARY] [--write docs/live-footage.md]

LIVE_DIR is what scripts/data/make_live_clips.py wrote. Every clip is extracted twice, with
the moving-object detector (the default) and with `--no-motion` (the paper's static
model), writing α, the motion masks, the derained frames and the report. Scored, with
NumPy and OpenCV only:
- α RMSE against the true α on the static pixels and on the moving ones (the truth's
  moving_NNNN.png), and their ratio;
- the motion mask against the truth: recall (moving pixels marked) and the share of
  static pixels marked;
- strokes sourced from a moving object: the pack's strokes whose source position lies on
  a moving pixel of its source frame (truth mask grown by 4 px);
- the derained frames against the clean ones (PSNR, linear light), with the rainy frames
  as the baseline.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, for linear_io
from linear_io import psnr, read, srgb_to_linear  # noqa: E402

root = Path(__file__).resolve().parents[2]  # scripts/bench/ -> the repository
ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("live", type=Path, metavar="LIVE_DIR", help="what scripts/data/make_live_clips.py wrote")
ap.add_argument("binary", nargs="?", default=str(root / "target/release/rainbake"),
                metavar="RAINBAKE_BINARY", help="the rainbake to run (default: target/release/rainbake)")
ap.add_argument("--write", type=Path, metavar="FILE",
                help="also write the tables to this page (docs/live-footage.md)")
_args = ap.parse_intermixed_args()
live, binary, write = _args.live, _args.binary, _args.write


def score(clip: Path, truth: Path, motion: bool, work: Path) -> dict:
    out = work / f"{clip.name}-{'motion' if motion else 'static'}"
    out.mkdir()
    cmd = [binary, "extract", str(clip), "-o", str(out / "pack.rainpack"),
           "--report", str(out / "report.json"), "--alpha", str(out / "alpha"),
           "--derained", str(out / "derained")]
    if motion:
        cmd += ["--motion-mask", str(out / "motion")]
    else:
        cmd += ["--no-motion"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    seconds = time.perf_counter() - t0
    frames = sorted(clip.glob("frame_*.png"))
    err_static, err_moving, n_static, n_moving = 0.0, 0.0, 0, 0
    marked_moving, marked_static = 0, 0
    gain = []
    for f in frames:
        n = f.stem.split("_")[1]
        a_true = read(truth / f"alpha_{n}.png") / 65535.0
        a = read(out / "alpha" / f"alpha_{f.stem}.png") / 65535.0
        moving = read(truth / f"moving_{n}.png") > 127
        d2 = (a - a_true) ** 2
        err_static += float(d2[~moving].sum())
        err_moving += float(d2[moving].sum())
        n_static += int((~moving).sum())
        n_moving += int(moving.sum())
        if motion:
            m = read(out / "motion" / f"motion_{f.stem}.png") > 127
            marked_moving += int((m & moving).sum())
            marked_static += int((m & ~moving).sum())
        clean = srgb_to_linear(read(truth / f"clean_{n}.png") / 255.0)
        rainy = srgb_to_linear(read(f) / 255.0)
        der = srgb_to_linear(read(out / "derained" / f"derained_{f.stem}.png") / 65535.0)
        gain.append(psnr(der, clean) - psnr(rainy, clean))
    manifest = json.loads((out / "pack.rainpack" / "manifest.json").read_text())
    grown = {}
    from_moving = 0
    for s in manifest["strokes"]:
        k = s["source_frame"]
        if k not in grown:
            m = read(truth / f"moving_{k + 1:04d}.png") > 127
            grown[k] = cv2.dilate(m.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
        x, y = (int(round(v)) for v in s["source_position"])
        y = min(max(y, 0), grown[k].shape[0] - 1)
        x = min(max(x, 0), grown[k].shape[1] - 1)
        from_moving += bool(grown[k][y, x])
    rmse_s = (err_static / max(n_static, 1)) ** 0.5
    rmse_m = (err_moving / max(n_moving, 1)) ** 0.5
    report = json.loads((out / "report.json").read_text())
    truth_json = json.loads((truth / "truth.json").read_text())
    return {
        "clip": clip.name,
        "rain_coverage": truth_json.get("alpha_coverage_mean"),
        "moving_share": truth_json.get("moving_share_mean"),
        "detector": "on" if motion else "off (--no-motion)",
        "frames": len(frames),
        "alpha_rmse_static": rmse_s,
        "alpha_rmse_moving": rmse_m,
        "ratio": rmse_m / max(rmse_s, 1e-12),
        "mask_recall": marked_moving / max(n_moving, 1) if motion else None,
        "mask_false_static": marked_static / max(n_static, 1) if motion else None,
        "strokes": len(manifest["strokes"]),
        "strokes_from_moving": from_moving,
        "derained_gain_mean_db": float(np.mean(gain)),
        "derained_gain_worst_db": float(np.min(gain)),
        "seconds": seconds,
        "motion_size_px": (report.get("motion") or {}).get("size_px"),
    }


def main() -> None:
    clips = sorted(p for p in live.iterdir() if p.is_dir() and p.name != "truth")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for clip in clips:
            for motion in (True, False):
                r = score(clip, live / "truth" / clip.name, motion, Path(tmp))
                rows.append(r)
                print(json.dumps(r))
    if write:
        import os
        import platform
        model = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo")
                      if l.startswith("model name")), platform.processor())
        load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
        lines = [
            "# Extraction on live footage: moving objects are not rain",
            "",
            "Regenerate with `python scripts/data/make_live_clips.py CLEAN_DIR LIVE_DIR` (rain drawn "
            "over a fixed traffic camera's clean frames, cars passing) and then "
            "`python scripts/bench/score_live.py LIVE_DIR target/release/rainbake --write "
            "docs/live-footage.md`. Each clip is extracted with the moving-object detector "
            "(docs/math.md §19, the default) and without it (`--no-motion`, the paper's "
            "static model). \"Moving\" pixels are the truth's: where the clean frame differs "
            "from the clean footage's temporal median by more than 12 8-bit codes. A stroke "
            "is \"from a moving object\" when its source position lies within 4 px of a "
            "moving pixel of its frame. The derained gain is each `--derained` frame's PSNR "
            "against its clean frame minus the rainy frame's (linear light). How well α can "
            "be known over the moving objects at all, with the clean frames' help: "
            "docs/moving-objects.md (`scripts/docs/moving_ceiling.py`).",
            "",
            f"Machine: {model}, {os.cpu_count()} cores; load average after the run {load} "
            "(seconds are wall time of one `extract`, with other work running).",
            "",
            "| clip | frames | rain on (mean) | moving (mean) |",
            "|---|---:|---:|---:|",
            *[f"| {r['clip']} | {r['frames']} | {100 * (r['rain_coverage'] or 0):.1f}% | "
              f"{100 * (r['moving_share'] or 0):.1f}% |" for r in rows if r["detector"] == "on"],
            "",
            "| clip | detector | α RMSE static | α RMSE moving | ratio | moving marked | "
            "static marked | strokes (from moving) | derained gain mean / worst (dB) | seconds |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in rows:
            pct = (lambda v: "–" if v is None else f"{100 * v:.1f}%")
            lines.append(
                f"| {r['clip']} | {r['detector']} | {r['alpha_rmse_static']:.4f} | "
                f"{r['alpha_rmse_moving']:.4f} | {r['ratio']:.2f} | {pct(r['mask_recall'])} | "
                f"{pct(r['mask_false_static'])} | {r['strokes']} ({r['strokes_from_moving']}) | "
                f"{r['derained_gain_mean_db']:+.1f} / {r['derained_gain_worst_db']:+.1f} | "
                f"{r['seconds']:.1f} |"
            )
        write.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
