"""The fault-injecting policy of the fault-injection suite (test/fault_stack.py): a real
:class:`policy_server.policy.Policy` whose inference can be slowed down or whose actions can be
scaled (wild chunks). It is the fault, not a stand-in for one of our parts."""
from __future__ import annotations

import time
from typing import Any

import numpy as np


class FaultPolicy:
    """A real :class:`policy_server.policy.Policy` with injectable faults.

    Attributes:
        delay_s: extra seconds each ``infer`` sleeps before answering (slow inference).
        scale: factor on the actions the wrapped policy returned (1 = unchanged; a large
            value gives wild chunks, ``nan`` non-finite ones).
    """

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.delay_s = 0.0
        self.scale = 1.0
        self.calls = 0

    @property
    def metadata(self) -> dict[str, Any]:
        return self.inner.metadata

    def infer(self, observation: dict[str, Any]) -> dict[str, Any]:
        self.calls += 1
        if self.delay_s:
            time.sleep(self.delay_s)
        out = self.inner.infer(observation)
        if self.scale != 1.0:
            out = dict(out, actions=np.asarray(out["actions"], np.float32) * np.float32(self.scale))
        return out

    def reset(self) -> None:
        self.inner.reset()
