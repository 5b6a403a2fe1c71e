"""Scores an extracted background on NTURain-style data (a `rain/` and a `gt/` folder of
the same frames): PSNR of the luma against the per-pixel temporal
median of the `gt/` frames, next to the temporal median of the rainy frames.

Luma is BT.601 studio range (Y = 16 + (65.481 R + 128.553 G + 24.966 B)/255, as MATLAB's
rgb2ycbcr), the convention of the rain-removal literature: with it the rainy median scores
41.8 dB on NTURain a1, the figure its README quotes (41.7); full-range
BT.601 luma gives 40.5 dB for the same images.

With --report (rainbake's report.json of an extract that aligned the frames), the frames
are first moved by the report's camera shifts the way rainbake moves them (bilinear in
linear light, border extended: OpenCV warpAffine on sRGB-decoded values), so the reference
and the rainy median are on the same pixel grid, and resampled the same way, as the
aligned background. (Warping the 8-bit sRGB values instead differs from that at every
scene edge: the gt median warped both ways agrees to only 43.3 dB.)

Usage: python scripts/bench/score_nturain.py CLIP_DIR BACKGROUND.png [--report REPORT.json]
"""
import argparse
import glob
import json
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, for linear_io
import linear_io  # noqa: E402

ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("clip", help="folder with rain/ and gt/ subfolders of frames")
ap.add_argument("background", help="rainbake's --background output (16-bit or 8-bit PNG)")
ap.add_argument("--report", help="rainbake's --report; use its camera shifts when aligned")
a = ap.parse_args()


def frames(sub):
    paths = sorted(glob.glob(f"{a.clip}/{sub}/*.jpg") + glob.glob(f"{a.clip}/{sub}/*.png"))
    return [cv2.imread(p)[..., ::-1].astype(np.float64) for p in paths]


def to_linear(img):
    return linear_io.srgb_to_linear(img / 255.0)


def to_srgb(lin):
    return 255.0 * linear_io.linear_to_srgb(lin)


gt, rain = frames("gt"), frames("rain")
if a.report:
    r = json.load(open(a.report))
    if r.get("aligned"):
        def move(img, d):
            m = np.float32([[1, 0, d[0]], [0, 1, d[1]]])
            moved = cv2.warpAffine(to_linear(img).astype(np.float32), m,
                                   (img.shape[1], img.shape[0]),
                                   flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REPLICATE)
            return to_srgb(moved.astype(np.float64))
        shifts = [s["px"] for s in r["camera_shift_px"]]
        gt = [move(f, d) for f, d in zip(gt, shifts)]
        rain = [move(f, d) for f, d in zip(rain, shifts)]

bg = cv2.imread(a.background, cv2.IMREAD_UNCHANGED)[..., ::-1].astype(np.float64)
bg *= 255.0 / (65535.0 if bg.max() > 255 else 255.0)


def luma(img):
    return 16.0 + (65.481 * img[..., 0] + 128.553 * img[..., 1] + 24.966 * img[..., 2]) / 255.0


ref = luma(np.median(np.stack(gt), 0))


def psnr(img):
    """Luma PSNR, peak 255, against the gt median's luma (no MSE floor)."""
    return linear_io.psnr(luma(img), ref, peak=255.0, floor=None)


print(json.dumps({"median_of_rainy_frames_db": round(psnr(np.median(np.stack(rain), 0)), 2),
                  "background_db": round(psnr(bg), 2),
                  "aligned_reference": bool(a.report and json.load(open(a.report)).get("aligned"))}))
