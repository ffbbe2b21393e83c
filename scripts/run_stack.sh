#!/usr/bin/env bash
# The main job: the full stack on the MuJoCo Franka stand-in with the bundled checkpoint
# (policy.checkpoint in config/franka_sim.yaml = models/franka_sim_state_ch; with "" an UNTRAINED
# one is created on the fly and the output says so), a bag recorded under bags/run_<UTC>/,
# then the per-episode summary and the seam report. Extra arguments go to `hermite-vla stack`
# (e.g. --duration 30 --episodes 2 --bag bags/my_run).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST MUJOCO_GL=egl PYOPENGL_PLATFORM=egl
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( $$ % 90 + 5 ))}
mkdir -p bags
exec .venv/bin/hermite-vla stack --config config/franka_sim.yaml \
  --bag "bags/run_$(date -u +%Y%m%d_%H%M%S)" --log-dir "runs/stack_logs_$(date -u +%Y%m%d_%H%M%S)" "$@"
