"""Model configuration (section ``model`` of config/*.yaml)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Variant = Literal["flow", "reg", "ch", "dh"]


@dataclass(frozen=True)
class ModelConfig:
    """Placeholder: the models issue fills in sizes, lambda, bins, basis, ..."""

    variant: Variant = "reg"
