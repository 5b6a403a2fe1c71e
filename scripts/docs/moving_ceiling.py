#!/usr/bin/env python3
"""How well α can be known over moving objects on live footage (docs/moving-objects.md).

    python scripts/docs/moving_ceiling.py LIVE_DIR [RAINBAKE_BINARY] [--write docs/moving-objects.md]

LIVE_DIR is what scripts/data/make_live_clips.py wrote: rainy frames, and beside them the truth
(clean frames, α, moving masks, rain colour). Under a moving object the clean plate S says
nothing, so α there can only be as good as the estimate of the object's own surface B_k in
that frame: α = argmin |I − B − α(C − B)|² over [0, 1] turns an error δ in B into an error
of about |δ| / |C − B| in α.

This script measures, with NumPy and OpenCV only, the α RMSE on the truth's moving pixels for
backgrounds built with more than an extractor has (the clean frames):
- **model floor**: B the true clean frame itself (what is left is the 8-bit rounding of the
  rainy frames);
- **temporal, dense flow**: B the per-channel median of the *clean* neighbouring frames
  (k ± 1, k ± 2) warped onto frame k by OpenCV's DIS optical flow computed *between the clean
  frames* (an oracle: an extractor only has rainy frames, whose rain also breaks the flow);
- **temporal, from the rainy frames**: what an extractor could do along that route: the
  median of the *rainy* neighbouring frames warped by DIS flow computed between the rainy
  frames, each median-filtered (5 × 5) first so that the flow follows the scene, not the rain;
- **rainbake**: the default extraction's α (`--alpha`);
- **the lesser of the two** per pixel: the temporal α as a veto on rainbake's (a streak
  that persists in the neighbouring frames, carried by the object, is the object's).

All α but rainbake's are the pointwise least-squares α (no smoothness along D), clipped to
[0, 1]. The static pixels' α RMSE of the default extraction is given for the ratio of the two.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, for linear_io
from linear_io import read, srgb_to_linear, unit  # noqa: E402

root = Path(__file__).resolve().parents[2]  # scripts/docs/ -> the repository
ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("live", type=Path, metavar="LIVE_DIR", help="what scripts/data/make_live_clips.py wrote")
ap.add_argument("binary", nargs="?", default=str(root / "target/release/rainbake"),
                metavar="RAINBAKE_BINARY", help="the rainbake to run (default: target/release/rainbake)")
ap.add_argument("--write", type=Path, metavar="FILE",
                help="also write the page to this file (docs/moving-objects.md)")
_args = ap.parse_intermixed_args()
live, binary, write = _args.live, _args.binary, _args.write


def pointwise_alpha(frame, b, c):
    d = c[None, None, :] - b
    den = np.maximum((d * d).sum(-1), 1e-9)
    return np.clip(((frame - b) * d).sum(-1) / den, 0.0, 1.0)


def warp_dense(src_lin, flow):
    h, w = flow.shape[:2]
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    return cv2.remap(src_lin.astype(np.float32), gx + flow[..., 0], gy + flow[..., 1],
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)


def score(clip: Path, truth: Path, work: Path) -> dict:
    tj = json.loads((truth / "truth.json").read_text())
    c = np.asarray(tj["rain_color"], np.float64)
    frames = sorted(clip.glob("frame_*.png"))
    n = len(frames)
    rainy = [srgb_to_linear(unit(read(f))) for f in frames]
    clean8 = [read(truth / f"clean_{k + 1:04d}.png") for k in range(n)]
    clean = [srgb_to_linear(unit(x)) for x in clean8]
    grey = [cv2.cvtColor(x, cv2.COLOR_RGB2GRAY) for x in clean8]
    rainy_grey = [cv2.medianBlur(cv2.cvtColor(read(f), cv2.COLOR_RGB2GRAY), 5) for f in frames]
    out = work / clip.name
    subprocess.run([binary, "extract", str(clip), "-o", str(out / "pack"), "--alpha",
                    str(out / "alpha"), "-q"], check=True, capture_output=True)
    ours = sorted((out / "alpha").glob("*.png"))
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    sq = {"floor": [], "dense": [], "rainy": [], "veto": [], "ours": [], "ours_static": []}
    bg_err = []
    for k in range(n):
        moving = read(truth / f"moving_{k + 1:04d}.png") > 127
        if moving.ndim == 3:
            moving = moving[..., 0]
        t = unit(read(truth / f"alpha_{k + 1:04d}.png"))
        if t.ndim == 3:
            t = t[..., 0]
        a = unit(read(ours[k]))
        sq["ours"].append(((a - t) ** 2)[moving])
        sq["ours_static"].append(((a - t) ** 2)[~moving])
        if not moving.any():
            continue
        sq["floor"].append(((pointwise_alpha(rainy[k], clean[k], c) - t) ** 2)[moving])
        dense = [warp_dense(clean[j], dis.calc(grey[k], grey[j], None))
                 for j in (k - 2, k - 1, k + 1, k + 2) if 0 <= j < n]
        b = np.median(np.stack(dense), axis=0)
        bg_err.append(((b - clean[k]) ** 2).mean(-1)[moving])
        temporal = pointwise_alpha(rainy[k], b, c)
        seen = [warp_dense(rainy[j], dis.calc(rainy_grey[k], rainy_grey[j], None))
                for j in (k - 2, k - 1, k + 1, k + 2) if 0 <= j < n]
        b_rainy = np.median(np.stack(seen), axis=0)
        sq["rainy"].append(((pointwise_alpha(rainy[k], b_rainy, c) - t) ** 2)[moving])
        sq["dense"].append(((temporal - t) ** 2)[moving])
        sq["veto"].append(((np.minimum(a, temporal) - t) ** 2)[moving])
    rms = lambda v: float(np.sqrt(np.concatenate(v).mean()))  # noqa: E731
    return {
        "clip": clip.name,
        "frames": n,
        "static": rms(sq["ours_static"]),
        "ours": rms(sq["ours"]),
        "floor": rms(sq["floor"]),
        "dense": rms(sq["dense"]),
        "dense_bg": rms(bg_err),
        "veto": rms(sq["veto"]),
        "rainy": rms(sq["rainy"]),
    }


def main() -> None:
    clips = sorted(p for p in live.iterdir() if p.is_dir() and p.name != "truth")
    with tempfile.TemporaryDirectory() as tmp:
        rows = [score(c, live / "truth" / c.name, Path(tmp)) for c in clips]
    lines = [
        "# α over moving objects: what the footage allows",
        "",
        "Regenerate with `python scripts/data/make_live_clips.py CLEAN_DIR LIVE_DIR` and then "
        "`python scripts/docs/moving_ceiling.py LIVE_DIR target/release/rainbake --write "
        "docs/moving-objects.md` (the method is in the script's docstring). α RMSE on the "
        "truth's moving pixels (where the clean frame differs from the clean footage's "
        "temporal median by more than 12 8-bit codes), for backgrounds B_k of the moving "
        "objects built from the clean frames (which an extractor never has), and rainbake's. The "
        "background error is the RMS of B_k − clean_k over the moving pixels and channels "
        "(linear light).",
        "",
        "| clip | frames | rainbake static | rainbake moving | model floor (B = clean frame) "
        "| temporal, flow on the clean frames: α (B error) | the lesser of rainbake's and the "
        "temporal α | temporal, flow on the rainy frames |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['clip']} | {r['frames']} | {r['static']:.4f} | {r['ours']:.4f} | "
            f"{r['floor']:.4f} | {r['dense']:.4f} ({r['dense_bg']:.4f}) | {r['veto']:.4f} | {r['rainy']:.4f} |")
    lines += [
        "",
        "What the table says:",
        "",
        "- Over a moving object the clean plate says nothing, and α is only as good as the "
        "estimate of the object's own surface in that frame: with the true clean frame as "
        "that surface α is within a few thousandths (the model floor).",
        "- The surface from the neighbouring frames, registered by an optical flow computed "
        "on the *clean* frames (which no extractor has), is off by the background error in "
        "brackets: a car's appearance changes from frame to frame (it turns, its "
        "reflections move, the footage's compression redraws it).",
        "- From the rainy frames, as an extractor would have to, the same flow gives the last "
        "column: " + ("worse than rainbake's α on every clip."
                      if all(r["rainy"] >= r["ours"] for r in rows) else
                      "better than rainbake's α on " + ", ".join(
                          r["clip"] for r in rows if r["rainy"] < r["ours"]) + "."),
        "- The target for rainbake's moving α is at most twice its static α. Per clip:",
        "",
    ]
    for r in rows:
        target = 2 * r["static"]
        best = min(r["dense"], r["veto"])
        how = "the temporal surface" if r["dense"] <= r["veto"] else \
            "the temporal α as a veto on rainbake's (the lesser of the two per pixel)"
        verdict = "within the target" if best <= target else "still above it"
        lines.append(
            f"  - {r['clip']}: the target is {target:.4f}; rainbake gives {r['ours']:.4f} "
            f"({r['ours'] / r['static']:.1f}× static). With the clean frames' help, the best "
            f"here is {how}: {best:.4f} ({best / r['static']:.1f}×), {verdict}.")
    text = "\n".join(lines) + "\n"
    print(text)
    if write:
        write.write_text(text)


if __name__ == "__main__":
    main()
