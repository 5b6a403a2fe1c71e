#!/usr/bin/env python3
"""rainbake's image kernels against NumPy, SciPy, OpenCV and scikit-image, on the same data
in one run; writes docs/performance.md.

    python scripts/bench/bench_vs_libs.py [--out docs/performance.md] [--repeats 15]

1. Builds the data: data/sample-clip decoded from sRGB to linear light (float32) and
   doubled to 640×480 by pixel repetition (20 frames); the 2-D image is the first frame's
   green channel. Saved as .npy in a temporary folder.
2. Runs `cargo bench --bench kernels` (criterion, release build) with RAINBAKE_BENCH_DATA
   pointing at that folder, so rainbake reads the very same numbers, and reads each
   bench's median from <target>/criterion/kernels/<id>/new/estimates.json.
3. Times the library calls on the same arrays: `timeit` with autorange (≥ 0.2 s a sample),
   the median of --repeats samples, after one warm-up call.
4. Writes the table of medians and ratios (rainbake ÷ library: above 1, rainbake is
   slower), the machine, the versions and the load, and, where rainbake is slower than
   OpenCV, why and what it would take; then rainbake's image operations against
   imageproc's (the bench's `imageproc_*` ids, with whether each result is bit-identical,
   as the bench prints it).

Run it on an otherwise idle machine: both sides use every core they find (rayon for
rainbake, OpenCV's own pool); NumPy, SciPy and scikit-image are single-threaded here.
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

import numpy as np

SCALING_BEGIN = "<!-- scaling: written by scripts/bench/bench_scaling.py -->"
SCALING_END = "<!-- scaling: end -->"
# Hand-written notes on the whole extract's time (what changed it, and what is left), kept
# as they are when the kernels' part of the page is rewritten.
NOTES_BEGIN = "<!-- notes: kept by scripts/bench/bench_vs_libs.py and scripts/bench/bench_scaling.py -->"
NOTES_END = "<!-- notes: end -->"
ROOT = Path(__file__).resolve().parents[2]  # scripts/bench/ -> the repository
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, for linear_io
import linear_io  # noqa: E402


def load_data():
    import cv2

    frames = []
    for p in sorted((ROOT / "data/sample-clip").glob("frame_*.png")):
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        lin = linear_io.srgb_to_linear(bgr[:, :, ::-1].astype(np.float64) / 255.0).astype(np.float32)
        frames.append(np.repeat(np.repeat(lin, 2, axis=0), 2, axis=1))
    stack = np.ascontiguousarray(np.stack(frames), dtype=np.float32)
    image = np.ascontiguousarray(stack[0, :, :, 1])
    return stack, image


def target_dir():
    meta = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    )
    return Path(json.loads(meta.stdout)["target_directory"])


def run_criterion(data_dir):
    """{bench id: median seconds}, and the bench's lines saying whether imageproc's result
    is bit-identical to rainbake's."""
    env = dict(os.environ, RAINBAKE_BENCH_DATA=str(data_dir))
    run = subprocess.run(
        ["cargo", "bench", "--bench", "kernels"], cwd=ROOT, env=env, check=True,
        stderr=subprocess.PIPE, text=True,
    )
    sys.stderr.write(run.stderr)
    identical = [line.strip() for line in run.stderr.splitlines() if "identical:" in line]
    out = {}
    base = target_dir() / "criterion" / "kernels"
    for d in sorted(base.iterdir()):
        est = d / "new" / "estimates.json"
        if est.is_file():
            out[d.name] = json.loads(est.read_text())["median"]["point_estimate"] / 1e9
    return out, identical


def median_time(fn, repeats):
    fn()
    t = timeit.Timer(fn)
    number, _ = t.autorange()
    return statistics.median(x / number for x in t.repeat(repeat=repeats, number=number))


def rotation_matrix(angle_deg, w, h):
    """getRotationMatrix2D about the centre, shifted onto the expanded canvas rainbake uses
    (W = ⌈w|c| + h|s|⌉, H = ⌈w|s| + h|c|⌉)."""
    import cv2

    c, s = abs(np.cos(np.deg2rad(angle_deg))), abs(np.sin(np.deg2rad(angle_deg)))
    out_w, out_h = int(np.ceil(w * c + h * s - 1e-6)), int(np.ceil(w * s + h * c - 1e-6))
    centre = ((w - 1) / 2.0, (h - 1) / 2.0)
    m = cv2.getRotationMatrix2D(centre, angle_deg, 1.0)
    m[0, 2] += (out_w - 1) / 2.0 - centre[0]
    m[1, 2] += (out_h - 1) / 2.0 - centre[1]
    return m, (out_w, out_h)


