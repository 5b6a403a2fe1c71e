#!/usr/bin/env python3
"""Generates rainbake's sample clips with ground truth (and the splatter mattes).

    python scripts/data/make_sample_data.py     # writes everything under data/

Two clips of synthetic rain over a CC0 scikit-image photograph, 320x240:

* data/sample-clip/        heavy rain: >= 30 % of pixels rained on in every frame and
                           the temporal median visibly biased towards the rain colour;
* data/sample-clip-light/  sparse rain (a few % of pixels): the median is already good.

Ground truth lives outside the clip folders (the clip loader reads every image in a
clip folder): data/truth/<clip>/{background.png, alpha_NNNN.png, truth.json}.

The rain is drawn with OpenCV, independently of rainbake, following the image model of
docs/math.md §1, I = (1 - α) S + α C, evaluated in LINEAR light. Every random choice comes
from a fixed seed, so a rerun rewrites byte-identical files (for the same library
versions, pinned in scripts/ci/requirements.txt).

Direction convention (shared with the Rust code): θ in degrees from vertical, positive
clockwise on screen; in pixel coordinates (x right, y down) drops fall along
D = (-sin θ, cos θ), so a positive θ makes streak tops lean right.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import skimage
import skimage.data

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, for linear_io
from linear_io import linear_to_srgb, srgb_to_linear  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]  # scripts/data/ -> the repository
DATA = ROOT / "data"
WIDTH, HEIGHT = 320, 240
PNG_OPTS = [cv2.IMWRITE_PNG_COMPRESSION, 9]
# Coverage threshold of the brief: a pixel counts as rained on when α > 0.01.
COVER_EPS = 0.01


# --- colour ---------------------------------------------------------------------------
# The sRGB curve both ways is linear_io's (IEC 61966-2-1, float64, so the truth is exact).
# Local, not linear_io.psnr: math.log10 and inf at zero MSE, so truth.json stays bit-exact.
def psnr(a: np.ndarray, b: np.ndarray, peak: float = 1.0) -> float:
    mse = float(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2))
    return float("inf") if mse == 0.0 else 10.0 * math.log10(peak * peak / mse)


# --- images ---------------------------------------------------------------------------
IMAGES = {
    # name: (loader, licence text quoted from the function's docstring in skimage 0.25)
    "chelsea": (
        skimage.data.chelsea,
        "CC0 by the photographer (Stefan van der Walt); 'No copyright restrictions.' "
        "(scikit-image skimage.data.chelsea docstring, file skimage/data/chelsea.png)",
    ),
    "coffee": (
        skimage.data.coffee,
        "CC0 by the photographer (Rachel Michetti), courtesy of Pikolo Espresso Bar; "
        "'No copyright restrictions.' (scikit-image skimage.data.coffee docstring, "
        "file skimage/data/coffee.png)",
    ),
}


def load_background(name: str) -> np.ndarray:
    """The photo, scaled to cover 320x240 and centre-cropped, as LINEAR float64 RGB.

    Resampling happens in linear light (averaging encoded values darkens edges). The
    result is snapped to the 16-bit sRGB grid background.png stores, so the truth file
    decodes to exactly the S the frames were made from.
    """
    rgb8 = IMAGES[name][0]()
    lin = srgb_to_linear(rgb8 / 255.0).astype(np.float32)
    h, w = lin.shape[:2]
    scale = max(WIDTH / w, HEIGHT / h)
    nw, nh = max(WIDTH, round(w * scale)), max(HEIGHT, round(h * scale))
    lin = cv2.resize(lin, (nw, nh), interpolation=cv2.INTER_AREA)
    x0, y0 = (nw - WIDTH) // 2, (nh - HEIGHT) // 2
    lin = lin[y0 : y0 + HEIGHT, x0 : x0 + WIDTH].astype(np.float64)
    enc16 = np.round(linear_to_srgb(lin) * 65535.0)
    return srgb_to_linear(enc16 / 65535.0)


# --- rain -----------------------------------------------------------------------------
@dataclass
class RainParams:
    name: str
    image: str
    seed: int
    frames: int
    direction_deg: float
    rain_color: tuple[float, float, float]
    # Drops that persist from frame to frame, stepping along D by a fraction of their
    # streak length, so one streak covers overlapping pixels in consecutive frames.
    persistent_drops: int
    step_fraction: tuple[float, float]
    # Streaks drawn afresh at random positions in every frame.
    fresh_streaks: int
    length: tuple[float, float]
    opacity: tuple[float, float]
    widths: tuple[int, ...]
    width_probs: tuple[float, ...]
    blur: tuple[int, int]
    jitter_deg: float = 1.0
    noise_sigma_8bit: float = 0.5


def fall_dir(theta_deg: float) -> np.ndarray:
    """D = (-sin θ, cos θ) in (x right, y down) pixel coordinates (see module docstring)."""
    t = math.radians(theta_deg)
    return np.array([-math.sin(t), math.cos(t)])


def motion_kernel(length: int, d: np.ndarray) -> np.ndarray:
    """A normalised anti-aliased line kernel of `length` pixels along d (camera exposure)."""
    k = length + 2 + ((length + 2) % 2 == 0)
    c = (k - 1) / 2.0
    half = (length - 1) / 2.0
    canvas = np.zeros((k, k), np.uint8)
    s = 16  # 4 fractional bits
    p0 = (round((c - half * d[0]) * s), round((c - half * d[1]) * s))
    p1 = (round((c + half * d[0]) * s), round((c + half * d[1]) * s))
    cv2.line(canvas, p0, p1, 255, 1, cv2.LINE_AA, 4)
    ker = canvas.astype(np.float32)
    return ker / ker.sum()


@dataclass
class Streak:
    x: float  # top end of the streak, pixels
    y: float
    length: float
    width: int
    opacity: float
    theta: float  # degrees, per-streak jitter around the clip direction
    blur: int
    step: float  # pixels per frame along D (persistent drops only)


def random_streak(rng: np.random.Generator, p: RainParams, y_range: tuple[float, float]) -> Streak:
    length = float(math.exp(rng.uniform(math.log(p.length[0]), math.log(p.length[1]))))
    theta = p.direction_deg + float(rng.uniform(-p.jitter_deg, p.jitter_deg))
    d = fall_dir(theta)
    # Extend the x range so slanted streaks enter through the side edges too.
    slack = abs(d[0]) * (HEIGHT + length) + 4
    x = float(rng.uniform(-slack if d[0] > 0 else -4, WIDTH + (slack if d[0] < 0 else 4)))
    return Streak(
        x=x,
        y=float(rng.uniform(*y_range)),
        length=length,
        width=int(rng.choice(p.widths, p=p.width_probs)),
        opacity=float(rng.uniform(*p.opacity)),
        theta=theta,
        blur=int(rng.integers(p.blur[0], p.blur[1] + 1)),
        step=float(rng.uniform(*p.step_fraction)) * length,
    )


def splat_streak(trans: np.ndarray, s: Streak) -> None:
    """Multiplies 1 - α_s of one streak into the transmittance `trans` (over-compositing:
    α = 1 - Π(1 - α_s))."""
    d = fall_dir(s.theta)
    x1, y1 = s.x + s.length * d[0], s.y + s.length * d[1]
    pad = s.width + s.blur + 3
    bx0 = int(math.floor(min(s.x, x1))) - pad
    by0 = int(math.floor(min(s.y, y1))) - pad
    bx1 = int(math.ceil(max(s.x, x1))) + pad
    by1 = int(math.ceil(max(s.y, y1))) + pad
    # Clip to the frame early: nothing to draw when the box misses it.
    fx0, fy0, fx1, fy1 = max(bx0, 0), max(by0, 0), min(bx1, WIDTH), min(by1, HEIGHT)
    if fx0 >= fx1 or fy0 >= fy1:
        return
    patch = np.zeros((by1 - by0, bx1 - bx0), np.uint8)
    sh = 16
    p0 = (round((s.x - bx0) * sh), round((s.y - by0) * sh))
    p1 = (round((x1 - bx0) * sh), round((y1 - by0) * sh))
    cv2.line(patch, p0, p1, 255, s.width, cv2.LINE_AA, 4)
    a = patch.astype(np.float32) * np.float32(s.opacity / 255.0)
    a = cv2.filter2D(a, -1, motion_kernel(s.blur, d), borderType=cv2.BORDER_CONSTANT)
    a = np.clip(a, 0.0, 1.0)
    sub = a[fy0 - by0 : fy1 - by0, fx0 - bx0 : fx1 - bx0]
    trans[fy0:fy1, fx0:fx1] *= 1.0 - sub.astype(np.float64)


def make_alphas(p: RainParams) -> list[np.ndarray]:
    rng = np.random.default_rng(p.seed)
    drops = [random_streak(rng, p, (-60.0, HEIGHT)) for _ in range(p.persistent_drops)]
    alphas = []
    for _ in range(p.frames):
        trans = np.ones((HEIGHT, WIDTH), np.float64)
        for s in drops:
            splat_streak(trans, s)
        for _ in range(p.fresh_streaks):
            splat_streak(trans, random_streak(rng, p, (-60.0, HEIGHT)))
        alpha = 1.0 - trans
        # Snap to the 16-bit grid of alpha_NNNN.png so the truth is exact.
        alphas.append(np.round(np.clip(alpha, 0.0, 1.0) * 65535.0) / 65535.0)
        # Advance persistent drops; respawn above the frame once a streak has left it.
        for i, s in enumerate(drops):
            d = fall_dir(s.theta)
            s.x += s.step * d[0]
            s.y += s.step * d[1]
            if s.y > HEIGHT + 2 or s.x < -80 or s.x > WIDTH + 80:
                drops[i] = random_streak(rng, p, (-s.length - 40.0, -s.length))
    return alphas


# --- writing --------------------------------------------------------------------------
def write_png(path: Path, img: np.ndarray) -> None:
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), img, PNG_OPTS):
        raise OSError(f"cannot write {path}")


def clear_dir(path: Path, pattern: str) -> None:
    path.mkdir(parents=True, exist_ok=True)
    for f in path.glob(pattern):
        f.unlink()


def make_clip(p: RainParams) -> dict:
    S = load_background(p.image)
    C = np.round(np.array(p.rain_color) * 65535.0) / 65535.0
    alphas = make_alphas(p)
    noise_rng = np.random.default_rng(p.seed + 1)

    clip_dir = DATA / p.name
    truth_dir = DATA / "truth" / p.name
    clear_dir(clip_dir, "*.png")
    clear_dir(truth_dir, "*")

    frames_lin = []
    clean_lin = []  # the same frames without rain: the median's noise floor
    bg_enc = linear_to_srgb(S) * 255.0
    for k, a in enumerate(alphas, start=1):
        # docs/math.md §1: I = (1 - α) S + α C, in linear light.
        lin = (1.0 - a[..., None]) * S + a[..., None] * C
        enc = linear_to_srgb(lin) * 255.0
        # Static camera, but a sensor that is not artificially clean: σ ≈ 0.5/255.
        noise = noise_rng.normal(0.0, p.noise_sigma_8bit, enc.shape)
        frame8 = np.clip(np.round(enc + noise), 0, 255).astype(np.uint8)
        clean_lin.append(srgb_to_linear(np.clip(np.round(bg_enc + noise), 0, 255) / 255.0))
        write_png(clip_dir / f"frame_{k:04d}.png", frame8)
        write_png(truth_dir / f"alpha_{k:04d}.png", np.round(a * 65535.0).astype(np.uint16))
        frames_lin.append(srgb_to_linear(frame8 / 255.0))
    write_png(truth_dir / "background.png", np.round(linear_to_srgb(S) * 65535.0).astype(np.uint16))

    # Measurements, on what was written (the 8-bit frames as a loader decodes them).
    stack = np.stack(frames_lin)
    med = np.median(stack, axis=0)
    amat = np.stack(alphas)
    cover = (amat > COVER_EPS).mean(axis=(1, 2))
    rained_frames = (amat > COVER_EPS).sum(axis=0)
    stats = {
        "alpha_coverage_min": float(cover.min()),
        "alpha_coverage_mean": float(cover.mean()),
        "alpha_coverage_max": float(cover.max()),
        "alpha_mean": float(amat.mean()),
        "median_psnr_db": psnr(med, S),
        "median_psnr_srgb_db": psnr(linear_to_srgb(med), linear_to_srgb(S)),
        "median_psnr_no_rain_db": psnr(np.median(np.stack(clean_lin), axis=0), S),
        "frame0_psnr_db": psnr(stack[0], S),
        "pixels_never_clear_fraction": float((rained_frames == p.frames).mean()),
        "pixels_rained_in_majority_fraction": float((rained_frames * 2 > p.frames).mean()),
        "median_mean_bias_linear": float((med - S).mean()),
    }
    truth = {
        "rain_color": [float(c) for c in C],
        "direction_deg": p.direction_deg,
        "direction_convention": "degrees from vertical, positive clockwise on screen; "
        "fall direction in pixel coords (x right, y down) D = (-sin θ, cos θ)",
        "frames": p.frames,
        "width": WIDTH,
        "height": HEIGHT,
        "image": f"skimage.data.{p.image}() (scikit-image {skimage.__version__}), scaled to "
        "cover 320x240 in linear light (cv2.INTER_AREA) and centre-cropped",
        "licence": IMAGES[p.image][1],
        **{k: round(v, 6) for k, v in stats.items()},
        "psnr_space": "median_psnr_db: linear light, peak 1, per-channel temporal median "
        "(numpy: mean of the two middle values for an even count) of the decoded 8-bit "
        "frames vs background; median_psnr_srgb_db: same on sRGB-encoded values; "
        "median_psnr_no_rain_db: the same frames without rain (noise floor)",
        "coverage_threshold": COVER_EPS,
        "alpha_encoding": "alpha_NNNN.png 16-bit greyscale, alpha = value / 65535 (linear)",
        "background_encoding": "background.png 16-bit RGB, sRGB-encoded linear background "
        "(decode value/65535 with the IEC 61966-2-1 curve)",
        "frame_encoding": "frame_NNNN.png 8-bit sRGB RGB of I = (1-alpha) S + alpha C in "
        "linear light, plus Gaussian noise sigma = %.2f/255 on encoded values" % p.noise_sigma_8bit,
        "jitter_deg": p.jitter_deg,
        "seed": p.seed,
    }
    write_json(truth_dir / "truth.json", truth)
    stats["direction_structure_tensor_deg"] = verify_clip(p, clip_dir, truth_dir)
    truth["direction_structure_tensor_deg"] = round(stats["direction_structure_tensor_deg"], 3)
    write_json(truth_dir / "truth.json", truth)
    return {"name": p.name, "frames": p.frames, **stats}


def write_json(path: Path, obj: dict) -> None:
    with open(path, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=2, ensure_ascii=False)
        f.write("\n")


def structure_tensor_angle(alpha: np.ndarray) -> float:
    """The streak direction of a matte, in the θ convention of the module docstring,
    measured independently of how it was drawn: the structure tensor's eigenvector of
    least gradient energy runs along the streaks. Scharr, not Sobel: Sobel's anisotropy
    pulls thin near-vertical lines ~0.8° towards vertical."""
    gx = cv2.Scharr(alpha, cv2.CV_64F, 1, 0)
    gy = cv2.Scharr(alpha, cv2.CV_64F, 0, 1)
    j = np.array([[np.sum(gx * gx), np.sum(gx * gy)], [np.sum(gx * gy), np.sum(gy * gy)]])
    w, v = np.linalg.eigh(j)
    vx, vy = v[:, 0]
    if vy < 0:
        vx, vy = -vx, -vy
    return math.degrees(math.atan2(-vx, vy))


def verify_clip(p: RainParams, clip_dir: Path, truth_dir: Path) -> None:
    """Reads the written files back and checks the model holds: every frame must equal
    (1 - α) S + α C from the truth files up to 8-bit quantisation and the added noise."""
    bg16 = cv2.imread(str(truth_dir / "background.png"), cv2.IMREAD_UNCHANGED)
    assert bg16.dtype == np.uint16 and bg16.shape == (HEIGHT, WIDTH, 3), "background must be 16-bit RGB"
    S = srgb_to_linear(cv2.cvtColor(bg16, cv2.COLOR_BGR2RGB) / 65535.0)
    truth = json.loads((truth_dir / "truth.json").read_text(encoding="utf-8"))
    C = np.array(truth["rain_color"])
    worst = 0.0
    angles = []
    for k in range(1, p.frames + 1):
        a = cv2.imread(str(truth_dir / f"alpha_{k:04d}.png"), cv2.IMREAD_UNCHANGED)
        assert a.dtype == np.uint16 and a.shape == (HEIGHT, WIDTH), "alpha png must be 16-bit grey"
        a = a / 65535.0
        f = cv2.imread(str(clip_dir / f"frame_{k:04d}.png"), cv2.IMREAD_UNCHANGED)
        assert f.dtype == np.uint8 and f.shape == (HEIGHT, WIDTH, 3), "frame png must be 8-bit RGB"
        model = linear_to_srgb((1 - a[..., None]) * S + a[..., None] * C) * 255.0
        err = np.abs(cv2.cvtColor(f, cv2.COLOR_BGR2RGB) - model)
        worst = max(worst, float(err.max()))
        est = structure_tensor_angle(a)
        angles.append(est)
        if abs(est - p.direction_deg) > 1.0:
            raise SystemExit(f"{p.name} frame {k}: streaks run at {est:.2f}° not {p.direction_deg}°")
    # 0.5 (rounding) + 7σ: the largest of ~5M Gaussian samples is about 5.3σ.
    bound = 0.5 + 7.0 * p.noise_sigma_8bit
    if worst > bound:
        raise SystemExit(f"{p.name}: frames deviate from the model by {worst:.2f}/255 > {bound}")
    return float(np.mean(angles))


HEAVY = RainParams(
    name="sample-clip",
    image="chelsea",
    seed=20060712,
    frames=20,
    direction_deg=12.0,
    rain_color=(0.80, 0.85, 0.90),
    persistent_drops=150,
    step_fraction=(0.2, 0.45),
    fresh_streaks=100,
    length=(25.0, 60.0),
    opacity=(0.2, 0.9),
    widths=(1, 2, 3),
    width_probs=(0.3, 0.45, 0.25),
    blur=(3, 9),
)

LIGHT = RainParams(
    name="sample-clip-light",
    image="coffee",
    seed=20060713,
    frames=20,
    direction_deg=-10.0,
    rain_color=(0.78, 0.83, 0.88),
    persistent_drops=0,
    step_fraction=(0.3, 0.6),
    fresh_streaks=18,
    length=(15.0, 60.0),
    opacity=(0.2, 0.9),
    widths=(1, 2, 3),
    width_probs=(0.4, 0.4, 0.2),
    blur=(3, 7),
)


def main() -> None:
    cv2.setNumThreads(1)  # determinism does not depend on it, but keep runs comparable
    os.chdir(ROOT)
    results = [make_clip(HEAVY), make_clip(LIGHT)]
    for r in results:
        print(
            f"{r['name']:18s} {WIDTH}x{HEIGHT} x {r['frames']} frames  "
            f"coverage(α>{COVER_EPS}) min {r['alpha_coverage_min'] * 100:5.1f}% "
            f"mean {r['alpha_coverage_mean'] * 100:5.1f}% max {r['alpha_coverage_max'] * 100:5.1f}%\n"
            f"{'':18s} median PSNR {r['median_psnr_db']:.2f} dB linear / "
            f"{r['median_psnr_srgb_db']:.2f} dB sRGB (no-rain floor {r['median_psnr_no_rain_db']:.2f} dB), "
            f"frame 1 {r['frame0_psnr_db']:.2f} dB\n"
            f"{'':18s} pixels never clear {r['pixels_never_clear_fraction'] * 100:.3f}%, "
            f"rained in a majority of frames {r['pixels_rained_in_majority_fraction'] * 100:.1f}%, "
            f"streak angle (structure tensor) {r['direction_structure_tensor_deg']:.2f}°"
        )
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import make_splatters

    make_splatters.main()


if __name__ == "__main__":
    argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    ).parse_args()
    main()
