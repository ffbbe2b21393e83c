"""Observation encoder standing in for the vision-language backbone.

Context tokens ``c`` (B x N_ctx x d): per camera ``image_tokens^2`` tokens from a small CNN
(shared weights, a learned per-camera embedding added), one proprioception token, one
instruction token. Images enter as float in [-1, 1], shape (B, 3, H, W).

``model.observation = "state"`` (privileged simulator state): no image encoder; an MLP maps
the normalised state vector (proprioception + object poses) to ``state_tokens`` tokens, plus
the instruction token.
"""
from __future__ import annotations

import torch
from torch import nn

from policy_server.models.config import ModelConfig
from policy_server.models.text import TextEncoder


class ImageEncoder(nn.Module):
    """Stride-2 conv stages (GroupNorm + GELU), average-pooled to a grid of tokens."""

    def __init__(self, channels: tuple[int, ...], grid: int, d_model: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 3
        for i, c in enumerate(channels):
            k = 5 if i == 0 else 3
            layers += [nn.Conv2d(c_in, c, k, stride=2, padding=k // 2),
                       nn.GroupNorm(min(8, c), c), nn.GELU()]
            c_in = c
        self.conv = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(grid)
        self.proj = nn.Linear(c_in, d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, grid^2, d_model)."""
        f = self.pool(self.conv(x))
        return self.proj(f.flatten(2).transpose(1, 2))


class StateEncoder(nn.Module):
    """``state`` mode: normalised state vector -> ``n_tokens`` context tokens (3-layer MLP)."""

    def __init__(self, state_dim: int, d_model: int, n_tokens: int) -> None:
        super().__init__()
        self.n_tokens, self.d_model = n_tokens, d_model
        hidden = 2 * d_model
        self.mlp = nn.Sequential(nn.Linear(state_dim, hidden), nn.GELU(),
                                 nn.Linear(hidden, hidden), nn.GELU(),
                                 nn.Linear(hidden, n_tokens * d_model))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """(B, S) -> (B, n_tokens, d_model)."""
        return self.mlp(state).view(-1, self.n_tokens, self.d_model)


class ObservationEncoder(nn.Module):
    """Images + proprioception + instruction -> context tokens (``state`` mode: state MLP
    tokens + instruction)."""

    def __init__(self, cfg: ModelConfig, state_dim: int) -> None:
        super().__init__()
        self.mode = cfg.observation
        self.text = TextEncoder(cfg.text_encoder, cfg.vocab_size, cfg.d_model)
        self.norm = nn.LayerNorm(cfg.d_model)
        if self.mode == "state":
            from policy_server.data.objects import OBJECT_POSE_DIM

            self.cameras: tuple[str, ...] = ()
            self.state_mlp = StateEncoder(state_dim + OBJECT_POSE_DIM * len(cfg.objects),
                                          cfg.d_model, cfg.state_tokens)
            return
        self.cameras = tuple(cfg.cameras)
        self.image = ImageEncoder(tuple(cfg.cnn_channels), cfg.image_tokens, cfg.d_model)
        self.camera_embed = nn.Parameter(torch.zeros(len(self.cameras), 1, cfg.d_model))
        self.state = nn.Sequential(nn.Linear(state_dim, cfg.d_model), nn.GELU(),
                                   nn.Linear(cfg.d_model, cfg.d_model))

    @property
    def n_tokens_per_camera(self) -> int:
        return self.image.pool.output_size ** 2  # type: ignore[operator]

    def forward(self, images: dict[str, torch.Tensor], state: torch.Tensor,
                tokens: torch.Tensor) -> torch.Tensor:
        """Return context tokens (B, N_ctx, d_model); ``state`` (B, S) is the model's state
        vector (with the object poses in the ``state`` mode, where ``images`` is unused)."""
        if self.mode == "state":
            return self.norm(torch.cat([self.state_mlp(state), self.text(tokens)], 1))
        batch = state.shape[0]
        stacked = torch.cat([images[c] for c in self.cameras], 0)
        feats = self.image(stacked).view(len(self.cameras), batch, -1, self.camera_embed.shape[-1])
        feats = feats + self.camera_embed.unsqueeze(1)
        img_tokens = feats.permute(1, 0, 2, 3).reshape(batch, -1, feats.shape[-1])
        ctx = torch.cat([img_tokens, self.state(state).unsqueeze(1), self.text(tokens)], 1)
        return self.norm(ctx)
