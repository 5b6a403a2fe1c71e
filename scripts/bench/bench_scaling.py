"""Whole-extract time and peak memory against the footage's size (pixel-frames), for
docs/performance.md: the 20 frames of data/sample-clip upscaled with OpenCV (INTER_CUBIC)
to each size (repeated to the frame count where it exceeds 20), `rainbake extract` run once
per size under `/usr/bin/time -v` (wall time, maximum resident set size), the report's
per-stage seconds and tiling read back. Writes docs/performance-scaling.json,
docs/performance-scaling.png (time and memory against pixel-frames, log-log) and its
section of docs/performance.md (between the scaling markers, which
scripts/bench/bench_vs_libs.py keeps when it rewrites the rest).

Usage: python scripts/bench/bench_scaling.py [RAINBAKE_BINARY] [SIZES]
       python scripts/bench/bench_scaling.py --write-only   (the plot and section again from the JSON)
SIZES: comma-separated WxHxK (default 640x480x20,1280x720x20,1920x1080x20,1920x1080x60,3840x2160x60).
Needs /usr/bin/time (Debian: the `time` package) and several GB of free disk for the
largest size's frames and scratch files.
"""
import argparse
import json
import math
import os
import platform
import re
import subprocess
import tempfile
from pathlib import Path

import cv2

root = Path(__file__).resolve().parents[2]  # scripts/bench/ -> the repository
ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("binary", nargs="?", default=str(root / "target/release/rainbake"),
                metavar="RAINBAKE_BINARY", help="the rainbake to measure (default: target/release/rainbake)")
# (No %(default)s in a positional's help: parse_intermixed_args hides positionals' defaults.)
ap.add_argument("sizes", nargs="?",
                default="640x480x20,1280x720x20,1920x1080x20,1920x1080x60,3840x2160x60",
                metavar="SIZES", help="comma-separated WxHxK: width, height, frames (default: "
                "640x480x20,1280x720x20,1920x1080x20,1920x1080x60,3840x2160x60)")
ap.add_argument("--write-only", action="store_true",
                help="measure nothing: the plot and the section again from docs/performance-scaling.json")
args = ap.parse_intermixed_args()
binary = args.binary
sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
src = sorted((root / "data/sample-clip").glob("*.png"))


def machine():
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.machine()


def run(w, h, k, tmp):
    clip = Path(tmp) / f"clip{w}x{h}x{k}"
    clip.mkdir()
    frames = [cv2.resize(cv2.imread(str(p)), (w, h), interpolation=cv2.INTER_CUBIC) for p in src]
    for i in range(k):
        cv2.imwrite(str(clip / f"frame_{i + 1:04d}.png"), frames[i % len(frames)],
                    [cv2.IMWRITE_PNG_COMPRESSION, 1])
    report = Path(tmp) / "r.json"
    cmd = ["/usr/bin/time", "-v", binary, "extract", str(clip), "-o", str(Path(tmp) / "p.rainpack"),
           "--report", str(report), "-q", "--temp-dir", tmp]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{w}x{h}x{k}: {p.stderr}")
    rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr).group(1))
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)", p.stderr).group(1)
    secs = sum(float(x) * 60 ** i for i, x in enumerate(reversed(wall.split(":"))))
    r = json.loads(report.read_text())
    for f in clip.iterdir():
        f.unlink()
    clip.rmdir()
    return {"width": w, "height": h, "frames": k, "pixel_frames": w * h * k,
            "wall_s": round(secs, 2), "peak_rss_mb": round(rss_kb / 1024, 1),
            "stages_s": {s: round(v, 2) for s, v in r["timings_s"].items()},
            "tiles": (r.get("tiling") or {}).get("tiles", 0)}


