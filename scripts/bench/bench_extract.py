"""Whole-extract benchmark: 20 frames at 640×480 (the sample clip upscaled 2× with
OpenCV, so the content is real rain-like streaks), `rainbake extract` run several times,
per-stage medians printed as JSON. The solver's own criterion bench (benches/
extract_solve.rs) times the median initialisation and the solve separately.

Usage: python scripts/bench/bench_extract.py [RAINBAKE_BINARY] [RUNS]
(default binary: target/release/rainbake; build it with `cargo build --release`).
"""
import argparse
import json
import statistics
import subprocess
import tempfile
from pathlib import Path

import cv2

root = Path(__file__).resolve().parents[2]  # scripts/bench/ -> the repository
ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("binary", nargs="?", default=str(root / "target/release/rainbake"),
                metavar="RAINBAKE_BINARY", help="the rainbake to time (default: target/release/rainbake)")
ap.add_argument("runs", nargs="?", type=int, default=3, metavar="RUNS",
                help="how many times extract runs (default: %(default)s); the medians are printed")
args = ap.parse_args()
binary, runs = args.binary, args.runs

with tempfile.TemporaryDirectory() as tmp:
    clip = Path(tmp) / "clip640"
    clip.mkdir()
    for p in sorted((root / "data/sample-clip").glob("*.png")):
        img = cv2.imread(str(p))
        cv2.imwrite(str(clip / p.name), cv2.resize(img, (640, 480), interpolation=cv2.INTER_CUBIC))
    timings = []
    for r in range(runs):
        report = Path(tmp) / f"r{r}.json"
        subprocess.run([binary, "extract", str(clip), "-o", str(Path(tmp) / "p.rainpack"),
                        "--report", str(report), "-q"], check=True, stdout=subprocess.DEVNULL)
        timings.append(json.loads(report.read_text())["timings_s"])
    stages = timings[0].keys()
    print(json.dumps({"frames": 20, "size": [640, 480], "runs": runs,
                      "median_s": {k: round(statistics.median(t[k] for t in timings), 3) for k in stages}},
                     indent=2))
