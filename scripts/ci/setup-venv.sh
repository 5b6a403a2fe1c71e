#!/usr/bin/env bash
# Creates the Python virtual environment the reference tests and data scripts use, with
# pinned versions so every machine computes the same references.
# Usage: scripts/ci/setup-venv.sh [VENV_DIR]   (default: .venv at the repository root)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)  # scripts/ci/ -> the repository
venv=${1:-${RAINBAKE_VENV:-$root/.venv}}
python=${PYTHON:-python3}
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$root/scripts/ci/requirements.txt"
"$venv/bin/python" -c 'import numpy, scipy, skimage, cv2; print("python venv ready:", "numpy", numpy.__version__, "scipy", scipy.__version__, "scikit-image", skimage.__version__, "opencv", cv2.__version__)'
