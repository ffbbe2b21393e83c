"""The inference network of a model configuration: :func:`build_net` looks ``model.variant``
up in the head registry (:mod:`policy_server.models.heads.registry`).

The heads themselves live in :mod:`policy_server.models.heads` (one module each, owning its
network, loss and sampler); their classes are re-exported here for the callers that name
them.
"""
from __future__ import annotations

from policy_server.models.config import ModelConfig
from policy_server.models.heads.base import FlowMatchingNet, PolicyNet, mlp
from policy_server.models.heads.ch import CHNet
from policy_server.models.heads.dh import (GRIPPER_CLOSED_ABOVE, GRIPPER_CLOSED_ABOVE_NORMALISED,
                                           DHNet, gripper_closed)
from policy_server.models.heads.flow import FlowNet
from policy_server.models.heads.reg import AuxHermiteHead, RegNet
from policy_server.models.heads.registry import head_class
from vla_contracts.chunk_spec import ChunkSpec

__all__ = ["build_net", "PolicyNet", "FlowMatchingNet", "FlowNet", "RegNet", "AuxHermiteHead",
           "CHNet", "DHNet", "mlp", "gripper_closed", "GRIPPER_CLOSED_ABOVE",
           "GRIPPER_CLOSED_ABOVE_NORMALISED"]


def build_net(spec: ChunkSpec, cfg: ModelConfig) -> PolicyNet:
    """The inference network of ``cfg.variant``, freshly initialised from torch's global RNG.

    Raises:
        ValueError: an unregistered variant (the registered ones are listed).
    """
    return head_class(cfg.variant)(spec, cfg)
