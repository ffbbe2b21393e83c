#!/bin/bash
# Closed-loop RTC comparison (docs/rtc_results.md): blend none / ruckig x policy.rtc off / guided
# (+ hard, + guided with rtc_max_guidance 1) on the bundled CH checkpoint, seeds 10000-10009,
# one eval at a time (--jobs 1, nice). Results under runs/rtc_eval/<blend>_<rtc>; then
#   .venv/bin/python scripts/rtc_eval/collect.py   # the table (and runs/rtc_eval/summary.json)
set -e
cd "$(dirname "$0")/../.."
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST MUJOCO_GL=egl PYOPENGL_PLATFORM=egl
mkdir -p runs/rtc_eval
.venv/bin/python - <<'PY'
import yaml
for name, policy in {"off": {}, "guided": {"rtc": "guided"}, "hard": {"rtc": "hard"},
                     "guided_b1": {"rtc": "guided", "rtc_max_guidance": 1.0}}.items():
    d = yaml.safe_load(open("config/franka_sim.yaml"))
    d["/**"]["ros__parameters"]["policy"].update(policy)
    yaml.safe_dump(d, open(f"runs/rtc_eval/franka_sim_rtc_{name}.yaml", "w"), sort_keys=False)
PY
for run in "none off" "ruckig off" "none guided" "ruckig guided" "ruckig hard" "ruckig guided_b1" \
    "centred off" "centred guided"; do
  set -- $run
  nice -n 10 .venv/bin/hermite-vla eval --protocol stack --config runs/rtc_eval/franka_sim_rtc_$2.yaml \
    --checkpoint models/franka_sim_state_ch --seeds 10000-10009 --duration 60 --blend $1 \
    --jobs 1 --no-progress --out runs/rtc_eval/$1_$2 > runs/rtc_eval/$1_$2.log 2>&1
done
