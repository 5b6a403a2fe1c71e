#!/usr/bin/env python3
"""A rough depth map for the sample clip, for data/scene-effects.toml (docs/math.md §6 "rough
geometry"): the sample scene's camera (320x240, hfov 36 deg, level) over a ground plane
1.6 m below it, and a backdrop 30 m away above the horizon.

    python scripts/data/make_sample_depth.py      # writes data/sample-depth.png

16-bit greyscale PNG, millimetres (depth.scale = 0.001 in the scene), camera depth
(distance along the view axis), evaluated at pixel centres. Deterministic.
"""

import argparse
import math
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]  # scripts/data/ -> the repository
W, H, HFOV, GROUND, BACKDROP = 320, 240, 36.0, 1.6, 30.0


def main() -> None:
    f = 0.5 * W / math.tan(math.radians(HFOV) / 2)
    y = np.arange(H, dtype=np.float64)[:, None] + 0.5 - 0.5 * H
    below = y > 0
    d = np.where(below, GROUND * f / np.where(below, y, 1.0), BACKDROP)
    d = np.minimum(d, BACKDROP)
    mm = np.broadcast_to(np.round(d * 1000.0), (H, W)).astype(np.uint16)
    cv2.imwrite(str(ROOT / "data" / "sample-depth.png"), mm)
    print("data/sample-depth.png", mm.min(), mm.max())


if __name__ == "__main__":
    argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    ).parse_args()
    main()
