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

import argparse
import math

import cv2
import numpy as np


def read(path, h, w, c=3):
    a = np.fromfile(path, dtype="<f4").astype(np.float64)
    return a.reshape((h, w, c)) if c > 1 else a.reshape((h, w))


def write(path, a):
    np.ascontiguousarray(a, dtype="<f4").tofile(path)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    modes = ap.add_subparsers(dest="mode", required=True, metavar="MODE",
                              help="blur, darken, match or fog (each: MODE --help)")

    def image(p, name="src", metavar="IN.f32", what="the plate"):
        p.add_argument(name, metavar=metavar,
                       help=f"{what}: raw little-endian float32, (H, W, 3) linear RGB")

    def size(p, h="h", w="w", what="the plate"):
        p.add_argument(h, type=int, metavar=h.upper(), help=f"height of {what} (pixels)")
        p.add_argument(w, type=int, metavar=w.upper(), help=f"width of {what} (pixels)")

    def number(p, name, what):
        p.add_argument(name, type=float, metavar=name.upper(), help=what)

    def out(p):
        p.add_argument("out", metavar="OUT.f32",
                       help="the result: raw little-endian float32, (H, W, 3)")

    p = modes.add_parser("blur", help="cv2.GaussianBlur, ksize 2*ceil(3*sigma)+1, border replicate")
    image(p)
    size(p)
    number(p, "sigma", "the Gaussian's sigma (pixels)")
    out(p)
    p = modes.add_parser("darken", help="factor * ((1 - amount) * B + amount * Y(B))")
    image(p)
    size(p)
    number(p, "amount", "the share of luminance mixed in, 0 to 1")
    number(p, "factor", "the brightness factor applied after the mix")
    out(p)
    p = modes.add_parser("match", help="histogram transfer to REF (skimage match_histograms)")
    image(p)
    size(p)
    image(p, "refp", "REF.f32", "the reference image")
    size(p, "rh", "rw", "the reference image")
    number(p, "amount", "the share of the matched image, 0 to 1")
    number(p, "factor", "the brightness factor applied after the mix")
    out(p)
    p = modes.add_parser("fog", help="(1 - alpha) * B + alpha * F, alpha = 1 - exp(-density * d)")
    image(p)
    p.add_argument("dpath", metavar="DEPTH.f32", help="depths: raw little-endian float32, "
                   "(H, W) metres, >= 3e38 where there is no surface")
    size(p)
    number(p, "density", "the fog's density (per metre)")
    for c in ("r", "g", "b"):
        number(p, c, f"the fog colour's {c.upper()} (linear)")
    out(p)
    return ap.parse_args(argv)


def main(argv=None):
    a = parse_args(argv)
    mode, src, out = a.mode, a.src, a.out
    if mode == "blur":
        h, w, sigma = a.h, a.w, a.sigma
        img = read(src, h, w)
        k = 2 * math.ceil(3 * sigma) + 1
        res = cv2.GaussianBlur(img, (k, k), sigmaX=sigma, sigmaY=sigma,
                               borderType=cv2.BORDER_REPLICATE)
        write(out, res)
    elif mode == "darken":
        img = read(src, a.h, a.w)
        amount, factor = a.amount, a.factor
        y = img @ np.array([0.2126, 0.7152, 0.0722])
        res = factor * ((1.0 - amount) * img + amount * y[..., None])
        write(out, res)
    elif mode == "match":
        from skimage.exposure import match_histograms
        img = read(src, a.h, a.w)
        ref = read(a.refp, a.rh, a.rw)
        amount, factor = a.amount, a.factor
        m = match_histograms(img, ref, channel_axis=-1)
        write(out, factor * ((1.0 - amount) * img + amount * m))
    elif mode == "fog":
        h, w = a.h, a.w
        img = read(src, h, w)
        d = read(a.dpath, h, w, 1)
        density = a.density
        color = np.array([a.r, a.g, a.b])
        surface = d < 3e38
        alpha = np.ones_like(d)
        alpha[surface] = 1.0 - np.exp(-density * d[surface])
        res = (1.0 - alpha[..., None]) * img + alpha[..., None] * color
        write(out, res)
    print("ok")


if __name__ == "__main__":
    main()
