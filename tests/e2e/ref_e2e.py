#!/usr/bin/env python3
"""Independent references for the end-to-end test (tests/e2e/main.rs), run on the artefacts
of one real `rainbake extract` of data/sample-clip. Inputs and outputs are float32 .npy
files; results that are numbers are printed as one JSON object.

  ref_e2e.py median FRAMES.npy OUT.npy
      numpy.median over axis 0 of a (K, H, W, 3) float32 stack.

  ref_e2e.py morph_sk IN.npy ERODED.npy DILATED.npy RADIUS_X RADIUS_Y
      skimage.morphology.erosion, then dilation of IN (each from IN), footprint a
      (2·RADIUS_Y+1) × (2·RADIUS_X+1) rectangle of ones.

  ref_e2e.py direction ALPHA.npy
      docs/math.md §2 with numpy.fft for every frame of a (K, H, W) stack: mean removed, Hann
      window, |F| averaged along radial lines psi in [0, 180) (bilinear in the unshifted
      spectrum, normalised frequency rho from 3 bins of the shorter side up to 0.5), the best
      line on a 0.5° grid refined on a 0.001° grid. Prints {"frames": [deg, ...],
      "clip": deg} with the clip angle the mean of the per-frame line angles (doubled-angle
      average, so 89° and -89° average to 90°, not 0°).

  ref_e2e.py metrics TRUTH_DIR BG.npy MEDIAN.npy ALPHA.npy FRAMES.npy
      Reads the ground truth itself (TRUTH_DIR/truth.json, background.png: 16-bit sRGB
      decoded here with the IEC 61966-2-1 curve; alpha_NNNN.png: 16-bit, value / 65535,
      read with cv2). skimage.metrics PSNR and SSIM (data_range 1, channel_axis 2) of
      rainbake's background and of the temporal median against the true background; α
      RMSE and mean SSIM against the true α, for rainbake's α and for the per-pixel α
      computed from the median background with the true colour (docs/math.md §1 closed form
      with μ = 0, clamped: the per-pixel baseline).

  ref_e2e.py sh PANO.npy BANDS
      e_lm,j = ∫ E_j(ω) Y_lm(ω) dω of a panorama taken as constant over each texel, in
      rainbake's equirectangular convention (row r, column c: θ = π(r+½)/H from +y,
      λ = 2π((c+½)/W − ½), direction (sin θ sin λ, cos θ, −sin θ cos λ)), by a tensor
      Gauss–Legendre rule (scipy.special.roots_legendre, 4 × 4 nodes per texel, in cos θ and
      λ). Real SH from scipy's complex sph_harm_y without the Condon–Shortley phase, polar
      axis +z, φ = atan2(y, x) (rainbake's convention, src/light/sh.rs). Prints
      {"coefficients": [[r, g, b], ...]}.
"""

import argparse
import json

import numpy as np


def real_sh(bands, x, y, z):
    """Real orthonormal SH at unit directions (arrays), shape (bands², N)."""
    from scipy.special import sph_harm_y

    theta = np.arccos(np.clip(z, -1.0, 1.0))
    phi = np.arctan2(y, x)
    out = np.zeros((bands * bands, x.size))
    for l in range(bands):
        for m in range(0, l + 1):
            c = sph_harm_y(l, m, theta, phi)
            if m == 0:
                out[l * (l + 1)] = c.real
            else:
                s = np.sqrt(2.0) * (-1.0) ** m
                out[l * (l + 1) + m] = s * c.real
                out[l * (l + 1) - m] = s * c.imag
    return out


