"""Recorder configuration (section ``recorder``)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RecorderConfig:
    """Placeholder: the stack issue fills in topics, split size/time, flush policy, ..."""

    enabled: bool = True
