"""``ch``: Hermite scaffold + per-step residual, x0-prediction (docs/method.md section 4).

The network predicts the clean chunk ``a0_c = B theta + r`` (``r = 0`` without the residual
head, ``model.ch_residual = false``) plus a gripper head, and is sampled with
``v = (a_t - a0) / t`` in the flow sampler's Euler loop. Loss, by ``model.ch_supervision``:

- ``trajectory``: ``mean (B theta + r - a_c)^2 + mean (g_hat - g)^2``;
- ``theta_fd`` / ``theta_lsq``: ``mean (theta - theta*)^2 [+ mean (r - (a_c - B theta*))^2]
  + mean (g_hat - g)^2`` with ``theta*`` the finite-difference or least-squares coordinates
  of the clean chunk (:func:`ch_theta_target`), the residual term only with the residual head.

``x0 = mean (a0_c - a_c)^2`` is reported in every mode (in the total only for
``trajectory``).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from policy_server.bases import LinearBasis
from policy_server.hermite import knot_grid, operator_torch
from policy_server.models.config import ModelConfig
from policy_server.models.expert import ActionExpert
from policy_server.models.heads.base import FlowInputs, FlowMatchingNet, Terms, mlp
from vla_contracts.chunk_spec import ChunkSpec


class CHNet(FlowMatchingNet):
    """Hermite scaffold + per-step residual, x0-prediction."""

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__(spec, cfg)
        self.supervision = cfg.ch_supervision
        self.expert = ActionExpert(spec.T, spec.D, cfg.d_model, cfg.heads, cfg.expert_layers,
                                   cfg.ff_mult, language=cfg.language_film)
        self.theta_head = mlp(cfg.d_model, cfg.aux_hidden, self.basis.n_coef * spec.D_c)
        self.residual_head = nn.Linear(cfg.d_model, spec.D_c) if cfg.ch_residual else None
        self.gripper_head = nn.Linear(cfg.d_model, self.n_grip)

    @classmethod
    def check_training(cls, spec: ChunkSpec, cfg: ModelConfig) -> None:
        """``theta_lsq`` with the Hermite basis needs an identifiable operator."""
        if cfg.ch_supervision == "theta_lsq" and cfg.basis == "hermite":
            grid = knot_grid(spec.T, spec.K)
            if not grid.identifiable:
                raise ValueError(
                    f"model.ch_supervision = 'theta_lsq' needs an identifiable Hermite "
                    f"operator, but H is rank deficient for T={spec.T}, K={spec.K} (segment "
                    f"samples {grid.segment_samples}; every segment needs >= 4); use "
                    "'theta_fd' or 'trajectory'")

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

    def compute_loss(self, batch: dict, flow_inputs: FlowInputs,
                     parts: nn.Module | None = None) -> tuple[torch.Tensor, Terms]:
        ctx = self.batch_context(batch)
        a = batch["actions"]
        a_c = a.index_select(-1, self.smooth_idx)
        a_g = a.index_select(-1, self.grip_idx)
        _, t, a_t = flow_inputs(a)
        theta, r, a0 = self.components(a_t, t, ctx)
        terms: Terms = {"x0": F.mse_loss(a0.index_select(-1, self.smooth_idx), a_c),
                        "grip": F.mse_loss(a0.index_select(-1, self.grip_idx), a_g)}
        if self.supervision == "trajectory":
            return terms["x0"] + terms["grip"], terms
        target = ch_theta_target(self.basis, a_c, self.supervision)
        terms["theta"] = F.mse_loss(theta, target)
        total = terms["theta"] + terms["grip"]
        if self.residual_head is not None:
            terms["residual"] = F.mse_loss(r, a_c - self.basis_matrix(target) @ target)
            total = total + terms["residual"]
        return total, terms


def ch_theta_target(basis: LinearBasis, a_c: torch.Tensor, supervision: str) -> torch.Tensor:
    """CH's theta-space target: coordinates (..., n, D_c) of the clean chunk (..., T, D_c).

    ``theta_fd``: the Hermite finite-difference target encoder (knot positions and one-step
    velocities, :func:`policy_server.hermite.operator_torch.encode`; Hermite basis only).
    ``theta_lsq``: the least-squares fit ``(B^T B)^-1 B^T a_c``
    (:func:`policy_server.hermite.operator_torch.lstsq` for Hermite, solved in float64; the
    other bases' encoder, which is their least-squares fit).

    Raises:
        ValueError: another ``supervision`` (the valid ones are listed), ``theta_fd`` with a
            non-Hermite basis, or ``theta_lsq`` with a rank-deficient Hermite operator.
    """
    if supervision == "theta_fd":
        if basis.name != "hermite":
            raise ValueError(f"theta_fd targets need the hermite basis, got {basis.name!r}")
        return operator_torch.encode(a_c, basis.K)
    if supervision == "theta_lsq":
        if basis.name == "hermite":
            return operator_torch.lstsq(a_c.double(), basis.K).to(a_c.dtype)
        return basis.encode_torch(a_c)
    raise ValueError(f"unknown theta target {supervision!r}; valid: ['theta_fd', 'theta_lsq']")
