#!/usr/bin/env python3
"""Independent NumPy reference of rainbake's stroke compositing (docs/math.md §4, §7).

Reads a frame dump written by `rainbake render --dump-particles` (or Renderer::dump),
the pack's atlas.png and the plate frame, and renders the frame again from the particles
alone: its own projection to screen quads, its own real SH basis (scipy's complex
`sph_harm_y` turned real, without the Condon–Shortley phase, as src/light/sh.rs defines
it), the closed-form zonal rotation t_lm(v) = sqrt(4π/(2l+1)) z_l Y_lm(v), the colour
C_j = Σ t_lm e_lm,j, C' = C + c·B, and "over" blending far to near.

Usage: ref_composite.py DUMP.json ATLAS.png PLATE.png OUT.f32
OUT.f32 receives height × width × 4 little-endian float32: linear R, G, B and the rain α.
Only `prt = "closed_form"` is reproduced (the baked table is not in the dump).
"""

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np
from scipy.special import sph_harm_y

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, for linear_io
import linear_io  # noqa: E402


def real_sh(bands, d):
    """Real orthonormal SH at unit direction d, index l(l+1)+m, no Condon–Shortley."""
    x, y, z = d
    theta = np.arccos(np.clip(z, -1.0, 1.0))
    phi = np.mod(np.arctan2(y, x), 2 * np.pi)
    out = np.zeros(bands * bands)
    for l in range(bands):
        for m in range(0, l + 1):
            c = complex(sph_harm_y(l, m, theta, phi))
            if m == 0:
                out[l * (l + 1)] = c.real
            else:
                # scipy's P_l^m carries (−1)^m; remove it.
                s = np.sqrt(2.0) * (-1.0) ** m
                out[l * (l + 1) + m] = s * c.real
                out[l * (l + 1) - m] = s * c.imag
    return out


def self_check():
    d = np.array([0.36, 0.48, 0.8])
    y = real_sh(2, d)
    c1 = np.sqrt(3 / (4 * np.pi))
    want = [0.5 / np.sqrt(np.pi), c1 * d[1], c1 * d[2], c1 * d[0]]
    assert np.allclose(y, want, atol=1e-12), (y, want)


def half_max_span(profile):
    """Distance between the first and last crossings of half the maximum, each linear
    between samples one apart, zero beyond both ends (pack::atlas::half_max_span)."""
    half = 0.5 * profile.max()
    if half <= 0:
        return 0.0
    idx = np.nonzero(profile >= half)[0]
    first, last = idx[0], idx[-1]
    before = profile[first - 1] if first > 0 else 0.0
    after = profile[last + 1] if last + 1 < len(profile) else 0.0
    cross = lambda a, b: 0.5 if abs(b - a) < 1e-12 else np.clip((half - a) / (b - a), 0, 1)
    return (last + cross(profile[last], after)) - (first - 1 + cross(before, profile[first]))


