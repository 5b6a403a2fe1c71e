#!/usr/bin/env python3
"""The extractor's defaults against the best of a sweep, clip by clip (docs/accuracy.md §8).

    python scripts/bench/sweep_defaults.py CORPUS_DIR [RAINBAKE_BINARY] [--nturain DIR]
                                           [--results FILE.jsonl] [--write docs/accuracy.md]
                                           [--skip-default]

CORPUS_DIR is what scripts/data/make_corpus.py wrote; the repository's two sample clips
(data/sample-clip, data/sample-clip-light, truth in data/truth/) are always added. Each
clip is extracted with the defaults and with every setting of the sweep:
iterations {4, 8} × sparsity κ {0, 1, 2, 4, 8} × noise model {static,
scene-motion} (κ = 0 has no noise model: the paper's energy). Scored with NumPy and OpenCV
only, in linear light:
- the background's PSNR (peak 1) against the truth's background.png, on the truth's
  static.png pixels where it has one (a live clip: where no car passes);
- α's RMSE against the truth's alpha_NNNN.png over every pixel of every frame.

With --nturain DIR (NTURain's rain/ and gt/ folders), that clip is swept too and scored on
its background only (it has no α truth) by scripts/bench/score_nturain.py: BT.601 luma PSNR
against the gt frames' median, moved by the report's camera shifts.

Every run's result is appended to --results (default: sweep-results.jsonl in the current
folder) as it finishes, and runs already there are not repeated, so a killed sweep resumes.
--write replaces docs/accuracy.md's §8 (between its sweep markers) with the table.
--skip-default runs the sweep's settings only: they do not depend on how the default
chooses, so a change to that rule needs only the default rows again (delete them from the
results file and run without the flag).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, for linear_io
from linear_io import psnr, read, srgb_to_linear, unit  # noqa: E402

root = Path(__file__).resolve().parents[2]  # scripts/bench/ -> the repository
ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("corpus", metavar="CORPUS_DIR", help="what scripts/data/make_corpus.py wrote")
ap.add_argument("binary", nargs="?", default=str(root / "target/release/rainbake"),
                metavar="RAINBAKE_BINARY", help="the rainbake to run (default: target/release/rainbake)")
ap.add_argument("--nturain", metavar="DIR",
                help="NTURain's clip (its rain/ and gt/ folders), swept and scored on its background")
ap.add_argument("--results", metavar="FILE.jsonl", default="sweep-results.jsonl",
                help="every run's result, appended as it finishes; runs already there are not "
                "repeated (default: %(default)s in the current folder)")
ap.add_argument("--write", metavar="FILE",
                help="replace this page's §8 (between its sweep markers) with the table "
                "(docs/accuracy.md)")
ap.add_argument("--skip-default", action="store_true",
                help="run the sweep's settings only, not the defaults")
_args = ap.parse_intermixed_args()
write = _args.write
skip_default = _args.skip_default
nturain = _args.nturain
results_path = Path(_args.results or "sweep-results.jsonl")
corpus = Path(_args.corpus)
binary = _args.binary

ITERATIONS = [4, 8]
SPARSITY = [0.0, 1.0, 2.0, 4.0, 8.0]
NOISE = ["static", "scene-motion"]
# What the issue asks of the default on every clip.
BACKGROUND_SLACK_DB = 1.0
ALPHA_SLACK = 0.10
BEGIN, END = "<!-- sweep:begin -->", "<!-- sweep:end -->"
HEADING = "## 8. The defaults against the best of a sweep"


def settings():
    if not skip_default:
        yield "default", []
    for it in ITERATIONS:
        for kappa in SPARSITY:
            for noise in (["-"] if kappa == 0 else NOISE):
                args = ["--iterations", str(it), "--sparsity", f"{kappa:g}"]
                if noise != "-":
                    args += ["--noise", noise]
                yield f"it={it} κ={kappa:g} noise={noise}", args


class Clip:
    def __init__(self, name: str, frames: Path, truth: Path | None, kind: str):
        self.name, self.frames, self.truth, self.kind = name, frames, truth, kind
        self._cache = None

    def truths(self):
        if self._cache is None:
            if self.kind == "nturain":
                self._cache = (None, None, None)
            else:
                bg = srgb_to_linear(unit(read(self.truth / "background.png")))
                mask = None
                if (self.truth / "static.png").exists():
                    mask = read(self.truth / "static.png") > 127
                alphas = [unit(read(p)) for p in sorted(self.truth.glob("alpha_*.png"))]
                self._cache = (bg, mask, alphas)
        return self._cache


def run(clip: Clip, label: str, args: list[str], work: Path) -> dict:
    out = work / "run"
    subprocess.run(["rm", "-rf", str(out)], check=True)
    out.mkdir()
    cmd = [binary, "extract", str(clip.frames), "-o", str(out / "pack.rainpack"),
           "--background", str(out / "background.png"), "--report", str(out / "report.json")]
    if clip.kind != "nturain":
        cmd += ["--alpha", str(out / "alpha")]
    t0 = time.perf_counter()
    subprocess.run(cmd + args, check=True, capture_output=True)
    seconds = time.perf_counter() - t0
    report = json.loads((out / "report.json").read_text())
    ref, mask, alphas = clip.truths()
    bg_img = read(out / "background.png")
    row = {"clip": clip.name, "setting": label, "seconds": seconds,
           "iterations_run": report.get("iterations"),
           "noise_model": report.get("noise_model"),
           "noise_ratio": report.get("noise_ratio"),
           "motion_share": (report.get("motion") or {}).get("share")}
    if clip.kind == "nturain":
        # scripts/bench/score_nturain.py moves the gt frames by the report's camera shifts, so
        # the reference is on the aligned background's pixel grid.
        scored = subprocess.run(
            [sys.executable, str(root / "scripts/bench/score_nturain.py"), str(clip.frames.parent),
             str(out / "background.png"), "--report", str(out / "report.json")],
            check=True, capture_output=True, text=True)
        row["background_db"] = json.loads(scored.stdout)["background_db"]
        row["alpha_rmse"] = None
        return row
    row["background_db"] = psnr(srgb_to_linear(unit(bg_img)), ref,
                                mask=None if mask is None else np.broadcast_to(
                                    mask[..., None], ref.shape))
    frames = sorted(clip.frames.glob("*.png"))
    err, n = 0.0, 0
    for f, a_true in zip(frames, alphas):
        a = unit(read(out / "alpha" / f"alpha_{f.stem}.png"))
        err += float(((a - a_true) ** 2).sum())
        n += a.size
    row["alpha_rmse"] = (err / n) ** 0.5
    return row


def clips() -> list[Clip]:
    found = [Clip(n, root / "data" / n, root / "data/truth" / n, "sample")
             for n in ("sample-clip", "sample-clip-light")]
    for d in sorted(p for p in corpus.iterdir() if p.is_dir() and p.name != "truth"):
        found.append(Clip(d.name, d, corpus / "truth" / d.name, "corpus"))
    if nturain:
        found.append(Clip("nturain-a1", Path(nturain) / "rain", None, "nturain"))
    return found


def judge(rows: list[dict]) -> dict:
    """Per clip: the default's scores, the sweep's best of each, and whether it holds."""
    by_clip: dict[str, list[dict]] = {}
    for r in rows:
        by_clip.setdefault(r["clip"], []).append(r)
    verdict = {}
    for name, rs in by_clip.items():
        default = next((r for r in rs if r["setting"] == "default"), None)
        sweep = [r for r in rs if r["setting"] != "default"]
        if default is None or not sweep:
            continue
        best_bg = max(sweep + [default], key=lambda r: r["background_db"])
        has_alpha = default["alpha_rmse"] is not None
        best_a = min(sweep + [default], key=lambda r: r["alpha_rmse"]) if has_alpha else None
        bg_ok = default["background_db"] >= best_bg["background_db"] - BACKGROUND_SLACK_DB
        a_ok = (not has_alpha) or default["alpha_rmse"] <= (1 + ALPHA_SLACK) * best_a["alpha_rmse"]
        verdict[name] = {"default": default, "best_bg": best_bg, "best_alpha": best_a,
                         "ok": bg_ok and a_ok, "bg_ok": bg_ok, "alpha_ok": a_ok,
                         "sweep_seconds": sum(r["seconds"] for r in sweep),
                         "runs": len(sweep)}
    return verdict


def section(verdict: dict) -> str:
    model = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo")
                  if line.startswith("model name")), platform.processor())
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    lines = [
        BEGIN,
        "",
        "Regenerate: `python scripts/data/make_corpus.py CLEAN_DIR CORPUS` (rain from sparse to very "
        "dense drawn over scikit-image photographs and over a fixed traffic camera's clean "
        "frames with cars passing; 4 to 30 frames) and then `python scripts/bench/sweep_defaults.py "
        "CORPUS target/release/rainbake --nturain NTURAIN_A1 --write docs/accuracy.md`. Each "
        f"clip is extracted with the defaults and with every one of the {len(list(settings())) - 1} "
        "settings of iterations {4, 8} × κ {0, 1, 2, 4, 8} × noise model {static, "
        "scene-motion}. Background: PSNR (linear light, peak 1) against the true background, on "
        "the pixels no car crosses in a live clip; NTURain a1: BT.601 luma PSNR against its gt "
        "median (it has no α truth). α: RMSE over every pixel of every frame. \"Best\" is the "
        "best of the sweep for that score alone; the default must be within "
        f"{BACKGROUND_SLACK_DB:g} dB of the best background and within {ALPHA_SLACK:.0%} of the "
        "best α RMSE.",
        "",
        f"Machine: {model}, {os.cpu_count()} cores; load average after the run {load}.",
        "",
        "| clip | default: background dB / α RMSE (model, iterations run) | best background "
        "(setting) | best α RMSE (setting) | holds | sweep time / default time |",
        "|---|---|---|---|---|---|",
    ]
    for name, v in verdict.items():
        d, b, a = v["default"], v["best_bg"], v["best_alpha"]
        da = "–" if d["alpha_rmse"] is None else f"{d['alpha_rmse']:.4f}"
        best_a = "–" if a is None else f"{a['alpha_rmse']:.4f} ({a['setting']})"
        ok = "yes" if v["ok"] else ("no: background" if not v["bg_ok"] else "no: α")
        lines.append(
            f"| {name} | {d['background_db']:.2f} / {da} ({d['noise_model']}, "
            f"{d['iterations_run']}) | {b['background_db']:.2f} ({b['setting']}) | {best_a} | "
            f"{ok} | {v['sweep_seconds']:.0f} s / {d['seconds']:.1f} s |")
    held = sum(v["ok"] for v in verdict.values())
    sweep_s = sum(v["sweep_seconds"] for v in verdict.values())
    default_s = sum(v["default"]["seconds"] for v in verdict.values())
    lines += [
        "",
        f"The default holds on {held} of {len(verdict)} clips. The whole sweep took "
        f"{sweep_s / 60:.0f} min of extraction against {default_s / 60:.1f} min for the "
        f"defaults ({sweep_s / max(default_s, 1e-9):.0f}×).",
        "",
        "**How the default chooses** (docs/math.md §9): it reads the noise from the spread "
        "below each pixel's temporal median (scene motion) on clips of 16 frames or more "
        "whose ratio of that spread to the bottom gap is under 2, and from the darkest "
        "samples otherwise; κ is 2 for the first, and for the second 4 scaled by (2/ratio)² "
        "down to 0.5 (the denser the rain, the smaller κ); the rain colour is where the "
        "rain samples' lines from the background meet (docs/math.md §1), refitted against "
        "the EM's background and held, and only where those lines do not meet is it "
        "estimated by the C-steps, under the prior in the first 2 iterations only and again "
        "in the debiasing phase; debiasing runs until E settles (at most 12 rounds); at most "
        "8 iterations, stopping when E falls by less than 0.1% in one.",
        END,
    ]
    return "\n".join(lines)


def main() -> None:
    done = {}
    if results_path.exists():
        for line in results_path.read_text().splitlines():
            r = json.loads(line)
            done[(r["clip"], r["setting"])] = r
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for clip in clips():
            for label, args in settings():
                key = (clip.name, label)
                if key not in done:
                    done[key] = run(clip, label, args, Path(tmp))
                    with results_path.open("a") as f:
                        f.write(json.dumps(done[key]) + "\n")
                    print(json.dumps(done[key]), flush=True)
                rows.append(done[key])
    verdict = judge(rows)
    for name, v in verdict.items():
        print(f"{name}: {'holds' if v['ok'] else 'FAILS'}  default {v['default']['background_db']:.2f} dB "
              f"/ {v['default']['alpha_rmse']}  best bg {v['best_bg']['background_db']:.2f} "
              f"({v['best_bg']['setting']})  best α "
              f"{None if v['best_alpha'] is None else round(v['best_alpha']['alpha_rmse'], 4)} "
              f"({None if v['best_alpha'] is None else v['best_alpha']['setting']})")
    if write:
        # The heading stays outside the markers, so benches/accuracy.rs, which keeps the
        # sections it does not write by their "## N." headings, keeps this one whole.
        doc = Path(write)
        text = doc.read_text()
        new = section(verdict)
        if BEGIN in text and END in text:
            text = text[: text.index(BEGIN)] + new + text[text.index(END) + len(END):]
        else:
            text = text.rstrip("\n") + "\n\n" + HEADING + "\n\n" + new + "\n"
        doc.write_text(text)


if __name__ == "__main__":
    main()
