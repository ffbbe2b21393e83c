"""Instruction encoders: the pretrained MiniLM sentence embedding and the hashed tokenizer."""
from __future__ import annotations

import numpy as np
import pytest

from policy_server.checkpoint import create_untrained_checkpoint
from policy_server.local_policy import LocalPolicy
from policy_server.models.config import ModelConfig
from policy_server.models.text import minilm_embedding, prompt_features, tokenize
from test_models_fixtures import SPEC, one_torch_thread, tiny_model  # noqa: F401


def test_minilm_is_a_real_pretrained_sentence_encoder():
    a = minilm_embedding("pick up the red block")
    assert a.shape == (384,) and a.dtype == np.float32
    assert np.linalg.norm(a) == pytest.approx(1.0, abs=1e-5)
    assert minilm_embedding("pick up the red block") is a  # computed once per prompt
    near = float(a @ minilm_embedding("grab the red cube"))
    far = float(a @ minilm_embedding("what is the weather in Paris tomorrow"))
    assert near > far + 0.2, (near, far)


def test_default_model_uses_minilm_and_prompts_change_chunks(tmp_path):
    assert ModelConfig().text_encoder == "minilm"
    cfg = tiny_model("dh", text_encoder="minilm")
    create_untrained_checkpoint(tmp_path, SPEC, cfg, seed=1)
    p = LocalPolicy.from_checkpoint(tmp_path)
    obs = p.dummy_observation()
    a = p.infer({**obs, "prompt": "stack the blue block"})["actions"]
    b = p.infer({**obs, "prompt": "open the gripper and retreat"})["actions"]
    assert not np.array_equal(a, b)


def test_hashed_tokenizer_is_stable_and_padded():
    ids = tokenize("Pick up the RED block!", 64, 8)
    assert ids == tokenize("pick up the red block", 64, 8)
    assert len(ids) == 8 and ids[5:] == [0, 0, 0] and all(0 < i < 64 for i in ids[:5])
    assert prompt_features("a b", "hashed", 64, 4).dtype == np.int64
    with pytest.raises(ValueError, match="available: \\['minilm', 'hashed'\\]"):
        prompt_features("a", "bert", 64, 4)
    with pytest.raises(ValueError, match="text_encoder"):
        ModelConfig(text_encoder="bert")  # type: ignore[arg-type]


def test_inference_first_then_training_in_one_process(tmp_path):
    """Caches filled under inference mode must not break a later training step."""
    import torch

    from policy_server.models.losses import TrainingModel
    from test_models_fixtures import synthetic_episodes
    from policy_server.data.chunks import ChunkDataset, compute_stats

    cfg = tiny_model("ch", basis="poly")
    create_untrained_checkpoint(tmp_path, SPEC, cfg)
    LocalPolicy.from_checkpoint(tmp_path).infer(
        LocalPolicy.from_checkpoint(tmp_path, warmup=False).dummy_observation())
    eps = synthetic_episodes(1, steps=12)
    model = TrainingModel(SPEC, cfg)
    loss, _ = model.loss(ChunkDataset(eps, SPEC, cfg, compute_stats(eps, SPEC, cfg)).batch([0]))
    loss.backward()
    assert torch.isfinite(loss)


def test_the_encoder_child_process_gives_the_same_embedding_and_spares_the_parent(tmp_path):
    """After ``encode_in_subprocess`` the parent never imports the encoder's packages."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    code = (
        "import sys, os, numpy as np\n"
        "from policy_server.models import text\n"
        "text.encode_in_subprocess()\n"
        "e = text.minilm_embedding('grab the red cube')\n"
        "child = text._CHILD.pool\n"
        "pids = [p.pid for p in child._processes.values()]\n"
        "np.save(sys.argv[1], e)\n"
        "print(text._MINILM is None, 'sentence_transformers' in sys.modules, "
        "bool(pids) and os.getpid() not in pids, e.flags.writeable)\n")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "e.npy")], cwd=root,
                         capture_output=True, text=True, timeout=300,
                         env=dict(os.environ, PYTHONPATH=str(root)))
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "False", "True", "False"], out.stdout
    np.testing.assert_allclose(np.load(tmp_path / "e.npy"), minilm_embedding("grab the red cube"),
                               rtol=1e-5, atol=1e-6)


def test_a_prepared_prompt_the_cache_cannot_hold_never_runs_the_encoder_in_inference(
        tmp_path, monkeypatch):
    """The server embeds an unseen prompt on its prompt worker (``prepare_prompt``); inference
    must then find its features even when the bounded embedding cache could not keep it."""
    from policy_server.models import text, text_cache

    cfg = tiny_model("reg", text_encoder="minilm")
    create_untrained_checkpoint(tmp_path, SPEC, cfg, seed=1)
    p = LocalPolicy.from_checkpoint(tmp_path)
    prompt = "\u6293\u4f4f\u7ea2\u8272\u65b9\u5757" * 341  # 2,046 CJK characters: ~5.7 KB
    text_cache.configure(1000, 4096)  # smaller than that one entry
    try:
        assert not p.prompt_ready(prompt)
        p.prepare_prompt(prompt)
        assert text_cache.lookup(prompt) is None  # the cache could not keep it
        assert p.prompt_ready(prompt)

        def no_encoder(prompt: str) -> np.ndarray:
            raise AssertionError("the text encoder ran during inference")

        monkeypatch.setattr(text, "_encode_here", no_encoder)
        assert p.infer({**p.dummy_observation(), "prompt": prompt})["actions"].shape == \
            (SPEC.T, SPEC.D)
    finally:
        text_cache.configure()


def test_a_prompt_arriving_while_the_encoder_child_is_switched_never_encodes_in_the_parent(
        monkeypatch):
    """``encode_in_subprocess`` replaces the child in one step: a prompt embedded while the
    old child shuts down goes to the new child, never to an encoder loaded in the parent.
    The child is a stand-in pool here (it records the submission); the parent's encoder is
    replaced by one that records that it ran."""
    from concurrent.futures import Future

    from policy_server.models import text, text_cache

    where: list[str] = []

    class RecordingPool:
        first = [True]  # only the first child's shutdown sees a prompt arrive

        def __init__(self, *args, **kwargs) -> None:
            self.closed, self.first_child = False, self.first.pop() if self.first else False

        def submit(self, fn, prompt):
            where.append(f"child:{prompt}")
            done: Future = Future()
            done.set_result(np.zeros(text.MINILM_DIM, np.float32))
            return done

        def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
            if self.first_child and not self.closed:  # a prompt arrives while it shuts down
                self.closed = True
                text.minilm_embedding("arrives during the switch")

    def parent_encoder(prompt: str) -> np.ndarray:
        where.append(f"parent:{prompt}")
        return np.zeros(text.MINILM_DIM, np.float32)

    monkeypatch.setattr(text, "ProcessPoolExecutor", RecordingPool)
    monkeypatch.setattr(text, "_encode_here", parent_encoder)
    text_cache.clear_memory()
    try:
        text.encode_in_subprocess(True)
        text.minilm_embedding("starts the first child")
        text.encode_in_subprocess(True, nice=5)  # replaces the child
        assert where == ["child:starts the first child", "child:arrives during the switch"]
    finally:
        text.encode_in_subprocess(False)
        text_cache.clear_memory()
