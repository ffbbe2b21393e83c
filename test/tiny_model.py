"""A tiny model configuration for tests that train a few steps (seconds on a CPU)."""
from __future__ import annotations


def tiny_params_yaml(variant: str = "flow", rate_hz: float = 30.0,
                     cameras: tuple[str, ...] = ("scene", "wrist"), steps: int = 3,
                     every: int = 3, warmup: int = 1, driver_hz: float | None = None) -> str:
    """A ROS parameter file (``/**: ros__parameters``) with a T=10, W=5 chunk at ``rate_hz``
    (Hz), a 16x16-image model of ``variant`` with hashed prompts, and a training section of
    ``steps`` steps (validation and checkpoints every ``every`` steps)."""
    driver = f"\n    driver: {{mujoco: {{control_hz: {driver_hz}}}}}" if driver_hz else ""
    return f"""/**:
  ros__parameters:
    chunk: {{T: 10, W: 5, K: 2, rate_hz: {rate_hz}, arms: [arm]}}{driver}
    model:
      variant: {variant}
      cameras: [{", ".join(cameras)}]
      image_size: [16, 16]
      d_model: 32
      cnn_channels: [8, 16]
      image_tokens: 1
      expert_layers: 1
      heads: 2
      aux_hidden: 32
      bins: 32
      text_encoder: hashed
      train: {{steps: {steps}, batch_size: 8, warmup_steps: {warmup}, val_every: {every},
              ckpt_every: {every}, val_fraction: 0.3, log_every: 1, num_threads: 1}}
"""
