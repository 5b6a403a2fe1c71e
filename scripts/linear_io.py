"""The scripts' shared image I/O and colour arithmetic: 8- or 16-bit images read as RGB and
scaled to [0, 1], the IEC 61966-2-1 sRGB curve both ways (float64, the same curve as
src/imageio.rs), and PSNR.

Standard library and NumPy only when imported; `read` needs OpenCV (cv2), imported when
it is first called. Scripts in the subfolders of scripts/ import this module with

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, for linear_io
    import linear_io
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def srgb_to_linear(v):
    """sRGB-encoded values in [0, 1] to linear light, in float64."""
    v = np.asarray(v, np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(v):
    """Linear light to sRGB-encoded values, in float64, clipped to [0, 1] first."""
    v = np.clip(np.asarray(v, dtype=np.float64), 0.0, 1.0)
    return np.where(v <= 0.0031308, v * 12.92, 1.055 * v ** (1.0 / 2.4) - 0.055)


def psnr(a, b, peak=1.0, mask=None, floor=1e-20):
    """10 log10(peak² / MSE) of a against b, in float64, over the pixels where `mask` is
    true (all of them without one). The MSE is taken as at least `floor` (so identical
    images give a finite figure); with floor=None it is not, and identical images give
    inf (with NumPy's divide warning)."""
    d2 = (np.asarray(a, np.float64) - b) ** 2
    if mask is not None:
        d2 = d2[mask]
    mse = d2.mean()
    if floor is not None:
        mse = max(mse, floor)
    return 10 * np.log10(peak * peak / mse)


def read(path: Path, flags=None) -> np.ndarray:
    """The image at `path` as stored (RGB order for colour), or exit naming the file.
    `flags` are cv2.imread's (default cv2.IMREAD_UNCHANGED)."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED if flags is None else flags)
    if img is None:
        raise SystemExit(f"{path}: cannot read")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return img


def unit(img: np.ndarray) -> np.ndarray:
    """Samples in [0, 1]: 16-bit over 65535, 8-bit over 255."""
    return img.astype(np.float64) / (65535.0 if img.dtype == np.uint16 else 255.0)
