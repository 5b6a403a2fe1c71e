#!/usr/bin/env bash
# Fingerprints what rainbake writes, so a restructuring can show that it changed no output:
#
#   bash scripts/ci/snapshot.sh target/release/rainbake /tmp/before   # before the first commit
#   bash scripts/ci/snapshot.sh target/release/rainbake /tmp/after    # after the last
#   diff /tmp/before/SHA256SUMS /tmp/after/SHA256SUMS
#
# It runs the README's main command (extract, then render on the CPU twin), the same over
# the light clip, the all-effects scene on both devices (the GPU one through whatever wgpu
# adapter is present; lavapipe on a machine without a GPU), EXR output, and the `inspect`
# and `optics` JSON. Wall-clock figures are removed from the JSON before hashing: they are
# the only part of an output that may differ between two identical runs.
set -euo pipefail
bin=$(realpath "$1")
out=$2
root=$(cd "$(dirname "$0")/../.." && pwd)  # scripts/ci/ -> the repository
# Only an earlier snapshot (or an empty folder) is replaced: never a folder of anything else.
if [ -e "$out" ] && [ ! -f "$out/SHA256SUMS" ] && [ -n "$(ls -A "$out" 2>/dev/null)" ]; then
  echo "$out: exists and is not a snapshot (no SHA256SUMS); choose another folder" >&2
  exit 2
fi
rm -rf "$out"
mkdir -p "$out"
cd "$root"

run() { "$bin" "$@" >>"$out/log.txt" 2>&1; }
# Like run, but stdout is the output being fingerprinted.
cap() { local file=$1; shift; "$bin" "$@" >"$file" 2>>"$out/log.txt"; }

for clip in sample-clip sample-clip-light; do
  run extract "data/$clip" -o "$out/$clip.rainpack" --report "$out/$clip.report.json" \
    --background "$out/$clip.background.png" --alpha "$out/$clip.alpha"
  cap "$out/$clip.inspect.json" inspect "$out/$clip.rainpack" --json
done
run render "$out/sample-clip.rainpack" --scene data/scene.toml \
  --plate "$out/sample-clip.background.png" --out "$out/frames" --device cpu --frames 0-2
run render "$out/sample-clip-light.rainpack" --scene data/scene.toml \
  --plate "$out/sample-clip-light.background.png" --out "$out/frames-exr" --device cpu \
  --frames 0-1 --format exr --alpha "$out/frames-exr-alpha"
run render "$out/sample-clip.rainpack" --scene data/scene-effects.toml --out "$out/effects-cpu" \
  --device cpu --frames 0-1
run render "$out/sample-clip.rainpack" --scene data/scene-effects.toml --out "$out/effects-gpu" \
  --device gpu --frames 0-1
cap "$out/plan.txt" render "$out/sample-clip.rainpack" --scene data/scene-effects.toml \
  --out "$out/plan" --plan
# The looks the scene can ask for beyond the samples: the matte opacity, a gain, the
# pack's direction, wind and a thin lens (written here, next to the outputs).
sed -e 's/^opacity = "physical"/opacity = "matte"/' -e 's/^direction = "physics"/direction = "pack"/' \
  -e 's/^opacity_gain = 1.0/opacity_gain = 2.5/' data/scene.toml >"$out/look.toml"
printf '%s\n' 'f_number = 2.8' 'focus_m = 2.0' >"$out/lens.txt"
sed -e '/^fps = 24/r '"$out/lens.txt" -e 's|^frames = "sample-clip"|color = [0.3, 0.4, 0.5]|' \
  data/scene.toml >"$out/lens.toml"
printf '\n[effects.wind]\nvelocity = [2.0, 0.0, 0.5]\ngust = 0.3\n' >>"$out/lens.toml"
run render "$out/sample-clip.rainpack" --scene "$out/look.toml" \
  --plate "$out/sample-clip.background.png" --out "$out/look" --device cpu --frames 0-1
run render "$out/sample-clip.rainpack" --scene "$out/lens.toml" --out "$out/lens-cpu" \
  --device cpu --frames 3-4
run render "$out/sample-clip.rainpack" --scene "$out/lens.toml" --out "$out/lens-gpu" \
  --device gpu --frames 3-4
cap "$out/optics.json" optics --json

# Strip timings (keys that name seconds or milliseconds) from every JSON file.
python3 - "$out" <<'EOF'
import json, pathlib, re, sys
out = sys.argv[1]
timing = re.compile(r"(^|_)(seconds|secs|ms|time|elapsed|wall)(_|$)|_s$")
def strip(v):
    if isinstance(v, dict):
        return {k: strip(x) for k, x in v.items() if not timing.search(k)}
    if isinstance(v, list):
        return [strip(x) for x in v]
    if isinstance(v, str):
        return v.replace(out, "$OUT")  # the output folder is not part of the output
    return v
for p in pathlib.Path(out).rglob("*.json"):
    try:
        data = json.loads(p.read_text())
    except ValueError:
        continue
    p.write_text(json.dumps(strip(data), indent=1, sort_keys=True))
EOF

(cd "$out" && find . -type f ! -name log.txt ! -name SHA256SUMS ! -name plan.txt ! -name '*.toml' ! -name lens.txt -print0 \
  | sort -z | xargs -0 sha256sum >SHA256SUMS)
echo "$(wc -l <"$out/SHA256SUMS") files fingerprinted in $out/SHA256SUMS"