def sh_quadrature(pano, bands, nodes=4):
    from scipy.special import roots_legendre

    h, w, _ = pano.shape
    g, gw = roots_legendre(nodes)
    coef = np.zeros((bands * bands, 3))
    dl = 2 * np.pi / w
    # Longitude nodes and weights of every column (texel-constant in λ).
    lam = (
        2 * np.pi * (np.arange(w)[:, None] / w - 0.5) + dl * (g[None, :] + 1) / 2
    ).ravel()
    lam_w = np.tile(gw * dl / 2, w)
    col = np.repeat(np.arange(w), nodes)
    for r in range(h):
        # cos θ runs from cos(πr/H) down to cos(π(r+1)/H); dω = d(cos θ) dλ.
        u0, u1 = np.cos(np.pi * r / h), np.cos(np.pi * (r + 1) / h)
        for gi, wi in zip(g, gw):
            u = (u0 + u1) / 2 + (u0 - u1) / 2 * gi
            s = np.sqrt(max(0.0, 1 - u * u))
            x, y, z = s * np.sin(lam), np.full(lam.shape, u), -s * np.cos(lam)
            ysh = real_sh(bands, x, y, z)  # (n, nodes·W)
            weight = lam_w * wi * (u0 - u1) / 2
            e = pano[r, col, :].astype(np.float64)  # (nodes·W, 3)
            coef += (ysh * weight[None, :]) @ e
    return coef


