#!/usr/bin/env python3
"""Procedural splatter mattes for rainbake's runtime splatter effect.

    python scripts/data/make_splatters.py       # writes data/splatters/splatter_NN.png

Eight 64x64 8-bit greyscale mattes (255 = fully opaque water), each a crown: a soft ring
whose brightness varies around it, short radial crown spikes, a few droplets thrown
outward, and a faint inner film. Seeded, so reruns write identical files.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]  # scripts/data/ -> the repository
OUT = ROOT / "data" / "splatters"
SIZE = 64
COUNT = 8
SEED = 4242


def splatter(rng: np.random.Generator) -> np.ndarray:
    yy, xx = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64) + 0.5
    cx = SIZE / 2 + rng.uniform(-1.5, 1.5)
    cy = SIZE / 2 + rng.uniform(-1.5, 1.5)
    dx, dy = xx - cx, yy - cy
    r = np.hypot(dx, dy)
    phi = np.arctan2(dy, dx)

    radius = rng.uniform(10.0, 15.0)
    thick = rng.uniform(1.4, 2.4)
    # Brightness around the ring: a few random low harmonics, so no two crowns match.
    mod = np.ones_like(phi)
    for h in (2, 3, 5):
        mod += rng.uniform(0.05, 0.18) * np.cos(h * phi + rng.uniform(0, 2 * math.pi))
    ring = np.exp(-0.5 * ((r - radius) / thick) ** 2) * np.clip(mod, 0.3, 1.4)

    m = ring + 0.12 * np.exp(-0.5 * (r / (0.7 * radius)) ** 2)  # thin film inside

    # Crown spikes: short tapered radial rays leaving the ring.
    for _ in range(int(rng.integers(6, 12))):
        a = rng.uniform(0, 2 * math.pi)
        length = rng.uniform(4.0, 9.0)
        along = (dx * math.cos(a) + dy * math.sin(a)) - radius
        across = -dx * math.sin(a) + dy * math.cos(a)
        t = np.clip(along / length, 0.0, 1.0)
        width = 1.5 * (1.0 - t) + 0.5
        inside = (along >= 0) & (along <= length)
        m += np.where(inside, 1.0 * (1 - 0.6 * t) * np.exp(-0.5 * (across / width) ** 2), 0.0)

    # Droplets thrown outward beyond the crown.
    for _ in range(int(rng.integers(4, 10))):
        a = rng.uniform(0, 2 * math.pi)
        rr = radius + rng.uniform(5.0, 13.0)
        px, py = cx + rr * math.cos(a), cy + rr * math.sin(a)
        s = rng.uniform(0.9, 2.0)
        m += rng.uniform(0.6, 1.0) * np.exp(-0.5 * ((xx - px) ** 2 + (yy - py) ** 2) / s**2)

    # Fade to zero before the tile border so the sprite has no hard edge.
    edge = np.minimum.reduce([xx, yy, SIZE - xx, SIZE - yy])
    m *= np.clip(edge / 3.0, 0.0, 1.0)
    m = cv2.GaussianBlur(m, (3, 3), 0.6)
    # Normalise by a high percentile, not the maximum, so the few spots where a spike
    # crosses the ring saturate instead of dimming the whole crown.
    m = np.clip(m / max(float(np.percentile(m, 99.0)), 1e-9), 0.0, 1.0)
    return np.round(m * 255.0).astype(np.uint8)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for f in OUT.glob("*.png"):
        f.unlink()
    rng = np.random.default_rng(SEED)
    for i in range(1, COUNT + 1):
        path = OUT / f"splatter_{i:02d}.png"
        if not cv2.imwrite(str(path), splatter(rng), [cv2.IMWRITE_PNG_COMPRESSION, 9]):
            raise OSError(f"cannot write {path}")
    print(f"splatters: {COUNT} x {SIZE}x{SIZE} 8-bit grey mattes in {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    ).parse_args()
    main()
