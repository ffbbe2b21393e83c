"""Inference networks of the four variants (all in normalised action units).

- :class:`FlowNet` serves both ``flow`` and ``reg``: Reg's auxiliary Hermite head is a
  training-only module (:class:`AuxHermiteHead`) kept outside the network, so the deployed
  parameter set, sampler and latency are exactly the baseline's.
- :class:`CHNet`: x0-prediction ``a0_c = B theta + r`` (``r = 0`` without the residual
  head, ``model.ch_residual = false``) plus a gripper head, sampled with
  ``v = (a_t - a0) / t`` in the same Euler loop.
- :class:`DHNet`: quantised basis tokens, K groups predicted autoregressively (teacher forcing
  in training, K sequential steps at inference), gripper per step from its own classification
  head (one open/closed logit per step and gripper; the class at inference).

Every network: ``context(images, state, tokens) -> ctx`` and ``sample(ctx, generator) ->
(B, T, D)``.
"""
from __future__ import annotations

import torch
from torch import nn

from policy_server.bases import LinearBasis, make_basis
from vla_contracts.chunk_spec import ChunkSpec
from policy_server.hermite.quantize import dequantize
from policy_server.models.config import ModelConfig
from policy_server.models.encoder import ObservationEncoder
from policy_server.models.expert import ActionExpert, DecoderStack
from vla_contracts.chunk_spec import STATE_PER_ARM


GRIPPER_CLOSED_ABOVE = 0.5
"""DH gripper classes: a physical gripper target (0 open .. 1 closed) above this is closed.

Gripper channels are normalised with the fixed range [0, 1] (``data/chunks.py:
compute_stats``), so the threshold is 0 in normalised units and the classes open / closed are
the normalised values -1 / +1 (physical 0 / 1)."""
GRIPPER_CLOSED_ABOVE_NORMALISED = 2.0 * GRIPPER_CLOSED_ABOVE - 1.0


def gripper_closed(a_g: torch.Tensor) -> torch.Tensor:
    """Binary open (0) / closed (1) state of normalised gripper targets, as ``a_g``'s dtype."""
    return (a_g > GRIPPER_CLOSED_ABOVE_NORMALISED).to(a_g.dtype)


def mlp(d_in: int, hidden: int, d_out: int) -> nn.Sequential:
    """Two-layer MLP (GELU)."""
    return nn.Sequential(nn.Linear(d_in, hidden), nn.GELU(), nn.Linear(hidden, d_out))