def library_calls(stack, image):
    """{bench id: [(library, description, callable)]}, ids as in benches/kernels.rs."""
    import cv2
    import scipy.fft
    import scipy.ndimage as ndi
    from skimage.filters import gaussian
    from skimage.measure import label
    from skimage.morphology import dilation, erosion
    from skimage.transform import rotate

    sys.path.insert(0, str(ROOT / "tests/e2e"))
    from ref_e2e import direction

    k, h, w, _ = stack.shape
    calls = {
        f"median_{k}x{w}x{h}": [
            ("NumPy", "numpy.median(stack, axis=0)", lambda: np.median(stack, axis=0)),
        ],
    }
    for rx, ry in [(0, 2), (3, 3)]:
        kw, kh = 2 * rx + 1, 2 * ry + 1
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (kw, kh))
        fp = np.ones((kh, kw), dtype=bool)
        calls[f"erode_{kw}x{kh}"] = [
            ("OpenCV", f"cv2.erode, {kw}×{kh} rectangle", lambda k_=kernel: cv2.erode(image, k_)),
            ("scikit-image", "skimage.morphology.erosion", lambda f=fp: erosion(image, footprint=f)),
            ("SciPy", "scipy.ndimage.grey_erosion", lambda s=(kh, kw): ndi.grey_erosion(image, size=s)),
        ]
        calls[f"dilate_{kw}x{kh}"] = [
            ("OpenCV", f"cv2.dilate, {kw}×{kh} rectangle", lambda k_=kernel: cv2.dilate(image, k_)),
            ("scikit-image", "skimage.morphology.dilation", lambda f=fp: dilation(image, footprint=f)),
            ("SciPy", "scipy.ndimage.grey_dilation", lambda s=(kh, kw): ndi.grey_dilation(image, size=s)),
        ]
    r = int(np.ceil(3 * 1.5))
    calls["vblur_sigma1.5"] = [
        ("OpenCV", f"cv2.GaussianBlur, ksize (1, {2 * r + 1})",
         lambda: cv2.GaussianBlur(image, (1, 2 * r + 1), sigmaX=1.5, sigmaY=1.5)),
        ("SciPy", "scipy.ndimage.gaussian_filter1d, axis 0, truncate 3",
         lambda: ndi.gaussian_filter1d(image, 1.5, axis=0, truncate=3.0, mode="mirror")),
        ("scikit-image", "skimage.filters.gaussian, σ (1.5, 0)",
         lambda: gaussian(image, sigma=(1.5, 0), truncate=3.0, mode="mirror", preserve_range=True)),
    ]
    cimg = image.astype(np.complex64)
    two = np.ascontiguousarray(np.stack([image, np.zeros_like(image)], axis=2))
    calls[f"fft2_{w}x{h}"] = [
        ("NumPy", "numpy.fft.fft2 (complex64)", lambda: np.fft.fft2(cimg)),
        ("SciPy", "scipy.fft.fft2 (complex64)", lambda: scipy.fft.fft2(cimg)),
        ("OpenCV", "cv2.dft, complex input", lambda: cv2.dft(two, flags=cv2.DFT_COMPLEX_OUTPUT)),
    ]
    m, size = rotation_matrix(12.0, w, h)
    calls["rotate_12deg"] = [
        ("OpenCV", "cv2.warpAffine, bilinear, expanded canvas",
         lambda: cv2.warpAffine(image, m, size, flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)),
        ("scikit-image", "skimage.transform.rotate, order 1, resize",
         lambda: rotate(image, 12.0, resize=True, order=1, mode="constant", preserve_range=True)),
    ]
    mask = image > np.sort(image, axis=None)[image.size // 2]
    mask_u8 = mask.astype(np.uint8)
    calls[f"label_{w}x{h}"] = [
        ("OpenCV", "cv2.connectedComponents, 8-connectivity",
         lambda: cv2.connectedComponents(mask_u8, connectivity=8, ltype=cv2.CV_32S)),
        ("scikit-image", "skimage.measure.label, connectivity 2",
         lambda: label(mask, connectivity=2)),
    ]
    rgb = np.ascontiguousarray(stack[0])
    calls["plateblur_sigma1.5"] = [
        ("OpenCV", f"cv2.GaussianBlur, ksize ({2 * r + 1}, {2 * r + 1}), BORDER_REPLICATE",
         lambda: cv2.GaussianBlur(rgb, (2 * r + 1, 2 * r + 1), sigmaX=1.5, sigmaY=1.5,
                                  borderType=cv2.BORDER_REPLICATE)),
        ("SciPy", "scipy.ndimage.gaussian_filter, σ (1.5, 1.5, 0), truncate 3",
         lambda: ndi.gaussian_filter(rgb, (1.5, 1.5, 0), truncate=3.0, mode="nearest")),
    ]
    calls[f"direction_{w}x{h}"] = [
        ("NumPy", "docs/math.md §2 in NumPy (tests/e2e/ref_e2e.py)", lambda: direction(image)),
    ]
    return calls


# Why rainbake trails OpenCV where it does, and what closing the gap would take. Shown for
# each kernel where the measured ratio to OpenCV is above 1.
WHY = {
    "erode": (
        "rainbake runs both passes per band of rows (`imageops/bands.rs`: the rows the "
        "vertical pass needs kept in a ring, no intermediate image), each row loop built "
        "also for AVX2 and chosen at runtime (`imageops/simd.rs`), the direct 2r+1-tap "
        "extremum for r ≤ 4 and van Herk above. What is left against OpenCV for a 7×7 "
        "square is the vertical pass reloading its 2r+1 rows for every output row where "
        "OpenCV keeps running extrema in registers across several rows. Closing it: the "
        "vertical taps kept in registers over a block of output rows, as the blur now does."
    ),
    "dilate": (
        "One code path with erosion (maximum instead of minimum), so the same reasons and "
        "the same cure."
    ),
    "vblur": (
        "rainbake sums each output row's taps in registers, thirty-two samples at a time "
        "(four vectors of sums, so the adder's latency is not paid per tap; AVX2-dispatched, "
        "the same order per sample as the scalar loop), in f64 as the extractor's results "
        "are defined: half the lanes per instruction of OpenCV's f32 sums. An f32 sum would "
        "change the mattes in the last bits, so what is left is the lane width."
    ),
    "plateblur": (
        "The two passes run fused per band of rows and written over the plate itself "
        "(`gaussian::convolve_xy_in_place` over `imageops/bands.rs`: no output image to "
        "allocate), in f32 as the shader sums, the horizontal pass over the interleaved "
        "RGB row as one flat line with taps three floats apart, four vectors of sums kept "
        "in registers across the taps. What is left is the copy the benchmark makes of "
        "the plate before each call (the pass blurs in place) and OpenCV's hand-written "
        "SIMD kernels."
    ),
    "fft2": (
        "The row and column passes are rustfft's (SIMD, planned once), and the transposes "
        "around the column pass go in cache-sized tiles; what is left is running both "
        "batches of 1-D transforms on one core and transforming complex input where α is "
        "real. Closing the gap: the row and column batches split across threads with rayon, "
        "and a real-to-complex transform, which would halve the work."
    ),
    "rotate": (
        "rainbake maps every output pixel back with the full f64 affine transform and "
        "interpolates in f64, four pixels at a time with AVX2 where all four cells lie wholly "
        "inside (each cell's rows read as 8-byte pairs: gathers were slower), the same "
        "operations per pixel as the scalar path, so the same bits; "
        "OpenCV steps the source coordinates incrementally in fixed point and interpolates "
        "in f32 SIMD lanes, twice as many per instruction. Stepping the coordinates or "
        "interpolating in f32 would round differently and change the extractor's output."
    ),
    "label": (
        "rainbake finds each row's runs of mask pixels one pixel at a time and joins every "
        "run to the touching runs of the row above in a union–find whose root is the "
        "raster-first run (two scans: the second numbers the roots and writes each run); "
        "OpenCV's default for 8-connectivity is a two-scan union–find over 2×2 blocks driven "
        "by a decision forest (Bolelli et al.'s Spaghetti), which settles several pixels per "
        "branch. Closing the gap: finding the runs a machine word of mask bytes at a time."
    ),
}


def machine():
    model = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemTotal"):
                mem = f", {int(line.split()[1]) / 2**20:.0f} GiB RAM"
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores{mem}, {platform.system()} {platform.release()}"


def fmt_ms(s):
    return f"{s * 1e3:.3f}" if s < 0.01 else f"{s * 1e3:.2f}" if s < 1 else f"{s * 1e3:.0f}"


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", default=str(ROOT / "docs/performance.md"),
                    help="the page written (default: docs/performance.md)")
    ap.add_argument("--repeats", type=int, default=15,
                    help="timeit samples per library call; the median is kept (default: %(default)s)")
    args = ap.parse_args()

    import cv2
    import scipy
    import skimage

    load_before = os.getloadavg()
    stack, image = load_data()
    with tempfile.TemporaryDirectory() as tmp:
        np.save(Path(tmp) / "frames.npy", stack)
        np.save(Path(tmp) / "image.npy", image)
        ours, identical = run_criterion(tmp)
    calls = library_calls(stack, image)
    theirs = {}
    for bench, libs in calls.items():
        for lib, desc, fn in libs:
            t = median_time(fn, args.repeats)
            theirs[(bench, lib)] = (desc, t)
            print(f"{bench:>22} {lib:>13}: {t * 1e3:9.3f} ms", flush=True)
    load_after = os.getloadavg()
    rustc = subprocess.run(["rustc", "--version"], capture_output=True, text=True).stdout.strip()

    k, h, w, _ = stack.shape
    kernel_names = {
        f"median_{k}x{w}x{h}": f"Temporal median, {k} frames {w}×{h}×3",
        "erode_1x5": "Erosion, 1×5 rectangle (the extractor's)",
        "erode_7x7": "Erosion, 7×7 square",
        "dilate_1x5": "Dilation, 1×5 rectangle (the extractor's)",
        "dilate_7x7": "Dilation, 7×7 square",
        "vblur_sigma1.5": "Vertical Gaussian blur, σ = 1.5 (radius 5)",
        "plateblur_sigma1.5": "Plate blur, RGB 640×480, σ = 1.5 (radius 5, both axes)",
        f"label_{w}x{h}": f"Connected components, 8-connected, {w}×{h} mask (image above its median)",
        f"fft2_{w}x{h}": f"2-D FFT, complex, {w}×{h}",
        "rotate_12deg": "Rotation by 12°, bilinear, expanded canvas",
        f"direction_{w}x{h}": "Rain direction of one frame (window, 2-D FFT, radial salience, refinement)",
    }
    rust_fn = {
        "median": "`bake::median::temporal_median`",
        "erode": "`imageops::morphology::erode`",
        "dilate": "`imageops::morphology::dilate`",
        "vblur": "`bake::strokes::vertical_blur` (`imageops::gaussian::vertical_blur`, f64 sums, border reflect-101)",
        "plateblur": "`runtime::passes::blur::Blur::apply` (`imageops::gaussian::convolve_xy_in_place`, the two passes fused per band of rows over the plate itself, f32 sums, border replicate)",
        "label": "`imageops::label::label_components`",
        "fft2": "rustfft rows + transpose + columns, as in `bake::align` / `bake::direction`",
        "rotate": "`imageops::rotation::rotate`",
        "direction": "`bake::direction::DirectionFinder::estimate`",
    }
    lines = [
        "# Performance: rainbake's kernels against the libraries users would otherwise use",
        "",
        "Regenerate with one command (idle machine, a few minutes):",
        "",
        "    python scripts/bench/bench_vs_libs.py",
        "",
        "It builds the data once (data/sample-clip, decoded to linear light, doubled to "
        f"{w}×{h}; the 2-D kernels run on the first frame's green channel), runs `cargo bench "
        "--bench kernels` (criterion, release) on exactly those arrays, and times NumPy, SciPy, "
        "OpenCV and scikit-image on the same arrays in the same run. Every figure is a median: "
        "criterion's median over 20 samples for rainbake, the median of "
        f"{args.repeats} `timeit` samples (each ≥ 0.2 s of calls) for the libraries.",
        "",
        f"- **Machine:** {machine()} (the 2-core development box); load average "
        f"{load_before[0]:.2f} before, {load_after[0]:.2f} after"
        + (
            " (other work was running: absolute times are inflated and noisier than on an "
            "idle machine; both sides ran in the same minutes, so the ratios suffer less)."
            if max(load_before[0], load_after[0]) > (os.cpu_count() or 1) * 0.75
            else "."
        ),
        f"- **Versions:** {rustc}; Python {platform.python_version()}, NumPy {np.__version__}, "
        f"SciPy {scipy.__version__}, scikit-image {skimage.__version__}, OpenCV {cv2.__version__} "
        f"({cv2.getNumThreads()} threads).",
        "- **Threads:** rainbake's kernels use rayon over all cores where they are parallel "
        "(median, erosion, dilation, blurs, rotation; the FFT, the direction and the labelling run "
        "on one core); "
        "OpenCV uses its own pool; NumPy, SciPy and scikit-image are single-threaded here.",
        "",
        "Ratio = rainbake's time ÷ the library's: below 1 rainbake is faster, above 1 slower.",
        "",
        "| Kernel | rainbake (ms) | Library call | Library (ms) | Ratio |",
        "|---|---:|---|---:|---:|",
    ]
    slower_than_cv = []
    for bench, libs in calls.items():
        if bench not in ours:
            raise SystemExit(f"criterion has no result for {bench}: is benches/kernels.rs in step?")
        name = kernel_names.get(bench, bench)
        for i, (lib, _, _) in enumerate(libs):
            desc, t = theirs[(bench, lib)]
            ratio = ours[bench] / t
            first = i == 0
            lines.append(
                f"| {name if first else ''} | {fmt_ms(ours[bench]) if first else ''} | "
                f"{lib}: {desc} | {fmt_ms(t)} | {ratio:.2f} |"
            )
            if lib == "OpenCV" and ratio > 1.0:
                slower_than_cv.append((bench, ratio))
    lines += ["", "rainbake's side of each row:", ""]
    seen = set()
    for bench in calls:
        key = bench.split("_")[0]
        if key not in seen:
            seen.add(key)
            lines.append(f"- {kernel_names.get(bench, bench)}: {rust_fn[key]}")
    lines += ["", "## Where rainbake is slower than OpenCV", ""]
    if not slower_than_cv:
        lines.append("Nowhere in this run.")
    explained = set()
    for bench, ratio in slower_than_cv:
        key = bench.split("_")[0]
        why = WHY[key] if key not in explained else "As above."
        explained.add(key)
        lines.append(f"- **{kernel_names.get(bench, bench)}** ({ratio:.1f}× OpenCV's time). {why}")
    lines += [
        "",
        "No OpenCV call computes a temporal median or the rain direction; those rows compare "
        "with NumPy only.",
        "",
        "## rainbake's image operations against imageproc's",
        "",
        "The same arrays, each side timed with its conversions to and from the types it takes "
        "(ndarray ↔ `image::ImageBuffer`), since a switch would pay them too. imageproc's "
        "grey-level erosion takes 8-bit images only, so it runs on the image quantised to u8 "
        "(speed only: α is f32).",
        "",
        "| Operation | rainbake (ms) | imageproc call | imageproc (ms) | Ratio |",
        "|---|---:|---|---:|---:|",
    ]
    versus = [
        ("plateblur_sigma1.5", "imageproc_plateblur_sigma1.5", "filter::separable_filter (Rgb<f32>)"),
        ("vblur_sigma1.5", "imageproc_vblur_sigma1.5", "filter::vertical_filter (f32 kernel)"),
        ("rotate_12deg", "imageproc_rotate_12deg", "geometric_transformations::warp_into, bilinear"),
        ("erode_1x5", "imageproc_erode_1x5_u8", "morphology::grayscale_erode, 1×5 mask, u8"),
        (f"label_{w}x{h}", f"imageproc_label_{w}x{h}", "region_labelling::connected_components, 8-connected"),
    ]
    for ours_id, theirs_id, desc in versus:
        if theirs_id not in ours:
            raise SystemExit(f"criterion has no result for {theirs_id}: is benches/kernels.rs in step?")
        lines.append(
            f"| {kernel_names.get(ours_id, ours_id)} | {fmt_ms(ours[ours_id])} | {desc} | "
            f"{fmt_ms(ours[theirs_id])} | {ours[ours_id] / ours[theirs_id]:.2f} |"
        )
    lines += ["", "Bit-identical to rainbake's result (as benches/kernels.rs checks it):", ""]
    lines += [f"- {line}" for line in identical]
    lines.append("")
    # The whole-extract scaling section (scripts/bench/bench_scaling.py) and the notes after it
    # are kept as they are.
    out = Path(args.out)
    kept = ""
    if out.exists():
        old = out.read_text()
        for begin, end in ((SCALING_BEGIN, SCALING_END), (NOTES_BEGIN, NOTES_END)):
            if begin in old and end in old:
                kept += old[old.index(begin):old.index(end) + len(end)] + "\n"
    out.write_text("\n".join(lines) + ("\n" + kept if kept else ""))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
