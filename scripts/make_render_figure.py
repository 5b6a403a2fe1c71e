"""The README's before/after picture of the renderer: the plate on the left, the frame
`rainbake render` drew over it on the right, each labelled.

Usage: python scripts/make_render_figure.py PLATE.png RENDERED.png OUT.png
(after the README's main command: out/background.png, out/frames/frame_00000.png).
"""
import sys

import cv2
import numpy as np

plate_path, rendered_path, out_path = sys.argv[1:4]


def load8(path):
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        sys.exit(f"{path}: cannot read")
    if img.dtype == np.uint16:
        img = (img / 257.0).round().astype(np.uint8)
    return img[..., :3]


plate, rendered = load8(plate_path), load8(rendered_path)
if plate.shape != rendered.shape:
    sys.exit(f"{plate_path} is {plate.shape[1]}x{plate.shape[0]} but {rendered_path} is "
             f"{rendered.shape[1]}x{rendered.shape[0]}")
panels = []
for img, label in [(plate, "plate (extracted clean background)"), (rendered, "rainbake render")]:
    p = img.copy()
    cv2.rectangle(p, (0, 0), (p.shape[1], 18), (0, 0, 0), -1)
    cv2.putText(p, label, (5, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    panels.append(p)
gap = np.full((plate.shape[0], 4, 3), 255, np.uint8)
if not cv2.imwrite(out_path, np.hstack([panels[0], gap, panels[1]])):
    sys.exit(f"{out_path}: cannot write")
