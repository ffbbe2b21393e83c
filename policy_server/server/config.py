"""Policy server configuration (section ``server`` of config/*.yaml)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ServerConfig:
    """Placeholder: the policy_server issue fills in limits, batching, auth, ..."""

    host: str = "127.0.0.1"
    port: int = 8000