def stroke_matte(atlas, dx, dy, axis, hl, hw, cell, cw, ch, cols):
    """The cell's matte stretched over the quad at offsets (dx, dy) from its centre, and
    whether each offset is inside the quad."""
    a = dx * axis[0] + dy * axis[1]
    b = dx * axis[1] - dy * axis[0]
    inside = (np.abs(a) <= hl) & (np.abs(b) <= hw)
    # Cell coordinates between texel centres, bilinear, clamped to the cell.
    u = np.clip((b / hw + 1) * 0.5 * cw - 0.5, 0, cw - 1)
    v = np.clip((a / hl + 1) * 0.5 * ch - 0.5, 0, ch - 1)
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    u1, v1 = np.minimum(u0 + 1, cw - 1), np.minimum(v0 + 1, ch - 1)
    fu, fv = u - u0, v - v0
    ox, oy = (cell % cols) * cw, (cell // cols) * ch
    t = lambda yy, xx: atlas[oy + yy, ox + xx]
    m = (t(v0, u0) * (1 - fu) + t(v0, u1) * fu) * (1 - fv) + (t(v1, u0) * (1 - fu) + t(v1, u1) * fu) * fv
    return m, inside


def cell_shape(atlas, cell, cw, ch, cols):
    """Length and width (half maximum of the row and column sums), fill (Σα over that
    rectangle) and peak of one atlas cell."""
    ox, oy = (cell % cols) * cw, (cell // cols) * ch
    m = atlas[oy : oy + ch, ox : ox + cw]
    length = float(np.clip(half_max_span(m.sum(axis=1)), 1.0, ch))
    width = float(np.clip(half_max_span(m.sum(axis=0)), 0.5, cw))
    return length, width, m.sum() / (length * width), m.max()


def parse_args():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("dump", metavar="DUMP.json", help="the frame dump (JSON) of `rainbake render --dump-particles`")
    ap.add_argument("atlas", metavar="ATLAS.png", help="the pack's atlas.png (8-bit greyscale mattes)")
    ap.add_argument("plate", metavar="PLATE.png", help="the plate frame the particles were rendered over (8-bit sRGB)")
    ap.add_argument("out", metavar="OUT.f32",
                    help="the output: height × width × 4 little-endian float32")
    return ap.parse_args()


def main():
    args = parse_args()
    dump_path, atlas_path, plate_path, out_path = args.dump, args.atlas, args.plate, args.out
    self_check()
    dump = json.load(open(dump_path))
    if "frames" in dump:
        dump = dump["frames"][0]
    cam = dump["camera"]
    W, H = cam["width"], cam["height"]
    fx, fy, cx, cy = cam["fx"], cam["fy"], cam["cx"], cam["cy"]
    near, far = cam["near"], cam["far"]
    light = dump["lighting"]
    assert light["prt"] == "closed_form", "the reference reproduces the closed form only"
    assert dump.get("lens") is None, "the reference reproduces the pinhole only"
    bands = light["bands"]
    env = np.array(light["env_sh"], dtype=np.float64)  # (bands², 3)
    zonal = np.array(light["zonal"], dtype=np.float64)  # (bands, 3)
    comp = light["compensation"]
    cw, ch = dump["atlas"]["cell_width"], dump["atlas"]["cell_height"]
    cols = dump["atlas"]["columns"]
    cells = dump["strokes"]
    physical = dump["opacity"] == "physical"
    gain, min_width = dump["opacity_gain"], dump["min_width_px"]

    atlas = cv2.imread(atlas_path, cv2.IMREAD_GRAYSCALE).astype(np.float64) / 255.0
    shapes = [cell_shape(atlas, c, cw, ch, cols) for c in cells]
    bgr = cv2.imread(plate_path, cv2.IMREAD_COLOR)
    plate = linear_io.srgb_to_linear(bgr[:, :, ::-1].astype(np.float64) / 255.0)
    assert plate.shape[:2] == (H, W), (plate.shape, W, H)

    # Funk–Hecke weights per coefficient: sqrt(4π/(2l+1)) z_l,j e_lm,j.
    lk = np.array([int(np.floor(np.sqrt(k))) for k in range(bands * bands)])
    fh = np.sqrt(4 * np.pi / (2 * lk + 1))[:, None] * zonal[lk] * env

    quads = []
    for p in dump["particles"]:
        s, e = np.array(p["start"]), np.array(p["end"])
        z0, z1 = -s[2], -e[2]
        if not (near < z0 <= far and near < z1 <= far):
            continue
        s0 = np.array([cx + fx * s[0] / z0, cy - fy * s[1] / z0])
        s1 = np.array([cx + fx * e[0] / z1, cy - fy * e[1] / z1])
        zm = 0.5 * (z0 + z1)
        diam = np.sqrt(fx * fy) * p["diameter_m"] / zm
        delta = s1 - s0
        travel = np.hypot(*delta)
        axis = delta / travel if travel > 1e-9 else np.array([0.0, 1.0])
        length_px, width_px, fill, peak = shapes[p["matte"]]
        streak = travel + max(diam, 1.0)
        if physical:
            # ∫α over the image = the drop's projected area π d²/4.
            w_eff = max(diam, min_width)
            a_scale = (np.pi * diam * diam / 4) / (fill * streak * w_eff)
        else:
            w_eff = max(diam, 1.0)
            a_scale = min(diam, 1.0)
        coverage = a_scale * gain * fill * streak * w_eff  # the ∫α the rule means
        a_scale = min(a_scale * gain, 1.0 / max(peak, 1e-6))
        half_len = 0.5 * ch * streak / length_px
        half_wid = 0.5 * cw * w_eff / width_px
        if w_eff < dump["exact_width_px"]:
            # Narrow strokes: α scaled so the pixel centres the quad covers (anywhere, not
            # only in the image) sum to that ∫α.
            c = 0.5 * (s0 + s1)
            r = int(np.ceil(half_len + half_wid)) + 2
            gy, gx = np.mgrid[int(c[1]) - r : int(c[1]) + r + 1, int(c[0]) - r : int(c[0]) + r + 1]
            m, inside = stroke_matte(atlas, gx + 0.5 - c[0], gy + 0.5 - c[1], axis, half_len, half_wid, cells[p["matte"]], cw, ch, cols)
            total = np.where(inside, m, 0.0).sum()
            if total > 0:
                a_scale = min(coverage / total, 1.0 / max(peak, 1e-6))
        color = real_sh(bands, np.array(p["view_dir"])) @ fh
        quads.append((zm, p["id"], 0.5 * (s0 + s1), axis, half_len, half_wid, a_scale, cells[p["matte"]], color))
    quads.sort(key=lambda q: (-q[0], q[1]))

    layer = np.zeros((H, W, 4))
    ys, xs = np.mgrid[0:H, 0:W]
    px, py = xs + 0.5, ys + 0.5
    for zm, _, c, axis, hl, hw, a_scale, matte, color in quads:
        ext = abs(axis[0] * hl) + abs(axis[1] * hw), abs(axis[1] * hl) + abs(axis[0] * hw)
        x0, x1 = int(max(0, np.floor(c[0] - ext[0]))), int(min(W, np.ceil(c[0] + ext[0]) + 1))
        y0, y1 = int(max(0, np.floor(c[1] - ext[1]))), int(min(H, np.ceil(c[1] + ext[1]) + 1))
        if x0 >= x1 or y0 >= y1:
            continue
        dx, dy = px[y0:y1, x0:x1] - c[0], py[y0:y1, x0:x1] - c[1]
        m, inside = stroke_matte(atlas, dx, dy, axis, hl, hw, matte, cw, ch, cols)
        alpha = np.where(inside, m * a_scale, 0.0)
        B = plate[y0:y1, x0:x1]
        src_rgb = alpha[..., None] * (color[None, None, :] + comp * B)
        dst = layer[y0:y1, x0:x1]
        keep = (1 - alpha)[..., None]
        dst[..., :3] = src_rgb + keep * dst[..., :3]
        dst[..., 3] = alpha + (1 - alpha) * dst[..., 3]

    out = np.empty((H, W, 4), dtype=np.float32)
    out[..., :3] = layer[..., :3] + (1 - layer[..., 3:4]) * plate
    out[..., 3] = layer[..., 3]
    out.astype("<f4").tofile(out_path)
    print(json.dumps({"quads": len(quads), "width": W, "height": H}))


if __name__ == "__main__":
    main()
