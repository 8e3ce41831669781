#!/usr/bin/env bash
# Puts pymavlink, the vehicle end of the MAVLink test (tools/mavlink_vehicle.py),
# into the project's virtual environment under cache/venv (made here if
# tools/setup-baselines.sh has not made it yet). Idempotent.
#
#   tools/setup-mavlink.sh            # prints the environment's python on stdout
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/cache/venv"
PYMAVLINK="pymavlink==2.4.50"
if ! "$VENV/bin/python" -c "import pymavlink.dialects.v20.common" >/dev/null 2>&1; then
    [ -x "$VENV/bin/python" ] || python3 -m venv "$VENV" >&2
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "$PYMAVLINK" >&2
fi
"$VENV/bin/python" -c "import pymavlink.dialects.v20.common" >&2
echo "$VENV/bin/python"
