"""The README's before/after picture of the renderer: the plate on the left, the frame
`rainbake render` drew over it on the right, each labelled, and below them the same region
of both enlarged 2× (pixel for pixel), where single streaks can be seen.

Usage: python scripts/docs/make_render_figure.py PLATE.png RENDERED.png OUT.png
           [--crop X,Y,W,H] [--plate-label TEXT]
(after the README's main command: data/street/plate.png, out/frames/frame_00000.png).
"""
import argparse
import sys

import cv2
import numpy as np

ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("plate", metavar="PLATE.png", help="the plate the frame was rendered over (8- or 16-bit)")
ap.add_argument("rendered", metavar="RENDERED.png", help="the frame `rainbake render` wrote, same size")
ap.add_argument("out", metavar="OUT.png", help="the figure written")
ap.add_argument("--crop", default="60,40,320,150", help="the enlarged region: X,Y,W,H (pixels)")
ap.add_argument("--plate-label", default="plate", help="the left picture's label (default: %(default)s)")
args = ap.parse_args()


def load8(path):
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        sys.exit(f"{path}: cannot read")
    if img.dtype == np.uint16:
        img = (img / 257.0).round().astype(np.uint8)
    return img[..., :3]


def labelled(img, label):
    p = img.copy()
    cv2.rectangle(p, (0, 0), (p.shape[1], 18), (0, 0, 0), -1)
    cv2.putText(p, label, (5, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return p


plate, rendered = load8(args.plate), load8(args.rendered)
if plate.shape != rendered.shape:
    sys.exit(f"{args.plate} is {plate.shape[1]}x{plate.shape[0]} but {args.rendered} is "
             f"{rendered.shape[1]}x{rendered.shape[0]}")
x, y, w, h = (int(v) for v in args.crop.split(","))
if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > plate.shape[1] or y + h > plate.shape[0]:
    sys.exit(f"--crop {args.crop} is not inside the {plate.shape[1]}x{plate.shape[0]} frame")


def enlarged(img):
    return cv2.resize(img[y:y + h, x:x + w], None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)


gap = np.full((plate.shape[0], 6, 3), 255, np.uint8)
top = np.hstack([labelled(plate, args.plate_label), gap, labelled(rendered, "rainbake render")])
zoom = np.hstack([labelled(enlarged(plate), "2x"), np.full((2 * h, 6, 3), 255, np.uint8),
                  labelled(enlarged(rendered), "2x")])
width = max(top.shape[1], zoom.shape[1])


def pad(img):
    return np.hstack([img, np.full((img.shape[0], width - img.shape[1], 3), 255, np.uint8)])


sheet = np.vstack([pad(top), np.full((6, width, 3), 255, np.uint8), pad(zoom)])
if not cv2.imwrite(args.out, sheet):
    sys.exit(f"{args.out}: cannot write")
