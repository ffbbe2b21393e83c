"""The committed prefix the policy node sends with each request (real-time chunking). Pure core.

The executor (:mod:`hermite_vla_ros.executor.core`) schedules step ``i`` of a chunk stamped
``s`` (its observation stamp) at ``s + (i + 1) dt`` and asks for the next chunk at
``t_start + W dt - (latency estimate + request_margin_s)``, so the new chunk takes over at
about ``request_stamp + latency + margin``; until then the previous chunk keeps running.

:class:`PrefixPlanner` keeps the last published chunk (and its observation stamp) and a
latency estimate of its own (request stamp -> chunk published, node clock; the executor's
estimator class and settings, :class:`~hermite_vla_ros.executor.latency.LatencyEstimator`).
For a request it returns the previous chunk's rows from the new chunk's step 0 on
(offset ``k = round((s_new - s_prev) / dt)``: the overlap, ``P = T - k`` rows, in chunk
units), with ``frozen_steps = ceil((request_stamp + latency + margin - s_new) / dt)``
(clipped to ``[0, P]``): the steps that will already have run when the new chunk can take
over. Nothing (``None``) with ``rtc: off``, before the first chunk of an episode, or when
the previous chunk does not reach the new one's first step.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from hermite_vla_ros.executor.latency import LatencyEstimator
from vla_contracts.action_prefix import ActionPrefix, check_head, supports_rtc
from vla_contracts.chunk_spec import ChunkSpec


class PrefixPlanner:
    """Builds the :class:`ActionPrefix` of each request (see the module docstring).

    Args:
        spec: chunk layout (T, D, dt).
        mode: ``off``, ``hard`` or ``guided``.
        max_guidance: guidance clip beta (guided).
        margin_s: the executor's ``request_margin_s`` (s).
        latency: estimator of request stamp -> chunk published (s).
    """

    def __init__(self, spec: ChunkSpec, mode: str, max_guidance: float, margin_s: float,
                 latency: LatencyEstimator) -> None:
        self.spec, self.mode, self.max_guidance = spec, mode, float(max_guidance)
        self.margin_s = float(margin_s)
        self.latency = latency
        self.sent = 0
        self.clear()

    def clear(self) -> None:
        """Forget the last chunk (a new episode: the executor starts from rest)."""
        self._last: np.ndarray | None = None
        self._last_stamp = 0.0

    def published(self, actions: np.ndarray, obs_stamp: float, request_stamp: float,
                  now: float) -> None:
        """A chunk for an observation stamped ``obs_stamp`` was published at ``now`` (s) in
        answer to a request stamped ``request_stamp`` (0 = unknown: no latency sample)."""
        self._last = np.asarray(actions, dtype=np.float32).copy()
        self._last_stamp = float(obs_stamp)
        if request_stamp > 0:
            self.latency.add(now - request_stamp)

    def lead_s(self) -> float:
        """Expected time from a request to the new chunk's takeover (s)."""
        return self.latency.estimate + self.margin_s

    def plan(self, obs_stamp: float, request_stamp: float) -> ActionPrefix | None:
        """The prefix for a request stamped ``request_stamp`` on an observation stamped
        ``obs_stamp`` (s, node clock), or None (see the module docstring)."""
        if self.mode == "off" or self._last is None:
            return None
        dt = self.spec.dt
        k = int(round((obs_stamp - self._last_stamp) / dt))
        if k < 0 or k >= self._last.shape[0]:
            return None
        overlap = self._last[k:]
        takeover = max(request_stamp, obs_stamp) + self.lead_s()
        frozen = math.ceil((takeover - obs_stamp) / dt - 1e-6)
        frozen = min(max(frozen, 0), overlap.shape[0])
        self.sent += 1
        return ActionPrefix(overlap, frozen, self.mode, self.max_guidance)


def make_planner(cfg: Any, metadata: Mapping[str, Any]) -> tuple[PrefixPlanner | None, str]:
    """The node's planner for ``cfg.policy.rtc`` (a StackConfig) and a note for the log:
    ``(None, "")`` when off; ``(None, warning)`` when the policy (an older server, an openpi
    server) does not advertise ``rtc`` in its metadata: no prefix is sent, as such a
    server would refuse or ignore the key.

    Raises:
        PrefixError: rtc is on and the policy's head is not among the heads its metadata
            lists as taking a prefix (``rtc.heads``; the message names them).
    """
    pc = cfg.policy
    if pc.rtc == "off":
        return None, ""
    variant = str(metadata.get("variant") or metadata.get("action_spec", {}).get("variant", ""))
    rtc = metadata.get("rtc")
    if variant and isinstance(rtc, Mapping) and "heads" in rtc:  # the server's own head list
        check_head(variant, pc.rtc, tuple(rtc["heads"]))
    if not supports_rtc(metadata):
        return None, (f"policy.rtc = {pc.rtc!r} ignored: the policy (variant {variant!r}) does "
                      "not advertise real-time chunking in its metadata ('rtc'), so no prefix "
                      "is sent")
    ex = cfg.executor
    latency = LatencyEstimator(ex.latency_initial_s, ex.latency_window, ex.latency_quantile,
                               ex.latency_warmup_samples)
    planner = PrefixPlanner(cfg.chunk, pc.rtc, pc.rtc_max_guidance, ex.request_margin_s, latency)
    return planner, f"real-time chunking: {pc.rtc} (max guidance {pc.rtc_max_guidance:g})"
