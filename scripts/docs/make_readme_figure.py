"""Side-by-side figure for the README: one rainy frame, the temporal median of the clip
(NumPy, the baseline every user would try first), and rainbake's extracted background,
with each one's PSNR against the true background written under it.

Usage: python scripts/docs/make_readme_figure.py CLIP_DIR TRUTH_DIR RAINBAKE_BACKGROUND OUT.png
(the background as written by `rainbake extract --background FILE.png`, 16-bit sRGB PNG).
"""
import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, for linear_io
import linear_io  # noqa: E402


def read_linear(path):
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        sys.exit(f"{path}: cannot read")
    scale = 65535.0 if img.dtype == np.uint16 else 255.0
    return linear_io.srgb_to_linear(img[..., ::-1].astype(np.float64) / scale)


def psnr(a, b):
    """Peak 1, no MSE floor (identical images: inf)."""
    return linear_io.psnr(a, b, floor=None)


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("clip", type=Path, metavar="CLIP_DIR", help="the rainy clip's frames (PNG)")
    ap.add_argument("truth", type=Path, metavar="TRUTH_DIR", help="its truth, with background.png")
    ap.add_argument("ours", type=Path, metavar="RAINBAKE_BACKGROUND",
                    help="rainbake's background (`rainbake extract --background FILE.png`)")
    ap.add_argument("out", type=Path, metavar="OUT.png", help="the figure written")
    return ap.parse_args()


def main():
    args = parse_args()
    clip, truth, ours, out = args.clip, args.truth, args.ours, args.out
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
        canvas[:h, x:x + w] = (linear_io.linear_to_srgb(img)[..., ::-1] * 255 + 0.5).astype(np.uint8)
        cv2.putText(canvas, label, (x + 4, h + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.imwrite(str(out), canvas)
    print(json.dumps({"median_psnr_db": psnr(median, truth_bg), "rainbake_psnr_db": psnr(bg, truth_bg)}))


if __name__ == "__main__":
    main()
