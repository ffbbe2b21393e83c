"""Episode-runner configuration (section ``run``) of ``hermite-vla stack``."""
from __future__ import annotations

from dataclasses import dataclass

from vla_contracts.param_schema import check_params, param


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

    episodes: int = param(1, ge=1)
    episode_timeout_s: float = param(30.0, gt=0)
    instruction: str = ""
    ready_timeout_s: float = param(90.0, gt=0)
    settle_s: float = param(1.0, ge=0)
    shutdown_timeout_s: float = param(10.0, gt=0)
    stop_on_success: bool = True
    discovery_wait_s: float = param(1.0, ge=0)

    def __post_init__(self) -> None:
        check_params(self, "run")
