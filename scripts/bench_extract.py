"""Whole-extract benchmark: 20 frames at 640×480 (the sample clip upscaled 2× with
OpenCV, so the content is real rain-like streaks), `rainbake extract` run several times,
per-stage medians printed as JSON. The solver's own criterion bench (benches/
extract_solve.rs) times the median initialisation and the solve separately.

Usage: python scripts/bench_extract.py [RAINBAKE_BINARY] [RUNS]
(default binary: target/release/rainbake; build it with `cargo build --release`).
"""
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2

root = Path(__file__).resolve().parent.parent
binary = sys.argv[1] if len(sys.argv) > 1 else str(root / "target/release/rainbake")
runs = int(sys.argv[2]) if len(sys.argv) > 2 else 3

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
