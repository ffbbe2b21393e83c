#!/usr/bin/env bash
# Run the whole test suite (creates/updates .venv first). Arguments: run just those pytest
# arguments instead (e.g. a test file). The whole suite runs in two parts: the executor
# property tests (thousands of generated streams per strategy, pure CPU) on both cores
# (pytest-xdist), then everything else (ROS nodes, servers) in one process, so no two stacks
# compete for the cores.
# --quick [pytest args]: the edit-test tier: every test not marked slow or ros (setup.cfg's
# markers; conftest.py marks the tests using the ROS fixtures), property tests at 10
# examples each (the hypothesis profile "quick"), in one process.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST MUJOCO_GL=egl PYOPENGL_PLATFORM=egl
PYTEST=(.venv/bin/python -m pytest -q -p no:cacheprovider --timeout=900)
if [ "${1:-}" = "--quick" ]; then
  shift
  exec "${PYTEST[@]}" -m "not slow and not ros" --hypothesis-profile quick "$@"
fi
if [ $# -gt 0 ]; then
  exec "${PYTEST[@]}" "$@"
fi
PROPS=test/test_executor_properties.py
"${PYTEST[@]}" -n 2 "$PROPS"
exec "${PYTEST[@]}" --ignore "$PROPS"
