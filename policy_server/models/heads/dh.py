"""``dh``: quantised basis tokens, segment-level autoregression (docs/method.md section 4).

K groups of quantised coordinates are predicted autoregressively (teacher forcing in
training, K sequential greedy steps at inference, no flow ODE); the gripper comes per step
from its own classification head (one open/closed logit per step and gripper; the class at
inference). Loss: cross-entropy of the quantised target tokens (:func:`dh_token_loss`) +
binary cross-entropy of the gripper logits on the open / closed state
(:func:`dh_gripper_loss`). The quantisation range per coordinate comes from the dataset
statistics (:meth:`DHNet.load_stats`).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import nn

from policy_server.hermite.quantize import dequantize, quantize
from policy_server.models.config import ModelConfig
from policy_server.models.expert import DecoderStack
from policy_server.models.heads.base import FlowInputs, PolicyNet, Terms, mlp
from vla_contracts.chunk_spec import ChunkSpec

if TYPE_CHECKING:
    from policy_server.models.rtc import PrefixGuidance
    from policy_server.normalization import Stats

GRIPPER_CLOSED_ABOVE = 0.5
"""DH gripper classes: a physical gripper target (0 open .. 1 closed) above this is closed.

Gripper channels are normalised with the fixed range [0, 1] (``data/chunks.py:
compute_stats``), so the threshold is 0 in normalised units and the classes open / closed are
the normalised values -1 / +1 (physical 0 / 1)."""
GRIPPER_CLOSED_ABOVE_NORMALISED = 2.0 * GRIPPER_CLOSED_ABOVE - 1.0


def gripper_closed(a_g: torch.Tensor) -> torch.Tensor:
    """Binary open (0) / closed (1) state of normalised gripper targets, as ``a_g``'s dtype."""
    return (a_g > GRIPPER_CLOSED_ABOVE_NORMALISED).to(a_g.dtype)


class DHNet(PolicyNet):
    """Hermite tokens: K groups of quantised coordinates, segment-level autoregression."""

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

    def load_stats(self, stats: "Stats") -> None:
        """The quantisation range of every coordinate (``stats.theta_lo`` / ``theta_hi``)."""
        self.set_ranges(stats.theta_lo, stats.theta_hi)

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

    def compute_loss(self, batch: dict, flow_inputs: FlowInputs,
                     parts: nn.Module | None = None) -> tuple[torch.Tensor, Terms]:
        """Token cross-entropy + gripper binary cross-entropy (draws no flow noise)."""
        ctx = self.batch_context(batch)
        a = batch["actions"]
        terms: Terms = {"ce": dh_token_loss(self, ctx, a.index_select(-1, self.smooth_idx)),
                        "grip": dh_gripper_loss(self.gripper_logits(ctx),
                                                a.index_select(-1, self.grip_idx))}
        return terms["ce"] + terms["grip"], terms

    def sample_actions(self, ctx: torch.Tensor, generator: torch.Generator | None = None,
                       prefix: "PrefixGuidance | None" = None) -> torch.Tensor:
        """K sequential greedy steps (no flow ODE); ``generator`` is unused (deterministic)."""
        self._refuse_prefix(prefix)
        batch = ctx.shape[0]
        theta = ctx.new_zeros(batch, self.basis.n_coef, self.D_c)
        for k in range(self.K):
            logits = self.logits(ctx, theta)[:, k]
            idx = list(self.groups[k])
            q = logits[:, : len(idx)].argmax(-1)
            theta[:, idx] = dequantize(q, self.theta_lo[idx], self.theta_hi[idx], self.bins)
        smooth = self.basis_matrix(theta) @ theta
        return self.assemble(smooth, self.gripper(ctx))


def dh_token_loss(net: DHNet, ctx: torch.Tensor, a_c: torch.Tensor) -> torch.Tensor:
    """Teacher-forced cross-entropy of the quantised basis coordinates of ``a_c``."""
    theta = net.basis.encode_torch(a_c)
    q = quantize(theta, net.theta_lo, net.theta_hi, net.bins)
    theta_hat = dequantize(q, net.theta_lo, net.theta_hi, net.bins)
    logits = net.logits(ctx, theta_hat)
    losses = []
    for k, idx in enumerate(net.groups):
        lg = logits[:, k, : len(idx)]  # (B, g, D_c, bins)
        losses.append(F.cross_entropy(lg.reshape(-1, net.bins), q[:, list(idx)].reshape(-1),
                                      reduction="sum"))
    return torch.stack(losses).sum() / q.numel()


def dh_gripper_loss(logits: torch.Tensor, a_g: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy (mean over steps and grippers) of DH's gripper logits against the
    open / closed state of the normalised targets ``a_g`` (closed: physical target above
    :data:`GRIPPER_CLOSED_ABOVE` = 0.5).

    Raises:
        ValueError: ``logits`` and ``a_g`` differ in shape.
    """
    if logits.shape != a_g.shape:
        raise ValueError(f"gripper logits have shape {tuple(logits.shape)} but the targets "
                         f"{tuple(a_g.shape)}; both must be (B, T, n_grip)")
    return F.binary_cross_entropy_with_logits(logits, gripper_closed(a_g).to(logits.dtype))
