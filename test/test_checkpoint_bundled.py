"""The bundled models/franka_sim_reg checkpoint loads, matches its config and infers."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hermite_vla_ros.config import load_config
from policy_server.checkpoint import load_checkpoint, param_shapes, read_train_state
from policy_server.checkpoint import CheckpointError
from policy_server.local_policy import LocalPolicy
from policy_server.models.nets import FlowNet

BUNDLED = Path(__file__).resolve().parent.parent / "models" / "franka_sim_reg"


@pytest.mark.skipif(not BUNDLED.is_dir(), reason="no bundled checkpoint in this checkout")
def test_bundled_reg_checkpoint_is_an_inference_export_for_franka_sim():
    ck = load_checkpoint(BUNDLED)
    cfg = load_config("franka_sim")
    assert ck.spec == cfg.chunk and ck.model.variant == "reg" and ck.step == 2500
    assert isinstance(ck.net, FlowNet)
    baseline = FlowNet(ck.spec, ck.model.replace(variant="flow"))
    assert param_shapes(ck.net) == param_shapes(baseline)
    with pytest.raises(CheckpointError, match="inference export"):
        read_train_state(BUNDLED)
    p = LocalPolicy.from_checkpoint(BUNDLED, warmup=False)
    obs = p.dummy_observation()
    obs["prompt"] = "open the pot, put the block in, close the pot"
    a = p.infer(obs)["actions"]
    assert a.shape == (50, 7) and np.isfinite(a).all()
    assert np.abs(a[:, :3]).max() < 0.05  # per-step translation stays within 5 cm