def plot(rows, path):
    """Two log-log panels, drawn with OpenCV: wall seconds and peak MB against pixel-frames
    (blue: solved whole; red: in tiles)."""
    import numpy as np
    W, H, m = 480, 340, 64
    img = np.full((H + 30, 2 * W, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX

    def panel(x0, key, label):
        xs = [math.log10(r["pixel_frames"]) for r in rows]
        ys = [math.log10(r[key]) for r in rows]
        lo_x, hi_x = math.floor(min(xs)), math.ceil(max(xs))
        lo_y, hi_y = math.floor(min(ys)), math.ceil(max(ys))
        hi_y += hi_y == lo_y
        px = lambda v: int(x0 + m + (v - lo_x) / (hi_x - lo_x) * (W - 1.4 * m))
        py = lambda v: int(H - m + (lo_y - v) / (hi_y - lo_y) * (H - 1.7 * m))
        cv2.rectangle(img, (px(lo_x), py(hi_y)), (px(hi_x), py(lo_y)), (150, 150, 150), 1)
        for e in range(lo_x, hi_x + 1):
            cv2.putText(img, f"1e{e}", (px(e) - 14, H - m + 20), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        for e in range(lo_y, hi_y + 1):
            cv2.putText(img, f"1e{e}", (x0 + m - 44, py(e) + 5), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        pts = [(px(a), py(b)) for a, b in zip(xs, ys)]
        for p, q in zip(pts, pts[1:]):
            cv2.line(img, p, q, (168, 95, 31), 2, cv2.LINE_AA)
        for p, r in zip(pts, rows):
            cv2.circle(img, p, 5, (43, 57, 192) if r["tiles"] else (168, 95, 31), -1, cv2.LINE_AA)
        cv2.putText(img, "pixel-frames", (x0 + W // 2 - 40, H - m + 42), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, label, (x0 + m, 30), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)

    panel(0, "wall_s", "extract wall time (s)")
    panel(W, "peak_rss_mb", "peak memory (MB)")
    cv2.putText(img, "blue: solved whole    red: in tiles (--tile auto)", (W - 200, H + 18), font, 0.5,
                (0, 0, 0), 1, cv2.LINE_AA)
    cv2.imwrite(str(path), img)

if args.write_only:
    saved = json.loads((root / "docs/performance-scaling.json").read_text())
    meta, rows = saved["meta"], saved["rows"]
else:
    rows = []
    with tempfile.TemporaryDirectory(dir=os.environ.get("TMPDIR")) as tmp:
        for w, h, k in sizes:
            r = run(w, h, k, tmp)
            print(json.dumps(r), flush=True)
            rows.append(r)
    load = os.getloadavg()
    meta = {"machine": f"{machine()}, {os.cpu_count()} cores",
            "load_average_after": [round(v, 2) for v in load], "binary": binary}
    (root / "docs/performance-scaling.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
plot(rows, root / "docs/performance-scaling.png")
table = ["| footage | pixel-frames | solved | wall (s) | µs per pixel-frame | peak RSS (MB) | bytes per pixel-frame |",
         "|---|---:|---|---:|---:|---:|---:|"]
for r in rows:
    pf = r["pixel_frames"]
    table.append(f'| {r["width"]}×{r["height"]} × {r["frames"]} | {pf / 1e6:.1f} M | '
                 f'{str(r["tiles"]) + " tiles" if r["tiles"] else "whole"} | '
                 f'{r["wall_s"]:.1f} | {r["wall_s"] / pf * 1e6:.3f} | {r["peak_rss_mb"]:.0f} | '
                 f'{r["peak_rss_mb"] * 2**20 / pf:.1f} |')
print("\n".join(table))
BEGIN = "<!-- scaling: written by scripts/bench/bench_scaling.py -->"
END = "<!-- scaling: end -->"
section = "\n".join([
    BEGIN,
    "## The whole extract against the footage's size",
    "",
    "Regenerate with `python scripts/bench/bench_scaling.py` (idle machine, several GB of free disk; about ten minutes).",
    "Each size is the 20 frames of data/sample-clip upscaled with OpenCV (INTER_CUBIC), repeated where the clip is longer, "
    "extracted once with the default settings under `/usr/bin/time -v`: wall time and peak resident memory. "
    "`--tile auto` solves a clip whole while that needs at most 2 GiB, and in tiles beyond (docs/math.md §17).",
    "",
    f"- **Machine:** {meta['machine']}; load average after the run {meta['load_average_after']}.",
    "",
    "![time and peak memory against pixel-frames](performance-scaling.png)",
    "",
    *table,
    END,
])
perf = root / "docs/performance.md"
text = perf.read_text() if perf.exists() else ""
if BEGIN in text and END in text:
    text = text[:text.index(BEGIN)] + section + text[text.index(END) + len(END):]
else:
    text = text.rstrip("\n") + "\n\n" + section + "\n"
perf.write_text(text)
