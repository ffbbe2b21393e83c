"""The one ``Policy`` interface shared by in-process inference, the websocket server and the
policy node (openpi-style).

Observation (a nested dict, the same in-process and on the wire)::

    {
        "images": {"scene": uint8[H, W, 3], "wrist": uint8[H, W, 3]},  # camera name -> RGB
        "state": float32[8 * n_arms],  # per arm: EE position xyz (m), EE quaternion xyzw,
                                       # gripper (0 open .. 1 closed), in ChunkSpec.arms order
        "prompt": str,                 # language instruction
    }

Result of ``infer``::

    {"actions": float32[T, D], "policy_timing": {"infer_ms": float, ...}}

``actions`` follows :mod:`vla_contracts.chunk_spec` (EE deltas per step + absolute gripper).
"""
from __future__ import annotations

from typing import Any, Protocol, runtime_checkable


Observation = dict[str, Any]


@runtime_checkable
class Policy(Protocol):
    """A chunked action policy."""

    @property
    def metadata(self) -> dict[str, Any]:
        """Static description: variant, T, D, channel names, dt, observation_spec, ..."""
        ...

    def infer(self, observation: Observation) -> dict[str, Any]:
        """Return ``{"actions": T x D array, "policy_timing": {...}}`` for one observation."""
        ...

    def reset(self) -> None:
        """Forget any per-episode state."""
        ...
