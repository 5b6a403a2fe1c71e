"""Side-by-side figure for the README: one rainy frame, the temporal median of the clip
(NumPy, the baseline every user would try first), and rainbake's extracted background,
with each one's PSNR against the true background written under it.

Usage: python scripts/make_readme_figure.py CLIP_DIR TRUTH_DIR RAINBAKE_BACKGROUND OUT.png
(the background as written by `rainbake extract --background FILE.png`, 16-bit sRGB PNG).
"""
import json
import sys
from pathlib import Path

import cv2
import numpy as np


def srgb_to_linear(v):
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(v):
    v = np.clip(v, 0.0, 1.0)
    return np.where(v <= 0.0031308, v * 12.92, 1.055 * v ** (1 / 2.4) - 0.055)


def read_linear(path):
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        sys.exit(f"{path}: cannot read")
    scale = 65535.0 if img.dtype == np.uint16 else 255.0
    return srgb_to_linear(img[..., ::-1].astype(np.float64) / scale)


def psnr(a, b):
    mse = np.mean((a - b) ** 2)
    return 10 * np.log10(1.0 / mse)


def main():
    clip, truth, ours, out = map(Path, sys.argv[1:5])
    frames = sorted(p for p in clip.iterdir() if p.suffix.lower() == ".png")
    stack = np.stack([read_linear(p) for p in frames])
    median = np.median(stack, axis=0)
    truth_bg = read_linear(truth / "background.png")
    bg = read_linear(ours)
    tiles = [(stack[0], "frame 1"), (median, f"median {psnr(median, truth_bg):.1f} dB"),
             (bg, f"rainbake {psnr(bg, truth_bg):.1f} dB")]
    h, w = stack.shape[1:3]
    canvas = np.full((h + 28, 3 * w + 20, 3), 255, np.uint8)
    for i, (img, label) in enumerate(tiles):
        x = i * (w + 10)
        canvas[:h, x:x + w] = (linear_to_srgb(img)[..., ::-1] * 255 + 0.5).astype(np.uint8)
        cv2.putText(canvas, label, (x + 4, h + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.imwrite(str(out), canvas)
    print(json.dumps({"median_psnr_db": psnr(median, truth_bg), "rainbake_psnr_db": psnr(bg, truth_bg)}))


if __name__ == "__main__":
    main()
