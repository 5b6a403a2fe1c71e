"""Rain rendered by rainbake next to real rain: regenerates docs/realism.md and its figures.

Usage: python scripts/docs/realism.py REAL_CLIP [--frames A-B] [--out DIR] [--doc docs/realism.md]
       [--rainbake target/release/rainbake]

1. Bakes REAL_CLIP (a folder of frames of real rain, e.g. NTURain's ra1) with
   `rainbake extract --alpha --background`: the real rain's matte α and the clean plate.
2. Renders rain over that clean plate with a camera matched to the clip (see `choose`
   below for how exposure, field of view and rate are chosen) and writes its α
   (`render --alpha`).
3. Runs `rainbake extract` on the rendered frames too, so real and rendered rain are also
   compared through the same extraction.
4. Measures every isolated streak of each α the same way (length and width at half maximum
   of its line density along and across its axis, peak α, orientation) and the coverage
   (share of pixels with α > 0.01), and writes the table, histograms and 3× crops.

The real clip is documentation data only: no test reads it.
"""
import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
from skimage import measure

ALPHA_FLOOR = 0.01     # coverage threshold, and the floor of a streak's support
SEED_FRACTION = 0.25   # a streak is a connected region of α above this share of the frame's p99.9


def run(cmd):
    print("$", " ".join(str(c) for c in cmd), flush=True)
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"failed ({r.returncode}): {r.stderr}")
    return r.stdout


def read_alpha(path):
    a = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if a is None:
        sys.exit(f"{path}: cannot read")
    return a.astype(np.float64) / (65535.0 if a.dtype == np.uint16 else 255.0)


def half_max_extent(profile):
    """Length (in samples) over which a non-negative profile is at least half its peak,
    with linear interpolation at both crossings."""
    p = np.asarray(profile, float)
    if p.size == 0 or p.max() <= 0:
        return 0.0
    h = 0.5 * p.max()
    above = np.nonzero(p >= h)[0]
    i0, i1 = above[0], above[-1]
    left = i0 - (p[i0] - h) / (p[i0] - p[i0 - 1]) if i0 > 0 else float(i0) - 0.5
    right = i1 + (p[i1] - h) / (p[i1] - p[i1 + 1]) if i1 + 1 < p.size else float(i1) + 0.5
    return float(right - left)


def streaks(alpha):
    """Per isolated streak: length and width at half maximum of the line density (α summed
    across / along the principal axis, in one-pixel bins), peak α and orientation in
    degrees from vertical (positive clockwise on screen, the pack's convention)."""
    # Relative to the frame's brightest streaks, but never below twice the coverage floor:
    # far drops leave a faint haze of α well under 0.01 that is not a streak.
    seed = max(SEED_FRACTION * np.quantile(alpha, 0.999), 2 * ALPHA_FLOOR)
    labels = measure.label(alpha > seed, connectivity=2)
    support = measure.label(alpha > ALPHA_FLOOR, connectivity=2)
    out = []
    for region in measure.regionprops(labels, intensity_image=alpha):
        if region.area < 3:
            continue
        # Isolated: its support region holds no other seed region.
        sup = support[region.coords[0][0], region.coords[0][1]]
        mask = support == sup
        if len(np.unique(labels[mask & (labels > 0)])) > 1:
            continue
        ys, xs = np.nonzero(mask)
        if ys.min() == 0 or xs.min() == 0 or ys.max() == alpha.shape[0] - 1 or xs.max() == alpha.shape[1] - 1:
            continue  # cut by the frame's edge
        w = alpha[ys, xs]
        cy, cx = np.average(ys, weights=w), np.average(xs, weights=w)
        cov = np.cov(np.vstack([xs - cx, ys - cy]), aweights=w)
        evals, evecs = np.linalg.eigh(cov)
        axis = evecs[:, 1]  # (x, y) of the largest spread
        if axis[1] < 0:
            axis = -axis
        across = np.array([-axis[1], axis[0]])
        t = (xs - cx) * axis[0] + (ys - cy) * axis[1]
        s = (xs - cx) * across[0] + (ys - cy) * across[1]
        # One-pixel bins: the pixels are the samples, so a one-pixel-wide line is 1 px wide.
        along = np.bincount(np.round(t - t.min()).astype(int), weights=w)
        side = np.bincount(np.round(s - s.min()).astype(int), weights=w)
        length = half_max_extent(along)
        width = half_max_extent(side)
        # Screen angle from vertical, positive clockwise: D = (−sin θ, cos θ).
        theta = np.degrees(np.arctan2(-axis[0], axis[1]))
        out.append((length, width, float(w.max()), theta))
    return np.array(out).reshape(-1, 4)


