"""Reading frames for the scoring scripts (score_live.py, sweep_defaults.py,
moving_ceiling.py): 8- or 16-bit images as RGB, scaled to [0, 1], and sRGB to linear light."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def srgb_to_linear(v):
    v = np.asarray(v, np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def read(path: Path, flags=cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """The image at `path` as stored (RGB order for colour), or exit naming the file."""
    img = cv2.imread(str(path), flags)
    if img is None:
        raise SystemExit(f"{path}: cannot read")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return img


def unit(img: np.ndarray) -> np.ndarray:
    """Samples in [0, 1]: 16-bit over 65535, 8-bit over 255."""
    return img.astype(np.float64) / (65535.0 if img.dtype == np.uint16 else 255.0)
