#!/usr/bin/env python3
"""Independent references for the light tests (tests/light.rs), printed as JSON.

  ref_sh.py sh BANDS X,Y,Z [X,Y,Z ...]
      Real SH Y_lm, k = l(l+1)+m, from scipy's complex sph_harm_y (which includes the
      Condon-Shortley phase) converted to rainbake's convention (no CS phase, polar axis
      +z, phi = atan2(y, x)):  Y_l0 = Re Y_l^0,  Y_lm = sqrt2 (-1)^m Re Y_l^m,
      Y_l,-m = sqrt2 (-1)^m Im Y_l^m  (m > 0).  Prints a list of lists.

  ref_sh.py power P N
      P_n = int_0^{pi/2} w_n(g) sin 2g dg for n = 1..N with scipy.integrate.quad, the
      Fresnel reflectance written the textbook way (mean of s and p).  Prints a list.
"""
import argparse
import json

import numpy as np
from scipy.integrate import quad
from scipy.special import sph_harm_y


def real_sh(bands, d):
    x, y, z = d / np.linalg.norm(d)
    theta = np.arccos(np.clip(z, -1.0, 1.0))
    phi = np.arctan2(y, x)
    out = []
    for l in range(bands):
        for m in range(-l, l + 1):
            c = sph_harm_y(l, abs(m), theta, phi)
            if m == 0:
                out.append(float(c.real))
            elif m > 0:
                out.append(float(np.sqrt(2) * (-1) ** m * c.real))
            else:
                out.append(float(np.sqrt(2) * (-1) ** m * c.imag))
    return out


def fresnel(g, p):
    cg = np.cos(g)
    sb = np.sin(g) / p
    cb = np.sqrt(1 - sb * sb)
    rs = ((cg - p * cb) / (cg + p * cb)) ** 2
    rp = ((cb - p * cg) / (cb + p * cg)) ** 2
    return 0.5 * (rs + rp)


def w(n, g, p):
    r = fresnel(g, p)
    return r if n == 1 else (1 - r) ** 2 * r ** (n - 2)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    cmds = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND",
                             help="sh or power (each: COMMAND --help)")
    p = cmds.add_parser("sh", help="real SH values at directions, a list of lists")
    p.add_argument("bands", type=int, metavar="BANDS", help="SH bands (BANDS² values each)")
    # REMAINDER, not "*": a direction may start with "-" ("-5.1e-1,0e0,8.6e-1"), which
    # argparse would otherwise read as an option.
    p.add_argument("dirs", nargs=argparse.REMAINDER, metavar="X,Y,Z",
                   help="directions (normalised here), each X,Y,Z with no spaces")
    p = cmds.add_parser("power", help="P_n for n = 1..N by scipy.integrate.quad, a list")
    p.add_argument("p", type=float, metavar="P", help="the relative refractive index")
    p.add_argument("n_max", type=int, metavar="N", help="the largest n")
    return ap.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    cmd = args.cmd
    if cmd == "sh":
        bands = args.bands
        dirs = [np.array([float(v) for v in a.split(",")]) for a in args.dirs]
        print(json.dumps([real_sh(bands, d) for d in dirs]))
    elif cmd == "power":
        p = args.p
        n_max = args.n_max
        res = []
        for n in range(1, n_max + 1):
            v, _ = quad(lambda g: w(n, g, p) * np.sin(2 * g), 0, np.pi / 2,
                        epsabs=1e-14, epsrel=1e-13, limit=500)
            res.append(v)
        print(json.dumps(res))


if __name__ == "__main__":
    main()
