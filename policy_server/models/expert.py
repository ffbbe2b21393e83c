"""Action expert: a transformer decoder over query tokens that cross-attends to the context.

For flow / reg / ch the queries are the T noised action steps plus a flow-time embedding and
learned positions; the output is the per-step feature ``h`` (B x T x d). DH uses the same
block over its K segment queries with a causal mask.
"""
from __future__ import annotations

import math

import torch
from torch import nn


def time_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding of flow time t in [0, 1], (B,) -> (B, dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=t.dtype)
                      / half)
    args = (t[:, None] * 1000.0) * freqs[None, :]
    return torch.cat([torch.sin(args), torch.cos(args)], -1)


class DecoderStack(nn.Module):
    """``layers`` pre-norm transformer decoder layers (self-attn, cross-attn, MLP)."""

    def __init__(self, d_model: int, heads: int, layers: int, ff_mult: int) -> None:
        super().__init__()
        layer = nn.TransformerDecoderLayer(
            d_model, heads, dim_feedforward=ff_mult * d_model, dropout=0.0,
            activation="gelu", batch_first=True, norm_first=True,
        )
        self.layers = nn.TransformerDecoder(layer, layers)
        self.norm = nn.LayerNorm(d_model)

    def forward(self, x: torch.Tensor, ctx: torch.Tensor,
                causal: torch.Tensor | None = None) -> torch.Tensor:
        return self.norm(self.layers(x, ctx, tgt_mask=causal))


class ActionExpert(nn.Module):
    """(noised chunk a_t, flow time t, context c) -> features h (B x T x d).

    With ``language``, the instruction token (the context's last,
    ``policy_server.models.encoder.INSTRUCTION_TOKEN``) is projected and added to every query,
    as the flow-time embedding is, so the head is conditioned on it directly, not only through
    cross-attention.
    """

    def __init__(self, T: int, D: int, d_model: int, heads: int, layers: int,
                 ff_mult: int, language: bool = False) -> None:
        super().__init__()
        self.language = nn.Linear(d_model, d_model) if language else None
        self.d_model = d_model
        self.action_in = nn.Linear(D, d_model)
        self.pos = nn.Parameter(torch.randn(1, T, d_model) * 0.02)
        self.time_mlp = nn.Sequential(nn.Linear(d_model, d_model), nn.GELU(),
                                      nn.Linear(d_model, d_model))
        self.blocks = DecoderStack(d_model, heads, layers, ff_mult)

    def forward(self, a_t: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        temb = self.time_mlp(time_embedding(t, self.d_model)).unsqueeze(1)
        x = self.action_in(a_t) + self.pos + temb
        if self.language is not None:
            x = x + self.language(ctx[:, -1:])
        return self.blocks(x, ctx)
