"""Executor configuration (section ``executor`` of config/*.yaml)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

BlendStrategy = Literal["none", "ruckig", "hermite", "crossfade", "ensemble"]


@dataclass(frozen=True)
class ExecutorConfig:
    """Placeholder: the executor issue fills in every parameter with documented defaults."""

    blend: BlendStrategy = "ruckig"
