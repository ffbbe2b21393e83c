"""vla_contracts: the one delta implementation and the observation state layout."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vla_contracts.chunk_spec import STATE_PER_ARM, ChunkSpec
from vla_contracts.deltas import (apply_delta, deltas_from_targets, integrate_chunk,
                                  integrate_deltas, rotation_delta_euler)
from vla_contracts.poses import Pose, observation_state


def _chunk(rng, T=12, n=2):
    return rng.normal(0, 0.01, (T, n, 3)), rng.normal(0, 0.05, (T, n, 3))


def test_integrate_chunk_composes_rotations_on_the_left():
    rng = np.random.default_rng(0)
    d_pos, d_eul = _chunk(rng)
    p0 = rng.normal(0, 0.3, (2, 3))
    q0 = Rotation.random(2, random_state=1).as_quat()
    pos, quat, _ = integrate_chunk(p0, q0, d_pos, d_eul)
    for a in range(2):
        r = Rotation.from_quat(q0[a])
        for i in range(d_pos.shape[0]):
            r = Rotation.from_euler("xyz", d_eul[i, a]) * r
        assert np.allclose(pos[-1, a], p0[a] + d_pos[:, a].sum(0), atol=1e-12)
        assert Rotation.from_quat(quat[-1, a]).approx_equal(r, atol=1e-10)


def test_deltas_round_trip_and_last_step_holds():
    rng = np.random.default_rng(2)
    n = 30
    pos = np.cumsum(rng.normal(0, 0.005, (n, 3)), axis=0)
    quat = (Rotation.from_rotvec(rng.normal(0, 0.02, (n, 3)))
            * Rotation.from_euler("xyz", [np.pi, 0, 0])).as_quat()
    a = deltas_from_targets(pos, quat, rng.uniform(0, 1, n))
    assert a.dtype == np.float32 and a.shape == (n, 7)
    assert np.all(a[-1, :6] == 0)
    p2, q2 = integrate_deltas(pos[0], quat[0], a[:-1])
    assert np.allclose(p2, pos, atol=1e-5)
    assert all(Rotation.from_quat(x).approx_equal(Rotation.from_quat(y), atol=1e-5)
               for x, y in zip(q2, quat))


def test_apply_delta_is_one_left_multiplied_step():
    rng = np.random.default_rng(3)
    pose = Pose(rng.normal(0, 0.3, 3), Rotation.random(random_state=4).as_quat())
    delta = np.r_[rng.normal(0, 0.01, 3), rng.normal(0, 0.05, 3), 0.7]
    nxt = apply_delta(delta, pose)
    # independent reference: scipy's left-multiplied composition
    ref = Rotation.from_euler("xyz", delta[3:6]) * Rotation.from_quat(pose.quat_xyzw)
    assert np.allclose(nxt.position, pose.position + delta[:3], atol=1e-15)
    assert Rotation.from_quat(nxt.quat_xyzw).approx_equal(ref, atol=1e-12)
    assert np.allclose(rotation_delta_euler(pose.quat_xyzw, nxt.quat_xyzw), delta[3:6], atol=1e-12)


def test_deltas_from_targets_names_bad_shapes():
    with pytest.raises(ValueError, match=r"need pos \(N, 3\), quat \(N, 4\), gripper \(N,\)"):
        deltas_from_targets(np.zeros((4, 3)), np.zeros((3, 4)), np.zeros(4))


def test_observation_state_layout():
    spec = ChunkSpec(arms=("left", "right"))
    poses = [Pose(np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, 0.0, 1.0])),
             Pose(np.array([4.0, 5.0, 6.0]), np.array([0.0, 1.0, 0.0, 0.0]))]
    s = observation_state(poses, [0.25, 1.0])
    assert s.dtype == np.float32 and s.shape == (spec.state_dim,) == (2 * STATE_PER_ARM,)
    assert s.tolist() == [1, 2, 3, 0, 0, 0, 1, 0.25, 4, 5, 6, 0, 1, 0, 0, 1.0]
    with pytest.raises(ValueError, match="one gripper value per pose"):
        observation_state(poses, [0.0])
