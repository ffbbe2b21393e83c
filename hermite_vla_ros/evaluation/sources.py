"""What the sync protocol asks for chunks: a checkpoint's policy, or the scripted expert.

A :class:`ChunkSource` sees the paused scene (:class:`SceneView`: the simulator, the
commanded poses and grippers, the instruction) and returns one (T, D) chunk in ChunkSpec
conventions. :class:`PolicySource` builds the policy's observation from the simulator the way
the policy node does (camera frames under the policy's camera names, the measured state, in
the ``state`` observation mode the objects' poses (privileged simulator state,
:mod:`policy_server.data.objects`), the instruction); :class:`ExpertSource` is the
scripted expert planning from the simulator's true object poses (privileged state: a
reference of what the protocol scores as success, not a policy a real arm could run).
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hermite_vla_ros.demos.expert import ScriptedExpert
from hermite_vla_ros.demos.rollout import object_vector, state_vector
from policy_server.data.objects import TASK_OBJECTS
from policy_server.policy import Policy
from robot_drivers.mujoco_sim.driver import MujocoDriver
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose

__all__ = ["SceneView", "ChunkSource", "PolicySource", "ExpertSource", "OBSERVATION_KEYS"]

OBSERVATION_KEYS = ("images", "state", "objects", "prompt")  # what PolicySource can fill


@dataclass(frozen=True)
class SceneView:
    """The paused scene a chunk is asked for.

    Attributes:
        driver: the simulator (not stepped while the chunk is computed).
        commanded: per arm, the EE target commanded now (base frame).
        grippers: per arm, the gripper target commanded now (0 open .. 1 closed).
        prompt: the episode's instruction.
    """

    driver: MujocoDriver
    commanded: Mapping[str, Pose]
    grippers: Mapping[str, float]
    prompt: str


class ChunkSource(Protocol):
    """Gives the sync protocol its chunks."""

    spec: ChunkSpec
    needs_cameras: bool

    def reset(self) -> None:
        """New episode."""
        ...

    def chunk(self, scene: SceneView) -> tuple[np.ndarray, float]:
        """``(actions (T, D), inference ms)`` for the scene as it is now."""
        ...


class PolicySource:
    """A :class:`~policy_server.policy.Policy` fed observations built from the simulator.

    Args:
        policy: e.g. a ``LocalPolicy``; its ``metadata`` gives ``observation_spec``.
        spec: the chunk layout the stack runs it with (``chunk:`` of the platform config).
        camera_source: policy camera name -> simulator camera name (the policy node's
            ``policy.camera_map``).

    Raises:
        ValueError: the policy's observation has keys this protocol cannot fill (names them
            and the known ones).
    """

    def __init__(self, policy: Policy, spec: ChunkSpec,
                 camera_source: Callable[[str], str] = lambda n: n) -> None:
        meta = policy.metadata
        self.policy = policy
        self.obs_spec: dict[str, Any] = meta["observation_spec"]
        unknown = sorted(set(self.obs_spec) - set(OBSERVATION_KEYS))
        if unknown:
            raise ValueError(f"the policy's observation has keys {unknown} that the sync "
                             f"protocol cannot build; it fills {list(OBSERVATION_KEYS)}")
        names = tuple(self.obs_spec.get("objects", {}).get("names", TASK_OBJECTS))
        if names != TASK_OBJECTS:
            raise ValueError(f"the policy observes objects {list(names)}; the stand-in's task "
                             f"objects are {list(TASK_OBJECTS)}")
        self.spec = spec
        self.cameras = tuple(self.obs_spec.get("images", {}))
        self.needs_cameras = bool(self.cameras)
        self.camera_source = camera_source

    def reset(self) -> None:
        self.policy.reset()

    def observation(self, scene: SceneView) -> dict[str, Any]:
        """The policy observation of the scene now (fresh camera frames, measured state)."""
        obs: dict[str, Any] = {}
        if self.cameras:
            frames = scene.driver.read_cameras()
            missing = [c for c in self.cameras if self.camera_source(c) not in frames]
            if missing:
                raise ValueError(f"the policy needs cameras {missing} (simulator names "
                                 f"{[self.camera_source(c) for c in missing]}); the simulator "
                                 f"renders {sorted(frames)}")
            obs["images"] = {c: frames[self.camera_source(c)].rgb for c in self.cameras}
        if "state" in self.obs_spec:
            obs["state"] = state_vector(scene.driver.read_state(), self.spec.arms)
        if "objects" in self.obs_spec:
            obs["objects"] = object_vector(scene.driver, self.spec.arms[0])
        if "prompt" in self.obs_spec:
            obs["prompt"] = scene.prompt
        return obs

    def chunk(self, scene: SceneView) -> tuple[np.ndarray, float]:
        out = self.policy.infer(self.observation(scene))
        return np.asarray(out["actions"], dtype=np.float64), float(
            out.get("policy_timing", {}).get("infer_ms", float("nan")))


class ExpertSource:
    """The scripted expert as a chunk source (plans from the true object poses; holds still
    once its plan is handed out).

    Args:
        task: the task the expert does in every episode; "" = each episode's own task (the
            driver's ``task``).
    """

    needs_cameras = False

    def __init__(self, spec: ChunkSpec, task: str = "") -> None:
        self.spec = spec
        self.task = task
        self.expert: ScriptedExpert | None = None

    def reset(self) -> None:
        self.expert = None  # planned for the episode's task at its first chunk

    def chunk(self, scene: SceneView) -> tuple[np.ndarray, float]:
        spec, drv = self.spec, scene.driver
        if self.expert is None:
            self.expert = ScriptedExpert(spec, task=self.task or drv.task.name)
        if self.expert.done:  # hold: zero deltas, grippers kept
            hold = np.zeros((spec.T, spec.D))
            hold[:, list(spec.gripper_index)] = [scene.grippers[a] for a in spec.arms]
            return hold, 0.0
        world = drv.object_poses()
        objects = {a: {k: p.position - drv.base_position(a) for k, p in world.items()}
                   for a in spec.arms}
        return self.expert.chunk_arms(scene.commanded, objects, scene.grippers).astype(
            np.float64), 0.0
