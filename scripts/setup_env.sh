#!/usr/bin/env bash
# Create or update the project's virtual environment (.venv) from requirements.txt.
# Idempotent: re-installs only when requirements.txt or setup.py changed since the last run.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
  echo "hermite_vla_ros needs Python 3.11 (the ROS 2 Jazzy wheels are cp311); found: $("$PY" --version)" >&2
  exit 1
fi
if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv"
  "$PY" -m venv .venv
fi
stamp=.venv/.hermite_vla_ros_stamp
want=$(cat requirements.txt setup.py | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[setup] installing dependencies (first run takes a few minutes)"
  .venv/bin/python -m pip install -q --upgrade "pip<26"
  .venv/bin/python -m pip install -q -r requirements.txt
  .venv/bin/python -m pip install -q --no-deps --no-build-isolation -e .
  echo "$want" > "$stamp"
fi
