#!/usr/bin/env python3
"""Reference implementations for rainbake's image operations (src/imageops/, used by src/bake/strokes/).

The Rust tests (tests/strokes.rs) write float32 .npy inputs to a temporary folder, run this
script once per operation and compare the .npy it writes with their own results. Every
output is float32 (labels included: exact below 2**24).

    ref_morph.py rotate_cv  IN OUT ANGLE_DEG OUT_W OUT_H   cv2.warpAffine(getRotationMatrix2D)
    ref_morph.py rotate_sk  IN OUT ANGLE_DEG OUT_W OUT_H   skimage.transform.warp, order 1
    ref_morph.py erode      IN OUT RADIUS_X RADIUS_Y       cv2.erode, rectangle, default border
    ref_morph.py dilate     IN OUT RADIUS_X RADIUS_Y       cv2.dilate, rectangle, default border
    ref_morph.py vblur      IN OUT SIGMA RADIUS            cv2.GaussianBlur, ksize (1, 2r+1)
    ref_morph.py label      IN OUT                         skimage.measure.label(connectivity=2)

Rotation geometry (both rotate_* commands): the input's centre ((w-1)/2, (h-1)/2) maps to
the output's centre ((OUT_W-1)/2, (OUT_H-1)/2); the rotation is getRotationMatrix2D's with
ANGLE_DEG (counter-clockwise on screen for positive angles), bilinear, zero outside.
"""

import argparse

import numpy as np


def rotation_matrix(angle_deg, w, h, out_w, out_h):
    import cv2

    centre = ((w - 1) / 2.0, (h - 1) / 2.0)
    m = cv2.getRotationMatrix2D(centre, angle_deg, 1.0)
    # Shift so the input centre lands on the (possibly larger) output's centre.
    m[0, 2] += (out_w - 1) / 2.0 - centre[0]
    m[1, 2] += (out_h - 1) / 2.0 - centre[1]
    return m


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ops = ap.add_subparsers(dest="op", required=True, metavar="OP",
                            help="the operation (each: OP --help)")

    def files(p):
        p.add_argument("src", metavar="IN", help="the input: a 2-D float32 .npy")
        p.add_argument("dst", metavar="OUT", help="the output .npy (float32)")

    for op, lib in (("rotate_cv", "cv2.warpAffine(getRotationMatrix2D)"),
                    ("rotate_sk", "skimage.transform.warp, order 1")):
        p = ops.add_parser(op, help=lib)
        files(p)
        p.add_argument("angle", type=float, metavar="ANGLE_DEG",
                       help="degrees, counter-clockwise on screen for positive angles")
        p.add_argument("out_w", type=int, metavar="OUT_W", help="the output's width (pixels)")
        p.add_argument("out_h", type=int, metavar="OUT_H", help="the output's height (pixels)")
    for op, lib in (("erode", "cv2.erode"), ("dilate", "cv2.dilate")):
        p = ops.add_parser(op, help=f"{lib}, rectangle, default border")
        files(p)
        p.add_argument("rx", type=int, metavar="RADIUS_X",
                       help="half width of the rectangle (it is 2 RADIUS_X + 1 wide)")
        p.add_argument("ry", type=int, metavar="RADIUS_Y",
                       help="half height of the rectangle (it is 2 RADIUS_Y + 1 high)")
    p = ops.add_parser("vblur", help="cv2.GaussianBlur, ksize (1, 2r+1)")
    files(p)
    p.add_argument("sigma", type=float, metavar="SIGMA", help="the Gaussian's sigma (pixels)")
    p.add_argument("radius", type=int, metavar="RADIUS",
                   help="the kernel's radius r (the kernel is 2r+1 taps, vertical)")
    p = ops.add_parser("label", help="skimage.measure.label(connectivity=2) of IN > 0.5")
    files(p)
    return ap.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    op, src, dst = args.op, args.src, args.dst
    a = np.load(src).astype(np.float32)
    if op == "rotate_cv":
        import cv2

        angle, out_w, out_h = args.angle, args.out_w, args.out_h
        m = rotation_matrix(angle, a.shape[1], a.shape[0], out_w, out_h)
        out = cv2.warpAffine(
            a,
            m,
            (out_w, out_h),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0.0,
        )
    elif op == "rotate_sk":
        from skimage.transform import AffineTransform, warp

        angle, out_w, out_h = args.angle, args.out_w, args.out_h
        m = rotation_matrix(angle, a.shape[1], a.shape[0], out_w, out_h)
        forward = np.vstack([m, [0.0, 0.0, 1.0]])
        # warp wants the map from output coordinates to input coordinates.
        inverse = AffineTransform(matrix=np.linalg.inv(forward))
        out = warp(
            a.astype(np.float64),
            inverse,
            output_shape=(out_h, out_w),
            order=1,
            mode="constant",
            cval=0.0,
            preserve_range=True,
        )
    elif op in ("erode", "dilate"):
        import cv2

        rx, ry = args.rx, args.ry
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * rx + 1, 2 * ry + 1))
        fn = cv2.erode if op == "erode" else cv2.dilate
        out = fn(a, kernel)
    elif op == "vblur":
        import cv2

        sigma, radius = args.sigma, args.radius
        out = cv2.GaussianBlur(a, (1, 2 * radius + 1), sigmaX=sigma, sigmaY=sigma)
    elif op == "label":
        from skimage.measure import label

        out = label(a > 0.5, connectivity=2)
    np.save(dst, np.ascontiguousarray(out, dtype=np.float32))


if __name__ == "__main__":
    main()
