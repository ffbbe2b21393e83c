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

Real-time chunking: the observation may carry the optional key ``"action_prefix"``
(:class:`vla_contracts.action_prefix.ActionPrefix` or its wire form: the committed steps of
the previous chunk on the new chunk's grid, in chunk units, plus how many are frozen); a
flow-based policy (``flow`` / ``reg`` / ``ch``) conditions its sampler on it, ``dh`` refuses
it. A policy advertises support with ``metadata["rtc"]["modes"]`` (non-empty); clients send
the key only to such policies, so policies and servers that do not know it never see it.
"""
from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from vla_contracts.action_prefix import ActionPrefix


Observation = dict[str, Any]


@runtime_checkable
class Policy(Protocol):
    """A chunked action policy."""

    @property
    def metadata(self) -> dict[str, Any]:
        """Static description: variant, T, D, channel names, dt, observation_spec, ..."""
        ...

    def infer(self, observation: Observation,
              prefix: ActionPrefix | None = None) -> dict[str, Any]:
        """Return ``{"actions": T x D array, "policy_timing": {...}}`` for one observation;
        ``prefix`` (optional, real-time chunking) is the committed prefix (equivalent to
        ``observation["action_prefix"]``)."""
        ...

    def reset(self) -> None:
        """Forget any per-episode state."""
        ...
