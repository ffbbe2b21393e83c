"""The bundled default checkpoint (models/franka_sim_state_ch, the one config/franka_sim.yaml
points at) loads, matches its config and infers on the state observation (privileged simulator
state: proprioception + object poses)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hermite_vla_ros.config import load_config
from policy_server.checkpoint import load_checkpoint, param_shapes, read_train_state
from policy_server.checkpoint import CheckpointError
from policy_server.local_policy import LocalPolicy
from policy_server.models.nets import CHNet, build_net

ROOT = Path(__file__).resolve().parent.parent
BUNDLED = ROOT / "models" / "franka_sim_state_ch"


def test_config_points_at_the_one_bundled_checkpoint():
    cfg = load_config("franka_sim")
    assert (ROOT / cfg.policy.checkpoint).resolve() == BUNDLED.resolve()
    assert sorted(p.name for p in (ROOT / "models").iterdir() if p.is_dir()) == [BUNDLED.name]


@pytest.mark.skipif(not BUNDLED.is_dir(), reason="no bundled checkpoint in this checkout")
def test_bundled_checkpoint_is_an_inference_export_for_franka_sim():
    ck = load_checkpoint(BUNDLED)
    cfg = load_config("franka_sim")
    assert ck.spec == cfg.chunk and ck.model.variant == "ch" and ck.model.observation == "state"
    assert isinstance(ck.net, CHNet)
    assert param_shapes(ck.net) == param_shapes(build_net(ck.spec, ck.model))
    assert sum(f.stat().st_size for f in BUNDLED.iterdir()) < 5e6  # a few MB, committable
    with pytest.raises(CheckpointError, match="inference export"):
        read_train_state(BUNDLED)
    p = LocalPolicy.from_checkpoint(BUNDLED, warmup=False)
    assert "objects" in p.metadata["observation_spec"]
    assert "images" not in p.metadata["observation_spec"]
    obs = p.dummy_observation()
    obs["prompt"] = "open the pot, put the block in, close the pot"
    a = p.infer(obs)["actions"]
    assert a.shape == (50, 7) and np.isfinite(a).all()
    assert np.abs(a[:, :3]).max() < 0.05  # per-step translation stays within 5 cm
