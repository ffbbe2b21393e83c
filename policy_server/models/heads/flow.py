"""``flow``: the baseline, pi0.5-style flow matching (docs/method.md section 3).

Loss ``L_flow = mean (v(a_t, t, c) - (eps - a))^2`` with ``a_t = t eps + (1 - t) a``
(averaged over elements); sampler: the Euler loop of :class:`FlowMatchingNet`.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from policy_server.models.config import ModelConfig
from policy_server.models.expert import ActionExpert
from policy_server.models.heads.base import FlowInputs, FlowMatchingNet, Terms
from vla_contracts.chunk_spec import ChunkSpec


class FlowNet(FlowMatchingNet):
    """Velocity head ``Linear(d_model, D)`` on the action expert's features (also the deployed
    Reg network)."""

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__(spec, cfg)
        self.expert = ActionExpert(spec.T, spec.D, cfg.d_model, cfg.heads, cfg.expert_layers,
                                   cfg.ff_mult, language=cfg.language_film)
        self.velocity_head = nn.Linear(cfg.d_model, spec.D)

    def velocity(self, a_t: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor):
        """Return (v (B, T, D), features h (B, T, d))."""
        h = self.expert(a_t, t, ctx)
        return self.velocity_head(h), h

    def flow_loss(self, batch: dict, flow_inputs: FlowInputs) -> tuple[torch.Tensor,
                                                                        torch.Tensor]:
        """``(L_flow, h)``: the flow-matching loss and the expert features it came from."""
        ctx = self.batch_context(batch)
        a = batch["actions"]
        eps, t, a_t = flow_inputs(a)
        v, h = self.velocity(a_t, t, ctx)
        return F.mse_loss(v, eps - a), h

    def compute_loss(self, batch: dict, flow_inputs: FlowInputs,
                     parts: nn.Module | None = None) -> tuple[torch.Tensor, Terms]:
        loss, _ = self.flow_loss(batch, flow_inputs)
        return loss, {"flow": loss}
