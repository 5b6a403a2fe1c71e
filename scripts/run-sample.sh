#!/usr/bin/env bash
# The README's main command: bakes a pack from the sample clip (data/sample-clip) with its
# clean background and report, then renders 24 frames of a heavy shower over the street
# plate with that pack on the CPU twin (no GPU driver needed). Everything goes to out/.
set -euo pipefail
cd "$(dirname "$0")/.."
rb=(cargo run --release --locked --quiet --)
"${rb[@]}" extract data/sample-clip -o out/sample-clip.rainpack \
  --report out/report.json --background out/background.png
"${rb[@]}" render out/sample-clip.rainpack --scene data/scene-street.toml \
  --out out/frames --frames 0-23 --device cpu
