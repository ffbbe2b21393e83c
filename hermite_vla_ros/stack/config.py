"""Policy-node and run configuration (sections ``policy`` and ``run``)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class PolicyNodeConfig:
    """Placeholder: the stack issue fills in backend, checkpoint, url, max observation age, ..."""

    backend: Literal["local", "remote"] = "local"


@dataclass(frozen=True)
class RunConfig:
    """Placeholder: episodes, episode timeout, instruction, lock-step, ..."""

    episodes: int = 1
