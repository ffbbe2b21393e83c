"""policy_node configuration (section ``policy``)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class PolicyNodeConfig:
    """How ``policy_node`` gets its chunks.

    Attributes:
        backend: ``local`` (checkpoint loaded in-process) or ``remote`` (policy server URL).
        checkpoint: checkpoint path for ``local``; "" = an untrained checkpoint of the
            configured model created on the fly (said loudly in the log and diagnostics).
        url: policy server address for ``remote`` (``ws://host:port``); "" = the
            ``server.client.url`` of the same config (timeouts and retries come from there).
        device: torch device for ``local`` (``cpu``, ``cuda``, ``cuda:0``).
        cameras: camera names fed to the policy; empty = the policy's own list (metadata
            ``cameras``), else every camera the driver is configured with.
        camera_map: ``policy_name=driver_name`` entries feeding a driver camera to the
            policy under another name (e.g. ``wrist=left_wrist`` on the dual-arm stand-in,
            whose wrist cameras are ``<arm>_wrist``); unmapped cameras keep their name.
        max_obs_age_s: an observation part older than this (s, node clock) is rejected.
        default_instruction: prompt until one arrives on ``/instruction`` ("" = wait).
        seed: seed of the untrained checkpoint and of the sampler noise.
        torch_threads: torch intra-op CPU threads for ``local`` (0 = torch's default, one per
            core). 1 is the default: next to the driver, executor and recorder on the same
            CPU, more threads oversubscribe the cores (measured: 2 threads 589 ms vs 1 thread
            120 ms per bimanual chunk on a loaded 2-core machine).
    """

    backend: Literal["local", "remote"] = "local"
    checkpoint: str = ""
    url: str = ""
    device: str = "cpu"
    cameras: tuple[str, ...] = ()
    camera_map: tuple[str, ...] = ()
    max_obs_age_s: float = 0.5
    default_instruction: str = ""
    seed: int = 0
    torch_threads: int = 1

    def __post_init__(self) -> None:
        if self.torch_threads < 0:
            raise ValueError(f"policy.torch_threads must be >= 0 (0 = torch default), got {self.torch_threads}")
        if not self.max_obs_age_s > 0:
            raise ValueError(f"policy.max_obs_age_s must be > 0 s, got {self.max_obs_age_s}")
        for entry in self.camera_map:
            if entry.count("=") != 1 or not all(entry.split("=")):
                raise ValueError(f"policy.camera_map entry {entry!r} must look like "
                                 "'policy_name=driver_name'")
        if self.url and not self.url.startswith(("ws://", "wss://")):
            raise ValueError(f"policy.url must start with ws:// or wss://, got {self.url!r}")

    def camera_source(self, name: str) -> str:
        """Driver camera feeding the policy camera ``name``."""
        return dict(e.split("=") for e in self.camera_map).get(name, name)
