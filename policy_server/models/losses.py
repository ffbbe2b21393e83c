"""Training objectives of the four variants (docs/method.md sections 3-4), in normalised units.

Squared norms are averaged over elements (``mean``), so ``lambda`` weighs the per-element
Hermite error against the per-element flow error.

- flow: ``L_flow = mean (v(a_t, t, c) - (eps - a))^2`` with ``a_t = t eps + (1 - t) a``.
- reg: ``L_flow + lambda * mean (B theta_aux - a_c)^2``; the auxiliary head sees ``mean_tau h``
  from the same forward pass; its target is always the clean chunk.
- ch (x0-prediction), by ``model.ch_supervision``:
  ``trajectory``: ``mean (B theta + r - a_c)^2 + mean (g_hat - g)^2``;
  ``theta_fd`` / ``theta_lsq``: ``mean (theta - theta*)^2 [+ mean (r - (a_c - B theta*))^2]
  + mean (g_hat - g)^2`` with ``theta*`` the finite-difference or least-squares coordinates of
  the clean chunk (:func:`ch_theta_target`), the residual term only with the residual head.
  ``x0 = mean (a0_c - a_c)^2`` is reported in every mode (in the total only for
  ``trajectory``).
- dh: cross-entropy of the quantised target tokens (teacher forcing) + binary cross-entropy of
  the gripper logits on the open / closed state (:func:`dh_gripper_loss`).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vla_contracts.chunk_spec import ChunkSpec
from policy_server.bases import LinearBasis
from policy_server.hermite import knot_grid, operator_torch
from policy_server.hermite.quantize import dequantize, quantize
from policy_server.models.config import ModelConfig
from policy_server.models.nets import (AuxHermiteHead, CHNet, DHNet, FlowNet, build_net,
                                       gripper_closed)


class TrainingModel(nn.Module):
    """The inference network plus training-only parts (Reg's auxiliary head).

    Attributes:
        net: what gets deployed (``checkpoint.save_checkpoint`` stores only this).
        aux: the Reg auxiliary head, or None.
    """

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.net = build_net(spec, cfg)
        self.aux = AuxHermiteHead(spec, cfg) if cfg.variant == "reg" else None
        if cfg.variant == "ch" and cfg.ch_supervision == "theta_lsq" and cfg.basis == "hermite":
            grid = knot_grid(spec.T, spec.K)
            if not grid.identifiable:
                raise ValueError(
                    f"model.ch_supervision = 'theta_lsq' needs an identifiable Hermite operator, "
                    f"but H is rank deficient for T={spec.T}, K={spec.K} (segment samples "
                    f"{grid.segment_samples}; every segment needs >= 4); use 'theta_fd' or "
                    "'trajectory'")

    def _flow_inputs(self, a: torch.Tensor):
        eps = torch.randn_like(a)
        t = torch.rand(a.shape[0], device=a.device, dtype=a.dtype) * (1 - self.cfg.t_min)
        t = t + self.cfg.t_min
        tb = t.view(-1, 1, 1)
        return eps, t, tb * eps + (1 - tb) * a

    def loss(self, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:
        """Total loss and its named terms (floats) for one batch.

        ``batch``: ``images`` {cam: (B, 3, h, w)}, ``state`` (B, S), ``tokens`` (B, L),
        ``actions`` (B, T, D) normalised.
        """
        net = self.net
        a = batch["actions"]
        ctx = net.context(batch["images"], batch["state"], batch["tokens"])
        a_c = a.index_select(-1, net.smooth_idx)
        a_g = a.index_select(-1, net.grip_idx)
        terms: dict[str, torch.Tensor] = {}
        if isinstance(net, FlowNet):
            eps, t, a_t = self._flow_inputs(a)
            v, h = net.velocity(a_t, t, ctx)
            terms["flow"] = F.mse_loss(v, eps - a)
            total = terms["flow"]
            if self.aux is not None:
                # lambda = 0: the term is only logged, without a graph, so no gradient (not even
                # zeros, which change the grad-norm clip's rounding) reaches the auxiliary head
                # and reg trains bit for bit as flow (the paired control)
                with torch.set_grad_enabled(torch.is_grad_enabled()
                                            and self.cfg.lambda_hermite > 0):
                    theta = self.aux(h)
                    terms["hermite"] = F.mse_loss(net.basis_matrix(theta) @ theta, a_c)
                if self.cfg.lambda_hermite > 0:
                    total = total + self.cfg.lambda_hermite * terms["hermite"]
        elif isinstance(net, CHNet):
            _, t, a_t = self._flow_inputs(a)
            theta, r, a0 = net.components(a_t, t, ctx)
            terms["x0"] = F.mse_loss(a0.index_select(-1, net.smooth_idx), a_c)
            terms["grip"] = F.mse_loss(a0.index_select(-1, net.grip_idx), a_g)
            if self.cfg.ch_supervision == "trajectory":
                total = terms["x0"] + terms["grip"]
            else:
                target = ch_theta_target(net.basis, a_c, self.cfg.ch_supervision)
                terms["theta"] = F.mse_loss(theta, target)
                total = terms["theta"] + terms["grip"]
                if net.residual_head is not None:
                    terms["residual"] = F.mse_loss(r, a_c - net.basis_matrix(target) @ target)
                    total = total + terms["residual"]
        elif isinstance(net, DHNet):
            terms["ce"] = dh_token_loss(net, ctx, a_c)
            terms["grip"] = dh_gripper_loss(net.gripper_logits(ctx), a_g)
            total = terms["ce"] + terms["grip"]
        else:  # pragma: no cover - build_net only makes the three above
            raise TypeError(f"no loss for {type(net).__name__}")
        out = {k: float(v.detach()) for k, v in terms.items()}
        out["total"] = float(total.detach())
        return total, out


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


def dh_gripper_loss(logits: torch.Tensor, a_g: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy (mean over steps and grippers) of DH's gripper logits against the
    open / closed state of the normalised targets ``a_g`` (closed: physical target above
    :data:`policy_server.models.nets.GRIPPER_CLOSED_ABOVE` = 0.5).

    Raises:
        ValueError: ``logits`` and ``a_g`` differ in shape.
    """
    if logits.shape != a_g.shape:
        raise ValueError(f"gripper logits have shape {tuple(logits.shape)} but the targets "
                         f"{tuple(a_g.shape)}; both must be (B, T, n_grip)")
    return F.binary_cross_entropy_with_logits(logits, gripper_closed(a_g).to(logits.dtype))
