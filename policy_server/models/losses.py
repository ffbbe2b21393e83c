"""The training-time model: a head's network plus its training-only parts.

Each head owns its loss (``compute_loss`` in :mod:`policy_server.models.heads`); this module
supplies what the trainer needs around it: the flow noise and times (drawn from torch's
global generator, overridden by the data-parallel trainer to draw the global batch's), the
training parts (Reg's auxiliary head) and the float terms for logging. Losses are averaged
over elements (``mean``).
"""
from __future__ import annotations

import torch
from torch import nn

from policy_server.models.config import ModelConfig
from policy_server.models.heads.base import flow_inputs
from policy_server.models.nets import build_net
from vla_contracts.chunk_spec import ChunkSpec


class TrainingModel(nn.Module):
    """The inference network plus training-only parts.

    Attributes:
        net: what gets deployed (``checkpoint.save_checkpoint`` stores only this).
        aux: the head's training parts (``training_parts``; Reg's auxiliary head), or None;
            a training checkpoint stores them under ``aux.``.
    """

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.net = build_net(spec, cfg)
        self.aux = self.net.training_parts(spec, cfg)
        type(self.net).check_training(spec, cfg)

    def _flow_inputs(self, a: torch.Tensor):
        return flow_inputs(a, self.cfg.t_min)

    def loss(self, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:
        """Total loss and its named terms (floats) for one batch.

        ``batch``: ``images`` {cam: (B, 3, h, w)}, ``state`` (B, S), ``tokens`` (B, L),
        ``actions`` (B, T, D) normalised.
        """
        total, terms = self.net.compute_loss(batch, self._flow_inputs, self.aux)
        out = {k: float(v.detach()) for k, v in terms.items()}
        out["total"] = float(total.detach())
        return total, out
