"""``reg``: the baseline plus a training-only auxiliary Hermite head (docs/method.md section 4).

Loss ``L_flow + lambda * mean (B theta_aux - a_c)^2``: the auxiliary head
(:class:`AuxHermiteHead`, a training part kept outside the network) sees ``mean_tau h`` from
the same forward pass; its target is always the clean chunk. The deployed network, its
parameters, sampler and latency are exactly the baseline's (:class:`FlowNet`).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from policy_server.bases import make_basis
from policy_server.models.config import ModelConfig
from policy_server.models.heads.base import FlowInputs, Terms, mlp
from policy_server.models.heads.flow import FlowNet
from vla_contracts.chunk_spec import ChunkSpec


class AuxHermiteHead(nn.Module):
    """Reg's training-only head: ``theta_aux = MLP_aux(mean_tau h_tau)`` (n_coef x D_c)."""

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__()
        self.n_coef = make_basis(cfg.basis, spec.T, spec.K).n_coef
        self.D_c = spec.D_c
        self.mlp = mlp(cfg.d_model, cfg.aux_hidden, self.n_coef * spec.D_c)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.mlp(h.mean(1)).view(-1, self.n_coef, self.D_c)


class RegNet(FlowNet):
    """The baseline network trained with the auxiliary Hermite loss (weight
    ``model.lambda_hermite``)."""

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__(spec, cfg)
        self.lambda_hermite = cfg.lambda_hermite

    def training_parts(self, spec: ChunkSpec, cfg: ModelConfig) -> nn.Module:
        return AuxHermiteHead(spec, cfg)

    def compute_loss(self, batch: dict, flow_inputs: FlowInputs,
                     parts: nn.Module | None = None) -> tuple[torch.Tensor, Terms]:
        if parts is None:
            raise ValueError("the reg head's loss needs its auxiliary head (training_parts)")
        loss, h = self.flow_loss(batch, flow_inputs)
        terms = {"flow": loss}
        a_c = batch["actions"].index_select(-1, self.smooth_idx)
        # lambda = 0: the term is only logged, without a graph, so no gradient (not even
        # zeros, which change the grad-norm clip's rounding) reaches the auxiliary head and
        # reg trains bit for bit as flow (the paired control)
        with torch.set_grad_enabled(torch.is_grad_enabled() and self.lambda_hermite > 0):
            theta = parts(h)
            terms["hermite"] = F.mse_loss(self.basis_matrix(theta) @ theta, a_c)
        if self.lambda_hermite > 0:
            loss = loss + self.lambda_hermite * terms["hermite"]
        return loss, terms
