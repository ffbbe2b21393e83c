#!/usr/bin/env bash
# The main job: the full stack on the MuJoCo Franka stand-in with the bundled model, a bag
# recorded under bags/, then the summary and the seam report. Extra arguments go to
# `hermite-vla stack`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST MUJOCO_GL=egl PYOPENGL_PLATFORM=egl
if .venv/bin/hermite-vla --help | grep -q ' stack '; then
  exec .venv/bin/hermite-vla stack --config config/franka_sim.yaml "$@"
fi
echo "[run_stack] the stack command is not available yet; showing the operator instead"
exec .venv/bin/hermite-vla spectrum --T 50 --K 2
