"""The committed image + language checkpoint (checkpoints/franka_sim_img_lang_ch) loads as an
inference export for config/franka_sim.yaml, sees only cameras, proprioception and the
instruction, is served without loading the text encoder for the stand-in's instructions, and
answers two instructions with two different chunks."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hermite_vla_ros.config import load_config
from hermite_vla_ros.policy.backend import check_checkpoint
from policy_server.checkpoint import CheckpointError, load_checkpoint, read_train_state
from policy_server.local_policy import LocalPolicy
from policy_server.models import text_cache
from robot_drivers.mujoco_sim.tasks import TASKS

ROOT = Path(__file__).resolve().parent.parent
CKPT = ROOT / "checkpoints" / "franka_sim_img_lang_ch"

pytestmark = pytest.mark.skipif(not CKPT.is_dir(), reason="no image checkpoint in this checkout")


def test_it_is_an_image_inference_export_the_stand_in_config_can_feed():
    ck = load_checkpoint(CKPT)
    cfg = load_config("franka_sim")
    assert ck.spec == cfg.chunk and ck.model.variant == "ch"
    assert ck.model.observation == "images" and list(ck.model.cameras) == ["scene", "wrist"]
    assert ck.model.language_film
    with pytest.raises(CheckpointError, match="inference export"):
        read_train_state(CKPT)
    check_checkpoint(cfg, CKPT)  # the config publishes both cameras at the checkpoint's size
    assert sum(f.stat().st_size for f in CKPT.iterdir()) < 6e6  # a few MB, committable


def test_every_stand_in_instruction_is_served_from_the_checkpoints_embeddings(tmp_path,
                                                                           monkeypatch):
    monkeypatch.setenv("HERMITE_PROMPT_CACHE", str(tmp_path))  # no user cache to lean on
    text_cache.clear_memory()
    assert text_cache.use_checkpoint(CKPT) == 1 + len(TASKS)  # as the node and `serve` do
    policy = LocalPolicy.from_checkpoint(CKPT, warmup=False, seed=0)
    before = text_cache.text_encoder_seconds()
    obs = policy.dummy_observation()
    assert "objects" not in policy.metadata["observation_spec"]
    chunks = {}
    for name, task in TASKS.items():
        policy.reset()  # the same sampler noise for every instruction
        chunks[name] = policy.infer(dict(obs, prompt=task.instruction))["actions"]
        assert chunks[name].shape == (50, 7) and np.isfinite(chunks[name]).all()
    assert text_cache.text_encoder_seconds() == before  # no encoder load, no new embedding
    policy.reset()
    again = policy.infer(dict(obs, prompt=TASKS["open_pot"].instruction))["actions"]
    np.testing.assert_array_equal(again, chunks["open_pot"])  # only the instruction differs
    names = sorted(chunks)
    gaps = [float(np.abs(chunks[a] - chunks[b]).max()) for i, a in enumerate(names)
            for b in names[i + 1:]]
    assert min(gaps) > 1e-3, gaps  # each instruction gives its own chunk
    text_cache.clear_memory()
