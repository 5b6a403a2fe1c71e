#!/usr/bin/env python3
"""Independent references of rainbake's plate effects (docs/math.md §6), for tests/effects.rs.

Images travel as raw little-endian float32, row-major (height, width, 3) linear RGB;
depths as (height, width) float32 metres (values >= 3e38 mean "no surface").

    ref_effects.py blur   IN.f32 H W SIGMA OUT.f32
        OpenCV's cv2.GaussianBlur with ksize = 2*ceil(3*sigma)+1, sigmaX = sigmaY = sigma,
        borderType = cv2.BORDER_REPLICATE.
    ref_effects.py darken IN.f32 H W AMOUNT FACTOR OUT.f32
        Starik–Werman: factor * ((1 - amount) * B + amount * Y(B)), Y = Rec. 709 luminance.
    ref_effects.py match  IN.f32 H W REF.f32 RH RW AMOUNT FACTOR OUT.f32
        Histogram transfer: M = skimage.exposure.match_histograms(B, REF, channel_axis=-1),
        out = factor * ((1 - amount) * B + amount * M).
    ref_effects.py fog    IN.f32 DEPTH.f32 H W DENSITY R G B OUT.f32
        alpha = 1 - exp(-density * d) (1 where there is no surface),
        out = (1 - alpha) * B + alpha * F.

Computed in float64 with NumPy/OpenCV only; nothing here is shared with the Rust code.
"""

import math
import sys

import cv2
import numpy as np


def read(path, h, w, c=3):
    a = np.fromfile(path, dtype="<f4").astype(np.float64)
    return a.reshape((h, w, c)) if c > 1 else a.reshape((h, w))


def write(path, a):
    np.ascontiguousarray(a, dtype="<f4").tofile(path)


def main(argv):
    mode = argv[1]
    if mode == "blur":
        _, _, src, h, w, sigma, out = argv
        h, w, sigma = int(h), int(w), float(sigma)
        img = read(src, h, w)
        k = 2 * math.ceil(3 * sigma) + 1
        res = cv2.GaussianBlur(img, (k, k), sigmaX=sigma, sigmaY=sigma,
                               borderType=cv2.BORDER_REPLICATE)
        write(out, res)
    elif mode == "darken":
        _, _, src, h, w, amount, factor, out = argv
        img = read(src, int(h), int(w))
        amount, factor = float(amount), float(factor)
        y = img @ np.array([0.2126, 0.7152, 0.0722])
        res = factor * ((1.0 - amount) * img + amount * y[..., None])
        write(out, res)
    elif mode == "match":
        from skimage.exposure import match_histograms
        _, _, src, h, w, refp, rh, rw, amount, factor, out = argv
        img = read(src, int(h), int(w))
        ref = read(refp, int(rh), int(rw))
        amount, factor = float(amount), float(factor)
        m = match_histograms(img, ref, channel_axis=-1)
        write(out, factor * ((1.0 - amount) * img + amount * m))
    elif mode == "fog":
        _, _, src, dpath, h, w, density, r, g, b, out = argv
        h, w = int(h), int(w)
        img = read(src, h, w)
        d = read(dpath, h, w, 1)
        density = float(density)
        color = np.array([float(r), float(g), float(b)])
        surface = d < 3e38
        alpha = np.ones_like(d)
        alpha[surface] = 1.0 - np.exp(-density * d[surface])
        res = (1.0 - alpha[..., None]) * img + alpha[..., None] * color
        write(out, res)
    else:
        raise SystemExit(f"unknown mode {mode}")
    print("ok")


if __name__ == "__main__":
    main(sys.argv)