class PolicyNet(nn.Module):
    """Shared pieces: the observation encoder and the chunk layout."""

    variant = "base"

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__()
        self.T, self.D, self.D_c = spec.T, spec.D, spec.D_c
        self.n_grip = len(spec.gripper_index)
        self.flow_steps = cfg.flow_steps
        self.basis: LinearBasis = make_basis(cfg.basis, spec.T, spec.K)
        self.register_buffer("smooth_idx", torch.tensor(spec.smooth_index), persistent=False)
        self.register_buffer("grip_idx", torch.tensor(spec.gripper_index), persistent=False)
        perm = torch.argsort(torch.tensor(spec.smooth_index + spec.gripper_index))
        self.register_buffer("perm", perm, persistent=False)
        self.encoder = ObservationEncoder(cfg, STATE_PER_ARM * len(spec.arms))

    def context(self, images: dict[str, torch.Tensor], state: torch.Tensor,
                tokens: torch.Tensor) -> torch.Tensor:
        return self.encoder(images, state, tokens)

    def assemble(self, smooth: torch.Tensor, grip: torch.Tensor) -> torch.Tensor:
        """(..., T, D_c) smooth + (..., T, n_grip) gripper -> (..., T, D) in channel order."""
        return torch.cat([smooth, grip], -1).index_select(-1, self.perm)

    def basis_matrix(self, like: torch.Tensor) -> torch.Tensor:
        return self.basis.matrix(like.device, like.dtype)

    def noise(self, batch: int, generator: torch.Generator | None, like: torch.Tensor):
        eps = torch.randn(batch, self.T, self.D, generator=generator, dtype=torch.float32)
        return eps.to(device=like.device, dtype=like.dtype)

    def euler(self, ctx: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """docs/method.md section 3: from eps at t = 1, N Euler steps of -1/N down to t = 0."""
        x = self.noise(ctx.shape[0], generator, ctx)
        n = self.flow_steps
        for k in range(n):
            t = torch.full((ctx.shape[0],), 1.0 - k / n, device=ctx.device, dtype=ctx.dtype)
            x = x - self.velocity(x, t, ctx)[0] / n
        return x

    def velocity(self, a_t, t, ctx):  # pragma: no cover - overridden
        raise NotImplementedError


class FlowNet(PolicyNet):
    """Baseline flow matching (also the deployed Reg network)."""

    variant = "flow"

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__(spec, cfg)
        self.expert = ActionExpert(spec.T, spec.D, cfg.d_model, cfg.heads, cfg.expert_layers,
                                   cfg.ff_mult, language=cfg.language_film)
        self.velocity_head = nn.Linear(cfg.d_model, spec.D)

    def velocity(self, a_t: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor):
        """Return (v (B, T, D), features h (B, T, d))."""
        h = self.expert(a_t, t, ctx)
        return self.velocity_head(h), h

    def sample(self, ctx: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return self.euler(ctx, generator)


class AuxHermiteHead(nn.Module):
    """Reg's training-only head: ``theta_aux = MLP_aux(mean_tau h_tau)`` (n_coef x D_c)."""

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__()
        self.n_coef = make_basis(cfg.basis, spec.T, spec.K).n_coef
        self.D_c = spec.D_c
        self.mlp = mlp(cfg.d_model, cfg.aux_hidden, self.n_coef * spec.D_c)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.mlp(h.mean(1)).view(-1, self.n_coef, self.D_c)


class CHNet(PolicyNet):
    """Hermite scaffold + per-step residual, x0-prediction."""

    variant = "ch"

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__(spec, cfg)
        self.expert = ActionExpert(spec.T, spec.D, cfg.d_model, cfg.heads, cfg.expert_layers,
                                   cfg.ff_mult, language=cfg.language_film)
        self.theta_head = mlp(cfg.d_model, cfg.aux_hidden, self.basis.n_coef * spec.D_c)
        self.residual_head = nn.Linear(cfg.d_model, spec.D_c) if cfg.ch_residual else None
        self.gripper_head = nn.Linear(cfg.d_model, self.n_grip)

    def components(self, a_t: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor):
        """Return ``(theta (B, n, D_c), r (B, T, D_c), a0_hat (B, T, D))``; smooth part of
        a0_hat is exactly ``B @ theta + r`` (``r`` is zeros without the residual head)."""
        h = self.expert(a_t, t, ctx)
        theta = self.theta_head(h.mean(1)).view(-1, self.basis.n_coef, self.D_c)
        if self.residual_head is None:
            r = h.new_zeros(h.shape[0], self.T, self.D_c)
        else:
            r = self.residual_head(h)
        smooth = self.basis_matrix(theta) @ theta + r
        return theta, r, self.assemble(smooth, self.gripper_head(h))

    def velocity(self, a_t: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor):
        a0 = self.components(a_t, t, ctx)[2]
        return (a_t - a0) / t.view(-1, 1, 1), a0

    def sample(self, ctx: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return self.euler(ctx, generator)


class DHNet(PolicyNet):
    """Hermite tokens: K groups of quantised coordinates, segment-level autoregression."""

    variant = "dh"

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__(spec, cfg)
        self.bins, self.K = cfg.bins, spec.K
        self.groups = self.basis.groups
        self.g_max = max(len(g) for g in self.groups)
        d = cfg.d_model
        self.seg_queries = nn.Parameter(torch.randn(1, self.K, d) * 0.02)
        self.prev_in = nn.Linear(self.g_max * spec.D_c, d)
        self.blocks = DecoderStack(d, cfg.heads, cfg.expert_layers, cfg.ff_mult)
        self.token_head = nn.Linear(d, self.g_max * spec.D_c * cfg.bins)
        self.gripper_head = mlp(d, d, spec.T * self.n_grip)
        causal = torch.triu(torch.full((self.K, self.K), float("-inf")), diagonal=1)
        self.register_buffer("causal", causal, persistent=False)
        n = self.basis.n_coef
        self.register_buffer("theta_lo", torch.full((n, spec.D_c), -1.0), persistent=False)
        self.register_buffer("theta_hi", torch.full((n, spec.D_c), 1.0), persistent=False)

    def set_ranges(self, lo, hi) -> None:
        """Per-coordinate quantisation range (normalised units), shape (n_coef, D_c)."""
        self.theta_lo.copy_(torch.as_tensor(lo, dtype=torch.float32))
        self.theta_hi.copy_(torch.as_tensor(hi, dtype=torch.float32))

    def _group_values(self, theta: torch.Tensor, k: int) -> torch.Tensor:
        """Coordinates of group k, zero-padded to g_max rows, flattened: (B, g_max * D_c)."""
        g = theta[:, list(self.groups[k])]
        pad = self.g_max - g.shape[1]
        if pad:
            g = torch.cat([g, g.new_zeros(g.shape[0], pad, g.shape[2])], 1)
        return g.flatten(1)

    def logits(self, ctx: torch.Tensor, theta_prev: torch.Tensor) -> torch.Tensor:
        """Teacher-forced token logits (B, K, g_max, D_c, bins) given coordinates ``theta_prev``
        (B, n_coef, D_c) of which group k sees only groups < k."""
        batch = ctx.shape[0]
        inputs = [ctx.new_zeros(batch, self.prev_in.in_features)]
        inputs += [self._group_values(theta_prev, k) for k in range(self.K - 1)]
        x = self.seg_queries + self.prev_in(torch.stack(inputs, 1))
        h = self.blocks(x, ctx, self.causal)
        return self.token_head(h).view(batch, self.K, self.g_max, self.D_c, self.bins)

    def gripper_logits(self, ctx: torch.Tensor) -> torch.Tensor:
        """Per-step closed-vs-open logits (B, T, n_grip); ``sigmoid`` is P(closed)."""
        return self.gripper_head(ctx.mean(1)).view(-1, self.T, self.n_grip)

    def gripper(self, ctx: torch.Tensor) -> torch.Tensor:
        """Per-step gripper class (B, T, n_grip) in normalised units: +1 closed where the
        logit is > 0 (P(closed) > 0.5), else -1 open (physical 1 / 0).

        The class, not the probability, goes out: the gripper is commanded open or closed,
        and a probability would blur the two where the demonstrations disagree, the mean of
        two modes that the classification head exists to avoid. This matches DH's greedy
        (argmax) decoding of its tokens."""
        closed = self.gripper_logits(ctx) > 0
        return closed.to(ctx.dtype) * 2.0 - 1.0

    def dequantize_tokens(self, q: torch.Tensor) -> torch.Tensor:
        return dequantize(q, self.theta_lo, self.theta_hi, self.bins)

    def sample(self, ctx: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """K sequential greedy steps (no flow ODE); ``generator`` is unused (deterministic)."""
        batch = ctx.shape[0]
        theta = ctx.new_zeros(batch, self.basis.n_coef, self.D_c)
        for k in range(self.K):
            logits = self.logits(ctx, theta)[:, k]
            idx = list(self.groups[k])
            q = logits[:, : len(idx)].argmax(-1)
            theta[:, idx] = dequantize(q, self.theta_lo[idx], self.theta_hi[idx], self.bins)
        smooth = self.basis_matrix(theta) @ theta
        return self.assemble(smooth, self.gripper(ctx))


NETS: dict[str, type[PolicyNet]] = {"flow": FlowNet, "reg": FlowNet, "ch": CHNet, "dh": DHNet}


def build_net(spec: ChunkSpec, cfg: ModelConfig) -> PolicyNet:
    """The inference network of ``cfg.variant`` (Reg builds the baseline FlowNet)."""
    if cfg.variant not in NETS:
        raise ValueError(f"unknown variant {cfg.variant!r}; available: {sorted(NETS)}")
    return NETS[cfg.variant](spec, cfg)
