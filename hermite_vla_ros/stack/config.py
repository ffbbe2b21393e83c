"""Episode-runner configuration (section ``run``) of ``hermite-vla stack``."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RunConfig:
    """How ``hermite-vla stack`` runs episodes.

    Attributes:
        episodes: episodes to run.
        episode_timeout_s: an episode ends as a failure after this much sim time (s).
        instruction: language instruction sent at the start of every episode; "" = the one
            the driver's ``/driver/reset_episode`` reply carries (the scene's task).
        ready_timeout_s: wall time (s) the nodes get to come up.
        settle_s: wall time (s) between "all nodes ready" and the first episode (DDS
            discovery between every publisher and the recorder).
        shutdown_timeout_s: wall time (s) a node gets to exit after SIGINT before SIGTERM,
            and again before SIGKILL.
        stop_on_success: end an episode as soon as the task reports success.
        discovery_wait_s: wall time (s) the launcher listens before starting nodes, to find
            another stack already running on the same ROS domain (then it refuses to start).
    """

    episodes: int = 1
    episode_timeout_s: float = 30.0
    instruction: str = ""
    ready_timeout_s: float = 90.0
    settle_s: float = 1.0
    shutdown_timeout_s: float = 10.0
    stop_on_success: bool = True
    discovery_wait_s: float = 1.0

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"run.episodes must be >= 1, got {self.episodes}")
        for name in ("episode_timeout_s", "ready_timeout_s", "shutdown_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"run.{name} must be > 0 s, got {getattr(self, name)}")
        if self.settle_s < 0 or self.discovery_wait_s < 0:
            raise ValueError(f"run.settle_s and run.discovery_wait_s must be >= 0 s, got "
                             f"{self.settle_s}, {self.discovery_wait_s}")
