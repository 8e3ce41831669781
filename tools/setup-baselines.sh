#!/usr/bin/env bash
# Makes the Python environment of the classical baselines (tools/baselines.py):
# a virtual environment under cache/venv with opencv-python-headless and numpy,
# so that nothing is installed into the system Python. Idempotent.
#
#   tools/setup-baselines.sh            # prints the environment's python on stdout
#
# `embedmatch eval --baselines` and the baselines' self-test use
# $EMBEDMATCH_PYTHON if set, else cache/venv/bin/python if it exists, else python3.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/cache/venv"
OPENCV="opencv-python-headless==4.14.0.94"
if ! "$VENV/bin/python" -c "import cv2, numpy" >/dev/null 2>&1; then
    python3 -m venv "$VENV" >&2
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "$OPENCV" >&2
fi
"$VENV/bin/python" -c "import cv2, numpy" >&2
echo "$VENV/bin/python"
