"""Inference cost of rtc off / hard / guided on the bundled CH checkpoint, one process, 1 torch
thread, interleaved calls (same load for all three); prints medians and ratios."""
import json, time
import numpy as np, torch
torch.set_num_threads(1)
from policy_server.local_policy import LocalPolicy
from vla_contracts.action_prefix import ActionPrefix
pol = LocalPolicy.from_checkpoint("models/franka_sim_state_ch", seed=0)
obs = pol.dummy_observation()
prev = pol.infer(obs)["actions"]
y = prev[20:]  # the overlap after W = 20 steps: 30 rows
ms = {"off": [], "hard": [], "guided": []}
for rep in range(25):
    for mode in ms:
        p = None if mode == "off" else ActionPrefix(y, 5, mode)
        t0 = time.perf_counter(); pol.infer(obs, p); ms[mode].append((time.perf_counter() - t0) * 1e3)
med = {k: float(np.median(v)) for k, v in ms.items()}
print(json.dumps({"median_ms": med, "ratio_to_off": {k: v / med["off"] for k, v in med.items()},
                  "n": 25}))
