"""Observation assembly (pure core): freshness checks, state layout, thread-safe updates."""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.policy.observation import ObservationAssembler, StaleObservation
from vla_contracts.poses import Pose


def pose(x: float) -> Pose:
    return Pose(np.array([x, 0.1, 0.2]), np.array([0.0, 0.0, 0.0, 1.0]))


def filled(arms=("left", "right"), t=1.0) -> ObservationAssembler:
    a = ObservationAssembler(arms, ("scene", "wrist"), max_age_s=0.2)
    for cam in ("scene", "wrist"):
        a.update_image(cam, t, np.full((4, 5, 3), 7, np.uint8))
    for i, arm in enumerate(arms):
        a.update_pose(arm, t - 0.01 * i, pose(0.3 + i))
        a.update_gripper(arm, t, 0.25 * (i + 1))
    a.set_instruction("pick the cube")
    return a


def test_state_layout_and_stamp_follow_arm_order():
    obs = filled().assemble(now=1.05)
    s = obs.observation["state"]
    assert s.dtype == np.float32 and s.shape == (16,)
    np.testing.assert_allclose(s[:8], [0.3, 0.1, 0.2, 0, 0, 0, 1, 0.25], rtol=1e-6)
    np.testing.assert_allclose(s[8:], [1.3, 0.1, 0.2, 0, 0, 0, 1, 0.5], rtol=1e-6)
    assert obs.stamp == pytest.approx(0.99)  # oldest proprioception (right arm pose)
    assert obs.observation["prompt"] == "pick the cube"
    assert set(obs.observation["images"]) == {"scene", "wrist"}
    assert obs.ages["camera scene"] == pytest.approx(0.05)


def test_stale_and_missing_parts_are_named_and_counted():
    a = filled()
    with pytest.raises(StaleObservation) as err:
        a.assemble(now=1.5)
    msg = str(err.value)
    assert "camera scene: 0.500 s old (max_age_s=0.2)" in msg and "right ee_pose" in msg
    assert a.rejections["camera wrist"] == 1 and a.accepted == 0
    b = ObservationAssembler(("arm",), ("scene",), max_age_s=0.5)
    with pytest.raises(StaleObservation, match="instruction: nothing received"):
        b.assemble(now=0.0)
    assert set(b.rejections) == {"camera scene", "arm ee_pose", "arm gripper_state", "instruction"}


def test_bad_inputs_are_rejected_with_what_is_allowed():
    a = ObservationAssembler(("arm",), (), max_age_s=0.5)
    with pytest.raises(ValueError, match=r"configured arms: \['arm'\]"):
        a.update_pose("left", 0.0, pose(0))
    with pytest.raises(ValueError, match="uint8 HxWx3"):
        a.update_image("scene", 0.0, np.zeros((4, 4), np.float32))
    with pytest.raises(ValueError, match="max_age_s must be > 0"):
        ObservationAssembler(("arm",), (), max_age_s=0.0)


def test_default_instruction_and_clear():
    a = ObservationAssembler(("arm",), (), max_age_s=1.0, default_instruction="stack blocks")
    a.update_pose("arm", 0.0, pose(0))
    a.update_gripper("arm", 0.0, 1.0)
    assert a.assemble(0.5).observation["prompt"] == "stack blocks"
    a.clear()
    with pytest.raises(StaleObservation, match="arm ee_pose: nothing received"):
        a.assemble(0.5)
