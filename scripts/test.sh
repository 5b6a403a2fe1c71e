#!/usr/bin/env bash
# Installs what the tests need on a fresh machine (Debian/Ubuntu: Mesa's CPU Vulkan driver
# for the GPU tests, ffmpeg for the video tests, the pinned Python venv for the reference
# tests), then runs every test,
# clippy with -D warnings, and rustfmt's check. This is the README's test command and what
# CI runs (.ci/run).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"

need_apt=()
for pkg in mesa-vulkan-drivers libvulkan1 ffmpeg; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  echo "installing ${need_apt[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need_apt[@]}"
fi

scripts/ci/setup-venv.sh
export RAINBAKE_PYTHON="$root/.venv/bin/python"

# The structure: no import cycle in src/, nothing that points outside the repository, no
# over-long source file (standard-library Python, before anything is built).
python3 scripts/ci/check_structure.py
cargo fmt --check
# Each file on its own too: a module cargo fmt cannot reach (declared in a macro, say)
# is still checked.
git ls-files -z -- '*.rs' | xargs -0 rustfmt --check --edition 2024
cargo clippy --all-targets --locked -- -D warnings
# The benchmark's bare pipeline and benches/render.rs need the bench-bare feature.
cargo clippy --all-targets --locked --features bench-bare -- -D warnings
# Library, binary, integration and doc tests (benches are compiled by clippy above and
# run with `cargo bench`).
cargo test --locked
