"""Time-synchronised observation assembly for the policy node. Pure core: no rclpy.

The node feeds the latest camera frames, EE poses, gripper states, scene object poses (for a
``state``-mode policy: privileged simulator state, ``/sim/objects/<name>/pose``) and the
instruction in;
:meth:`ObservationAssembler.assemble` returns the :mod:`policy_server.policy` observation
dict, or raises :class:`StaleObservation` naming every part that is missing or older than
``max_age_s`` (the node reports it on ``/diagnostics`` and does not infer). Times are seconds
on the node's clock (sim time under ``use_sim_time``).
"""
from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass

import numpy as np

from policy_server.data.objects import object_state
from policy_server.policy import Observation
from vla_contracts.poses import Pose, observation_state


class StaleObservation(ValueError):
    """Some part of the observation is missing or too old; ``problems`` lists each part."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("observation rejected: " + "; ".join(problems))
        self.problems = problems


@dataclass(frozen=True)
class AssembledObservation:
    """An observation plus its stamp (s): the oldest proprioception stamp it holds, i.e. the
    state the chunk is conditioned on; ``ages`` (s) per part at assembly time."""

    observation: Observation
    stamp: float
    ages: dict[str, float]


class ObservationAssembler:
    """Keep the latest of every observation part; assemble them on request.

    Args:
        arms: arm prefixes in chunk order (state vector order).
        cameras: camera names the policy needs (each must be present and fresh).
        max_age_s: a part older than this (s, relative to ``now``) rejects the observation.
        default_instruction: prompt used until an instruction arrives ("" = wait for one).
        objects: scene objects whose poses the policy needs (``state`` mode; each must be
            present and fresh; packed in this order as the observation's ``objects``).

    Thread-safe: updates come from ROS callbacks, assembly from the inference thread.
    """

    def __init__(self, arms: tuple[str, ...], cameras: tuple[str, ...], max_age_s: float,
                 default_instruction: str = "", objects: tuple[str, ...] = ()) -> None:
        if not arms:
            raise ValueError("ObservationAssembler needs at least one arm prefix")
        if not max_age_s > 0:
            raise ValueError(f"max_age_s must be > 0 s, got {max_age_s}")
        self.arms = tuple(arms)
        self.cameras = tuple(cameras)
        self.objects = tuple(objects)
        self.max_age_s = float(max_age_s)
        self._lock = threading.Lock()
        self._images: dict[str, tuple[float, np.ndarray]] = {}
        self._poses: dict[str, tuple[float, Pose]] = {}
        self._grippers: dict[str, tuple[float, float]] = {}
        self._objects: dict[str, tuple[float, Pose]] = {}
        self._instruction = default_instruction
        self.rejections: Counter[str] = Counter()  # part -> times it rejected an observation
        self.accepted = 0

    # -- updates ----------------------------------------------------------------------------
    def update_image(self, name: str, stamp: float, rgb: np.ndarray) -> None:
        """Latest frame of one camera: uint8 (H, W, 3)."""
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"camera {name!r}: expected uint8 HxWx3 RGB, got {rgb.dtype} {rgb.shape}")
        with self._lock:
            self._images[name] = (float(stamp), rgb)

    def update_pose(self, arm: str, stamp: float, pose: Pose) -> None:
        """Latest measured EE pose of one arm."""
        self._check_arm(arm)
        with self._lock:
            self._poses[arm] = (float(stamp), pose)

    def update_gripper(self, arm: str, stamp: float, value: float) -> None:
        """Latest measured gripper of one arm (0 open .. 1 closed); ``stamp`` is the receive
        time for untimestamped Float64 messages."""
        self._check_arm(arm)
        with self._lock:
            self._grippers[arm] = (float(stamp), float(value))

    def update_object(self, name: str, stamp: float, pose: Pose) -> None:
        """Latest pose of one scene object (first arm's base frame)."""
        if name not in self.objects:
            raise ValueError(f"unknown object {name!r}; configured objects: {list(self.objects)}")
        with self._lock:
            self._objects[name] = (float(stamp), pose)

    def set_instruction(self, text: str) -> None:
        """Language instruction for the following observations."""
        with self._lock:
            self._instruction = str(text)

    @property
    def instruction(self) -> str:
        return self._instruction

    def clear(self) -> None:
        """Forget every part except the instruction (new episode)."""
        with self._lock:
            self._images.clear()
            self._poses.clear()
            self._grippers.clear()
            self._objects.clear()

    # -- assembly ---------------------------------------------------------------------------
    def assemble(self, now: float) -> AssembledObservation:
        """Build the observation dict from parts no older than ``max_age_s`` at ``now`` (s).

        Raises:
            StaleObservation: lists each missing part and each part that is too old (with its
                age and the limit); the rejection is counted per part in ``rejections``.
        """
        with self._lock:
            images = dict(self._images)
            poses = dict(self._poses)
            grippers = dict(self._grippers)
            objects = dict(self._objects)
            prompt = self._instruction
        problems: list[str] = []
        ages: dict[str, float] = {}

        def check(part: str, entry: tuple | None) -> None:
            if entry is None:
                problems.append(f"{part}: nothing received yet")
                self.rejections[part] += 1
                return
            age = now - entry[0]
            ages[part] = age
            if age > self.max_age_s:
                problems.append(f"{part}: {age:.3f} s old (max_age_s={self.max_age_s:g})")
                self.rejections[part] += 1

        for cam in self.cameras:
            check(f"camera {cam}", images.get(cam))
        for arm in self.arms:
            check(f"{arm} ee_pose", poses.get(arm))
            check(f"{arm} gripper_state", grippers.get(arm))
        for name in self.objects:
            check(f"object {name} pose", objects.get(name))
        if not prompt:
            problems.append("instruction: nothing received on /instruction yet")
            self.rejections["instruction"] += 1
        if problems:
            raise StaleObservation(problems)
        state = observation_state([poses[a][1] for a in self.arms],
                                  [grippers[a][1] for a in self.arms])
        stamp = min(poses[arm][0] for arm in self.arms)
        self.accepted += 1
        obs: Observation = {"state": state, "prompt": prompt}
        if self.cameras or not self.objects:
            obs["images"] = {c: images[c][1] for c in self.cameras}
        if self.objects:  # a state-mode observation: no images key unless it has cameras
            obs["objects"] = object_state({k: v[1] for k, v in objects.items()}, self.objects)
        return AssembledObservation(obs, stamp, ages)

    def _check_arm(self, arm: str) -> None:
        if arm not in self.arms:
            raise ValueError(f"unknown arm {arm!r}; configured arms: {list(self.arms)}")
