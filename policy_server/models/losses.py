"""Training objectives of the four variants (docs/method.md sections 3-4), in normalised units.

Squared norms are averaged over elements (``mean``), so ``lambda`` weighs the per-element
Hermite error against the per-element flow error.

- flow: ``L_flow = mean (v(a_t, t, c) - (eps - a))^2`` with ``a_t = t eps + (1 - t) a``.
- reg: ``L_flow + lambda * mean (B theta_aux - a_c)^2``; the auxiliary head sees ``mean_tau h``
  from the same forward pass; its target is always the clean chunk.
- ch: ``mean (B theta + r - a_c)^2 + mean (g_hat - g)^2`` (x0-prediction).
- dh: cross-entropy of the quantised target tokens (teacher forcing) + gripper MSE.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vla_contracts.chunk_spec import ChunkSpec
from policy_server.hermite.quantize import dequantize, quantize
from policy_server.models.config import ModelConfig
from policy_server.models.nets import AuxHermiteHead, CHNet, DHNet, FlowNet, build_net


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
                theta = self.aux(h)
                terms["hermite"] = F.mse_loss(net.basis_matrix(theta) @ theta, a_c)
                total = total + self.cfg.lambda_hermite * terms["hermite"]
        elif isinstance(net, CHNet):
            _, t, a_t = self._flow_inputs(a)
            a0 = net.components(a_t, t, ctx)[2]
            terms["x0"] = F.mse_loss(a0.index_select(-1, net.smooth_idx), a_c)
            terms["grip"] = F.mse_loss(a0.index_select(-1, net.grip_idx), a_g)
            total = terms["x0"] + terms["grip"]
        elif isinstance(net, DHNet):
            terms["ce"] = dh_token_loss(net, ctx, a_c)
            terms["grip"] = F.mse_loss(net.gripper(ctx), a_g)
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
