"""The instruction conditions the policy: FiLM on the image features, and a trained policy
given the same observation with two instructions returns the two different chunks it was
shown."""
from __future__ import annotations

import numpy as np
import torch

from policy_server.local_policy import LocalPolicy
from policy_server.models.config import ModelConfig, TrainConfig
from policy_server.models.encoder import ObservationEncoder
from policy_server.models.text import prompt_features
from policy_server.training.trainer import Trainer
from test_models_fixtures import SPEC, one_torch_thread, synthetic_episodes, tiny_model  # noqa: F401

LEFT, RIGHT = "slide the block to the left", "slide the block to the right"


def _features(cfg: ModelConfig, prompts: list[str]) -> torch.Tensor:
    return torch.as_tensor(np.stack([prompt_features(p, cfg.text_encoder, cfg.vocab_size,
                                                     cfg.max_prompt_tokens) for p in prompts]))


def _image_tokens(cfg: ModelConfig, prompts: list[str]) -> torch.Tensor:
    torch.manual_seed(0)
    enc = ObservationEncoder(cfg, 8).eval()
    gen = torch.Generator().manual_seed(1)
    images = {c: torch.rand(1, 3, *cfg.image_size, generator=gen).repeat(len(prompts), 1, 1, 1)
              * 2 - 1 for c in cfg.cameras}
    state = torch.zeros(len(prompts), 8)
    with torch.no_grad():
        ctx = enc(images, state, _features(cfg, prompts))
    return ctx[:, : len(cfg.cameras) * enc.n_tokens_per_camera]


def test_the_minilm_instruction_film_conditions_the_image_features():
    cfg = ModelConfig(d_model=64, cnn_channels=(16, 32), image_size=(32, 32))
    assert cfg.text_encoder == "minilm" and cfg.language_film
    tokens = _image_tokens(cfg, [LEFT, RIGHT])
    assert (tokens[0] - tokens[1]).abs().max() > 1e-3
    plain = _image_tokens(cfg.replace(language_film=False), [LEFT, RIGHT])
    assert torch.allclose(plain[0], plain[1], atol=1e-6)  # without FiLM the CNN is blind to it


def _two_instruction_episodes(steps: int = 12):
    """Two episodes with the same frames and states; the instruction alone says whether the
    arm moves +y or -y."""
    base = synthetic_episodes(1, steps=steps)[0]
    eps = []
    for prompt, sign in ((LEFT, 1.0), (RIGHT, -1.0)):
        acts = base.actions.copy()
        acts[:, 1] = sign * 0.01
        acts[-1, :6] = 0.0
        eps.append(type(base)(base.images, base.state, acts, prompt, base.dt))
    return eps


def test_same_observation_with_two_instructions_gives_their_two_chunks(tmp_path):
    eps = _two_instruction_episodes()
    train = TrainConfig(steps=150, batch_size=16, lr=3e-3, min_lr=3e-4, warmup_steps=10,
                        val_fraction=0.0, val_every=0, ckpt_every=0, log_every=10,
                        random_shift_px=0)
    cfg = tiny_model("ch", train=train, d_model=32, max_prompt_tokens=8)
    assert cfg.language_film
    res = Trainer(SPEC, cfg, eps, tmp_path, progress=False).run()
    policy = LocalPolicy.from_checkpoint(res.final, warmup=False, seed=0)
    dy = {}
    for prompt in (LEFT, RIGHT):
        obs = {"images": {"scene": eps[0].images["scene"][3]}, "state": eps[0].state[3],
               "prompt": prompt}
        dy[prompt] = float(policy.infer(obs)["actions"][:6, 1].mean())
    assert dy[LEFT] > 0.005 and dy[RIGHT] < -0.005, dy
