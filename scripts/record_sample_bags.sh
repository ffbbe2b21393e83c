#!/usr/bin/env bash
# Record the sample bags shipped in bags/: the same stand-in run (Franka on MuJoCo, lock-step
# sim clock, seeded policy) once with seam blending `none` and once with `ruckig`.
# Only the seam-analysis topics are recorded (no camera images) so each bag stays small.
#   DURATION=12 EPISODES=2 bash scripts/record_sample_bags.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST MUJOCO_GL=egl PYOPENGL_PLATFORM=egl
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( $$ % 90 + 5 ))}
DURATION=${DURATION:-12}
EPISODES=${EPISODES:-2}
CONFIG=${CONFIG:-config/franka_sim.yaml}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# The policy: CHECKPOINT=<inference checkpoint dir>; default the bundled models/franka_sim_state_ch
# for the Franka config. Without either, a reg model trained for
# TRAIN_STEPS steps on DEMOS scripted demonstrations - barely trained, but its action
# normalisation comes from real demos, so its chunks are in the executor's accepted range
# (an untrained checkpoint's deltas are rejected as delta_too_large and nothing moves).
if [ -z "${CHECKPOINT:-}" ] && [ "$CONFIG" = config/franka_sim.yaml ] && [ -d models/franka_sim_state_ch ]; then
  CHECKPOINT=models/franka_sim_state_ch
fi
if [ -z "${CHECKPOINT:-}" ]; then
  .venv/bin/hermite-vla demos --config "$CONFIG" --episodes "${DEMOS:-2}" --out "$tmp/demos"
  .venv/bin/hermite-vla train --config "$CONFIG" --data "$tmp/demos" --variant reg \
    --out "$tmp/train" --steps "${TRAIN_STEPS:-20}" --batch-size 8 --val-every 0 --no-progress
  CHECKPOINT="$tmp/train/final"
fi
for blend in none ruckig; do
  .venv/bin/python - "$CONFIG" "$blend" "$tmp/sample_$blend.yaml" <<'PY'
import sys

import yaml

src, blend, out = sys.argv[1:]
doc = yaml.safe_load(open(src))
params = doc["/**"]["ros__parameters"]
params.setdefault("executor", {})["blend"] = blend
# a barely trained policy's chunks hold steps of 2-4 cm that the platform's 2 cm/step guard
# rejects (nothing moves); MAX_STEP_M=0.05 loosens the guard for such runs
if __import__("os").environ.get("MAX_STEP_M"):
    params["executor"]["max_step_translation_m"] = float(__import__("os").environ["MAX_STEP_M"])
arms = params.get("chunk", {}).get("arms", ["arm"])
per_arm = [f"/{a}/{t}" for a in arms
           for t in ("ee_command", "ee_pose", "gripper_command", "gripper_state")]
params.setdefault("recorder", {})["topics"] = per_arm + [
    "/action_chunk", "/executor/seam", "/executor/chunk_request", "/episode", "/diagnostics",
    "/task/status", "/instruction", "/joint_states"]
params["recorder"]["split_size_mb"] = 0.0
yaml.safe_dump(doc, open(out, "w"), sort_keys=False)
PY
  cp "$tmp/sample_$blend.yaml" "bags/sample_$blend.config.yaml"  # what the run used (replay --config)
  rm -rf "bags/sample_$blend"
  .venv/bin/hermite-vla stack --config "$tmp/sample_$blend.yaml" --episodes "$EPISODES" \
    --checkpoint "$CHECKPOINT" \
    --duration "$DURATION" --no-stop-on-success --no-report \
    --bag "bags/sample_$blend" --log-dir "$tmp/logs_$blend"
done
du -sh bags/sample_none bags/sample_ruckig
.venv/bin/hermite-vla compare bags/sample_none bags/sample_ruckig