def direction(a):
    h, w = a.shape
    a = a.astype(np.float64)
    a = a - a.mean()
    F = np.abs(np.fft.fft2(a * np.outer(np.hanning(h), np.hanning(w))))
    rmin = 3.0 / min(w, h)
    dr = 1.0 / max(w, h)
    n = int(np.floor((0.5 - rmin) / dr)) + 1
    rho = rmin + np.arange(n) * dr

    def sal(psi):
        p = np.deg2rad(np.atleast_1d(psi))[:, None]
        kx = rho[None, :] * np.cos(p) * w
        ky = rho[None, :] * np.sin(p) * h
        x0, y0 = np.floor(kx), np.floor(ky)
        fx, fy = kx - x0, ky - y0
        xi, yi = x0.astype(int) % w, y0.astype(int) % h
        xj, yj = (xi + 1) % w, (yi + 1) % h
        v = (1 - fy) * ((1 - fx) * F[yi, xi] + fx * F[yi, xj]) + fy * (
            (1 - fx) * F[yj, xi] + fx * F[yj, xj]
        )
        return v.mean(axis=1)

    coarse = np.arange(360) * 0.5
    b = coarse[np.argmax(sal(coarse))]
    fine = b + np.linspace(-0.5, 0.5, 1001)
    psi = fine[np.argmax(sal(fine))] % 180.0
    # A line at ψ in the spectrum is a streak along D ⟂ (cos ψ, sin ψ): θ = ψ (docs/math.md §2,
    # with D = (−sin θ, cos θ)), wrapped into (−90°, 90°].
    return float(psi - 180.0 if psi > 90.0 else psi)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    cmds = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND",
                             help="median, morph_sk, direction, metrics or sh "
                             "(each: COMMAND --help)")
    p = cmds.add_parser("median", help="numpy.median over axis 0 of a (K, H, W, 3) stack")
    p.add_argument("frames", metavar="FRAMES.npy", help="the (K, H, W, 3) float32 stack")
    p.add_argument("out", metavar="OUT.npy", help="the median, float32")
    p = cmds.add_parser("morph_sk", help="skimage erosion and dilation by a rectangle")
    p.add_argument("src", metavar="IN.npy", help="the 2-D input")
    p.add_argument("eroded", metavar="ERODED.npy", help="the erosion of IN, float32")
    p.add_argument("dilated", metavar="DILATED.npy", help="the dilation of IN, float32")
    p.add_argument("rx", type=int, metavar="RADIUS_X",
                   help="half width of the rectangle (it is 2 RADIUS_X + 1 wide)")
    p.add_argument("ry", type=int, metavar="RADIUS_Y",
                   help="half height of the rectangle (it is 2 RADIUS_Y + 1 high)")
    p = cmds.add_parser("direction", help="the rain direction of every frame and the clip")
    p.add_argument("alpha", metavar="ALPHA.npy", help="the (K, H, W) stack of α")
    p = cmds.add_parser("metrics", help="background and α scores against the ground truth")
    p.add_argument("truth_dir", metavar="TRUTH_DIR",
                   help="truth.json, background.png and alpha_NNNN.png of the clip")
    p.add_argument("bg", metavar="BG.npy", help="rainbake's background (H, W, 3)")
    p.add_argument("med", metavar="MEDIAN.npy", help="the temporal median (H, W, 3)")
    p.add_argument("al", metavar="ALPHA.npy", help="rainbake's α (K, H, W)")
    p.add_argument("frames", metavar="FRAMES.npy", help="the frames (K, H, W, 3), linear")
    p = cmds.add_parser("sh", help="SH coefficients of an equirectangular panorama")
    p.add_argument("pano", metavar="PANO.npy", help="the (H, W, 3) panorama")
    p.add_argument("bands", type=int, metavar="BANDS", help="SH bands (BANDS² coefficients)")
    return ap.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    cmd = args.cmd
    if cmd == "median":
        frames = np.load(args.frames)
        assert frames.dtype == np.float32
        np.save(args.out, np.median(frames, axis=0).astype(np.float32))
    elif cmd == "morph_sk":
        from skimage.morphology import dilation, erosion

        a = np.load(args.src)
        rx, ry = args.rx, args.ry
        fp = np.ones((2 * ry + 1, 2 * rx + 1), dtype=bool)
        np.save(args.eroded, erosion(a, footprint=fp).astype(np.float32))
        np.save(args.dilated, dilation(a, footprint=fp).astype(np.float32))
    elif cmd == "direction":
        alpha = np.load(args.alpha)
        per = [direction(a) for a in alpha]
        doubled = np.deg2rad(2 * np.array(per))
        clip = np.rad2deg(np.arctan2(np.sin(doubled).mean(), np.cos(doubled).mean())) / 2
        print(json.dumps({"frames": per, "clip": float(clip)}))
    elif cmd == "metrics":
        import cv2
        from skimage.metrics import peak_signal_noise_ratio as psnr
        from skimage.metrics import structural_similarity as ssim

        truth_dir = args.truth_dir
        bg, med, al, frames = (
            np.load(p).astype(np.float64) for p in (args.bg, args.med, args.al, args.frames)
        )
        info = json.load(open(f"{truth_dir}/truth.json"))
        c = np.array(info["rain_color"], dtype=np.float64)
        raw = cv2.imread(f"{truth_dir}/background.png", cv2.IMREAD_UNCHANGED)
        assert raw.dtype == np.uint16, raw.dtype
        v = raw[:, :, ::-1].astype(np.float64) / 65535.0
        tb = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
        ta = []
        for k in range(1, frames.shape[0] + 1):
            m = cv2.imread(f"{truth_dir}/alpha_{k:04d}.png", cv2.IMREAD_UNCHANGED)
            assert m.dtype == np.uint16 and m.ndim == 2, (m.dtype, m.shape)
            ta.append(m.astype(np.float64) / 65535.0)
        ta = np.stack(ta)
        d = c[None, None, None, :] - med[None]
        num = (d * (frames - med[None])).sum(axis=3)
        den = (d * d).sum(axis=3)
        base = np.clip(np.where(den > 1e-12, num / np.maximum(den, 1e-12), 0.0), 0, 1)
        out = {
            "bg_psnr": psnr(tb, bg, data_range=1.0),
            "bg_ssim": ssim(tb, bg, data_range=1.0, channel_axis=2),
            "median_psnr": psnr(tb, med, data_range=1.0),
            "median_ssim": ssim(tb, med, data_range=1.0, channel_axis=2),
            "alpha_rmse": float(np.sqrt(np.mean((ta - al) ** 2))),
            "alpha_ssim": float(np.mean([ssim(t, a, data_range=1.0) for t, a in zip(ta, al)])),
            "median_alpha_rmse": float(np.sqrt(np.mean((ta - base) ** 2))),
            "median_alpha_ssim": float(
                np.mean([ssim(t, a, data_range=1.0) for t, a in zip(ta, base)])
            ),
        }
        print(json.dumps(out))
    elif cmd == "sh":
        pano = np.load(args.pano)
        bands = args.bands
        print(json.dumps({"coefficients": sh_quadrature(pano, bands).tolist()}))


if __name__ == "__main__":
    main()