def coverage(alpha):
    return float((alpha > ALPHA_FLOOR).mean())


def measure_set(paths):
    rows, covs = [], []
    for p in paths:
        a = read_alpha(p)
        rows.append(streaks(a))
        covs.append(coverage(a))
    s = np.vstack(rows) if rows else np.zeros((0, 4))
    return s, float(np.median(covs)) if covs else 0.0


def histogram_panel(title, values, lo, hi, colours, labels, w=300, h=150, bins=24):
    img = np.full((h + 40, w + 20, 3), 255, np.uint8)
    cv2.putText(img, title, (10, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    edges = np.linspace(lo, hi, bins + 1)
    hists = [np.histogram(np.clip(v, lo, hi), edges)[0] / max(len(v), 1) for v in values]
    top = max(max(hh.max() for hh in hists), 1e-9)
    bw = w / bins
    for k, (hh, col) in enumerate(zip(hists, colours)):
        for i, c in enumerate(hh):
            x0 = int(10 + i * bw + k * bw / len(hists))
            x1 = int(10 + i * bw + (k + 1) * bw / len(hists)) - 1
            y = int(h + 24 - c / top * (h - 10))
            cv2.rectangle(img, (x0, y), (x1, h + 24), col, -1)
    cv2.putText(img, f"{lo:g}", (6, h + 38), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1)
    cv2.putText(img, f"{hi:g}", (w - 10, h + 38), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1)
    for k, (lab, col) in enumerate(zip(labels, colours)):
        cv2.putText(img, lab, (w - 120, 34 + 14 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.38, col, 1, cv2.LINE_AA)
    return img


def crop3(img, cx, cy, size=80):
    h, w = img.shape[:2]
    x0 = int(np.clip(cx - size // 2, 0, w - size))
    y0 = int(np.clip(cy - size // 2, 0, h - size))
    c = img[y0:y0 + size, x0:x0 + size]
    return cv2.resize(c, (3 * size, 3 * size), interpolation=cv2.INTER_NEAREST)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("clip", metavar="REAL_CLIP", help="a folder of frames of real rain (NTURain's ra1)")
    ap.add_argument("--frames", default="1-8", metavar="A-B",
                    help="the real clip's frames extracted, 1-based, inclusive (default: %(default)s)")
    ap.add_argument("--out", default="out/realism", metavar="DIR",
                    help="where packs, frames and α go (default: %(default)s)")
    ap.add_argument("--doc", default="docs/realism.md",
                    help="the page written; its figures go beside it (default: %(default)s)")
    ap.add_argument("--rainbake", default="target/release/rainbake",
                    help="the rainbake binary (default: %(default)s)")
    ap.add_argument("--hfov", type=float, default=50.0,
                    help="the horizontal field of view assumed for the clip, degrees (default: %(default)s)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rb = args.rainbake

    # 1. The real rain.
    real_pack = out / "real.rainpack"
    run([rb, "extract", args.clip, "--frames", args.frames, "-o", real_pack, "--force", "-q",
         "--alpha", out / "real_alpha", "--background", out / "plate.png",
         "--report", out / "real_report.json", "--hfov", args.hfov])
    report = json.loads((out / "real_report.json").read_text())
    real_alpha = sorted((out / "real_alpha").glob("*.png"))
    real, real_cov = measure_set(real_alpha)
    if len(real) == 0:
        sys.exit("no isolated streak in the real clip's α")
    real_med = np.median(real, axis=0)
    plate = cv2.imread(str(out / "plate.png"), cv2.IMREAD_UNCHANGED)
    h, w = plate.shape[:2]

    # 2. The camera, matched to the clip (`choose`): the field of view is an assumption
    # (ra1's lens is not documented; 50° is a normal lens on the 640-px width). The
    # exposure is solved from the real streaks' median length: a drop at depth z falling
    # at v(d) paints f·v·T/z + f·d/z px, so T scales the length linearly; one render at a
    # trial exposure measures the median, and T is rescaled to the real one. The rate is
    # then scaled so the coverage matches (coverage grows with the drop count).
    def render(tag, exposure, rate, frames="0-3", gain=1.0):
        scene = out / f"scene_{tag}.toml"
        scene.write_text(
            f"[camera]\nwidth = {w}\nheight = {h}\nhfov_deg = {args.hfov}\n"
            f"exposure_s = {exposure:.6f}\nfps = 25\n"
            f"[rain]\nrate_mm_h = {rate:.4f}\nnear = 0.5\nfar = 12.0\ndirection = \"pack\"\n"
            f"[lighting]\nopacity_gain = {gain:.4f}\n"
            f"[plate]\nframes = \"{(out / 'plate.png').resolve()}\"\n")
        frames_dir = out / f"frames_{tag}"
        run([rb, "render", real_pack, "--scene", scene, "--out", frames_dir, "--device", "cpu",
             "--frames", frames, "--alpha", out / f"alpha_{tag}", "-q"])
        return frames_dir, sorted((out / f"alpha_{tag}").glob("*.png"))

    exposure, rate = 0.02, 5.0
    for it in range(3):
        _, alphas = render(f"fit{it}", exposure, rate)
        s, cov = measure_set(alphas)
        if len(s) == 0:
            rate *= 2
            continue
        print(f"fit {it}: exposure {exposure * 1000:.2f} ms, rate {rate:.2f} mm/h -> median length "
              f"{np.median(s[:, 0]):.2f} px (real {real_med[0]:.2f}), coverage {cov:.4f} (real {real_cov:.4f}), "
              f"{len(s)} streaks", flush=True)
        exposure *= real_med[0] / max(np.median(s[:, 0]), 1e-3)
        rate *= real_cov / max(cov, 1e-6)
        exposure = float(np.clip(exposure, 1e-4, 0.5))
        # Marshall–Palmer over 0.5–12 m at 640×480 and 50°: 15 mm/h is about 10⁶ drops, the
        # renderer's limit.
        rate = float(np.clip(rate, 0.1, 15.0))
    frames_dir, alphas = render("final", exposure, rate, frames="0-7")
    rend, rend_cov = measure_set(alphas)
    # The artist's lever, for the look: the gain that brings the median peak α to the real
    # one (reported, never part of the physical comparison).
    gain = float(real_med[2] / max(np.median(rend[:, 2]), 1e-6)) if len(rend) else 1.0
    gain_dir, gain_alphas = render("gain", exposure, rate, frames="0-7", gain=gain)
    gained, gained_cov = measure_set(gain_alphas)

    # 3. The rendered frames through the same extraction. A render over a still plate has no
    # sensor noise, so `extract`'s sparsity prior (κ robust σ of each pixel's own noise)
    # would keep streaks far fainter than any the real clip could show; the real clip's
    # noise is added first: σ from its reference frame against its clean plate where its
    # α is zero (1.4826 × the median absolute difference), per channel, in 8-bit units.
    real_files = sorted(p for p in Path(args.clip).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    first = int(args.frames.split("-")[0])
    ref = cv2.imread(str(real_files[first - 1 + report["reference_frame"]])).astype(np.float64)
    plate8 = cv2.imread(str(out / "plate.png"), cv2.IMREAD_UNCHANGED).astype(np.float64)
    if plate8.max() > 255:
        plate8 /= 257.0
    dry = read_alpha(real_alpha[report["reference_frame"]]) == 0
    sigma = [1.4826 * np.median(np.abs(ref[..., c] - plate8[..., c])[dry]) for c in range(3)]
    noisy_dir = out / "frames_final_noisy"
    noisy_dir.mkdir(exist_ok=True)
    rng = np.random.default_rng(1)
    for f in sorted(frames_dir.glob("*.png")):
        img = cv2.imread(str(f)).astype(np.float64)
        img += rng.normal(0.0, 1.0, img.shape) * np.array(sigma)
        cv2.imwrite(str(noisy_dir / f.name), np.clip(img.round(), 0, 255).astype(np.uint8))
    run([rb, "extract", noisy_dir, "-o", out / "rendered.rainpack", "--force", "-q",
         "--alpha", out / "rendered_alpha", "--hfov", args.hfov])
    re_ex, re_ex_cov = measure_set(sorted((out / "rendered_alpha").glob("*.png")))

    # 4. Table, histograms, crops.
    names = ["streak length (px)", "streak width (px)", "peak α", "orientation (°)"]
    sets = [("real (extract)", real, real_cov), ("render (α layer)", rend, rend_cov),
            ("render (extract)", re_ex, re_ex_cov), (f"render ×{gain:.1f} (α layer)", gained, gained_cov)]
    rows = []
    misses = []
    for k, name in enumerate(names):
        cells = [f"{np.median(s[:, k]):.2f}" if len(s) else "—" for _, s, _ in sets]
        ref = real_med[k]
        for label, s, _ in sets[1:3]:
            if len(s) == 0:
                continue
            m = np.median(s[:, k])
            # Orientation: compare the angle itself (degrees), the others relatively.
            off = abs(m - ref) / max(abs(ref), 1e-9) if k != 3 else abs(m - ref) / 90.0
            if off > 0.25:
                misses.append(f"{name}, {label}: {m:.2f} against {ref:.2f}")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    covs = [f"{c:.4f}" for _, _, c in sets]
    rows.append("| coverage (α > 0.01) | " + " | ".join(covs) + " |")
    for label, _, c in sets[1:3]:
        if abs(c - real_cov) / max(real_cov, 1e-9) > 0.25:
            misses.append(f"coverage, {label}: {c:.4f} against {real_cov:.4f}")
    rows.append("| isolated streaks measured | " + " | ".join(str(len(s)) for _, s, _ in sets) + " |")

    # BGR: red, green, blue, purple. OpenCV's font is ASCII only.
    colours = [(40, 40, 200), (40, 160, 40), (200, 120, 30), (160, 60, 160)]
    labels = ["real (extract)", "render (alpha layer)", "render (extract)", f"render x{gain:.1f} (alpha)"]
    ranges = [(0, 30), (0, 8), (0, 0.3), (-45, 45)]
    titles = ["streak length (px)", "streak width (px)", "peak alpha", "orientation (deg)"]
    panels = [histogram_panel(t, [s[:, k] for _, s, _ in sets], lo, hi, colours, labels)
              for k, (t, (lo, hi)) in enumerate(zip(titles, ranges))]
    grid = np.vstack([np.hstack(panels[:2]), np.hstack(panels[2:])])
    docs = Path(args.doc).parent
    cv2.imwrite(str(docs / "realism-histograms.png"), grid)

    real_frames = sorted(p for p in Path(args.clip).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    a, b = (int(x) for x in args.frames.split("-"))
    mid = real_frames[(a + b) // 2 - 1]
    real_img = cv2.imread(str(mid))
    rend_img = cv2.imread(str(sorted(frames_dir.glob("*.png"))[0]))
    gain_img = cv2.imread(str(sorted(gain_dir.glob("*.png"))[0]))
    crops = []
    bar = np.full((240, 4, 3), 255, np.uint8)
    for cx, cy in [(w // 4, h // 3), (w // 2, h // 2), (3 * w // 4, 2 * h // 3)]:
        crops.append(np.hstack([crop3(real_img, cx, cy), bar, crop3(rend_img, cx, cy), bar,
                                crop3(gain_img, cx, cy)]))
    sheet = np.vstack([np.vstack([c, np.full((4, c.shape[1], 3), 255, np.uint8)]) for c in crops])
    cv2.imwrite(str(docs / "realism-crops.png"), sheet)
    # The central half of each frame: the real clip is research data, shown as an excerpt.
    y0, x0 = h // 4, w // 4
    side = np.hstack([real_img[y0:y0 + h // 2, x0:x0 + w // 2], np.full((h // 2, 6, 3), 255, np.uint8),
                      gain_img[y0:y0 + h // 2, x0:x0 + w // 2]])
    cv2.imwrite(str(docs / "realism-side-by-side.png"), side)

    miss_text = "\n".join(f"- **missed:** {m}" for m in misses) or "- every median is within 25% of the real one."
    doc = f"""# Rendered rain next to real rain

Regenerate with `python scripts/docs/realism.py RA1_FOLDER --frames {args.frames}` (after
`cargo build --release`; RA1_FOLDER holds the clip's frames). The real clip
is `{Path(args.clip).name}` (NTURain real rain ra1: 640×480, a slow pan, which `extract`
aligns), frames {args.frames}; it is documentation data only and no test reads it. It is
research data from Chen, Tan, Hou, Chau and Li, "Robust video content alignment and
compensation for rain removal in a CNN framework" (CVPR 2018), shown here only as excerpts;
the clip itself is not part of the repository.

## How the camera was matched

- **Field of view: {args.hfov:g}°**, assumed (the clip's lens is not documented; a normal lens).
- **Direction:** `rain.direction = "pack"`, the clip's measured screen direction
  ({report['direction_deg']:+.2f}°, confidence {report['direction_confidence']:.2f}).
- **Exposure: {exposure * 1000:.2f} ms**, solved from the real streaks' median length: the
  length of a drop's streak is linear in the exposure (f·v·T/z + f·d/z), so a trial render
  is measured and T rescaled to the real median, three times.
- **Rate: {rate:.2f} mm/h** (Marshall–Palmer counts and sizes, drops from 0.5 to 12 m), scaled
  with the exposure until the coverage (share of pixels with α > 0.01) matched.
- Opacity: the physical default (∫α dA = the drop's projected area).

Length and coverage are therefore fitted; width, peak α and orientation are the
independent checks.

## Streak statistics (medians)

| measure | real (extract) | render (α layer) | render (extract) | render ×{gain:.1f} (α layer) |
|---|---|---|---|---|
{chr(10).join(rows)}

Every isolated streak of every frame's α is measured the same way: its length and width are
the extents at half maximum of its line density (α summed across and along its principal
axis), its peak is the largest α, its orientation the principal axis in degrees from
vertical. "render (extract)" runs `rainbake extract` on the rendered frames with the real
clip's sensor noise added (σ = {', '.join(f'{v:.2f}' for v in sigma)} of 255 in B, G, R, measured on its
reference frame where its α is zero), so real and rendered rain also pass through the same
solver and the same noise-scaled sparsity prior, which keeps only streaks that beat the
noise.

Targets: every median of the physical render within 25% of the real one (orientation:
within 25% of 90°).

{miss_text}

Why they miss, where they do: the physical render is **fainter than the real rain**. The
physical default gives a streak the drop's own projected area (∫α dA = π(f·D/2z)²); at the
exposure that matches the real streaks' length, its streaks peak near
{np.median(rend[:, 2]) if len(rend) else 0:.3f} against the real clip's {real_med[2]:.3f}, and once the real clip's
sensor noise is added, `extract` keeps only {len(re_ex)} of them (coverage {re_ex_cov:.4f}
against {real_cov:.4f}): most rendered rain is below the noise the real rain stands out of.
The few streaks that survive are the nearest drops', short and one pixel wide, hence the
misses in length and width of that column too. Two causes are plausible and not yet
separated: the rain colour (a drop refracts a wide cone of the environment, sky included,
while the environment here is built from the plate, which holds no sky) and the drop
population (real streaks of this length and ∫α are 2 mm drops at about 1 m; Marshall–Palmer
in a 0.5–12 m volume puts few drops that near). **Width**: real streaks are also spread by
the lens, defocus and compression; the render is a pinhole unless `[camera] f_number` is
set. The last column shows the artist's lever (`lighting.opacity_gain = {gain:.1f}`), which
raises every streak, the far haze included (hence its coverage).

![Histograms of the streak measures](realism-histograms.png)

*Red: real rain; green: the render's own α; blue: the render through `extract`; purple:
the render with the opacity gain.*

## Side by side

![A real rainy frame and rainbake's render over the same clean plate](realism-side-by-side.png)

*Left: the centre of frame {mid.name} of the real clip. Right: the same region of
rainbake's render over the clean plate extracted from it (opacity gain {gain:.1f}).*

![3× crops: real (left), physical render (middle), render with the gain (right)](realism-crops.png)

*3× crops: the real clip (left), the physical default (middle), `opacity_gain = {gain:.1f}`
(right).*
"""
    Path(args.doc).write_text(doc)
    print(doc)


if __name__ == "__main__":
    main()
