"""The per-tick rotation rows (vla_contracts/rotations.py, ``*_f``) and chunk integration
give the shared implementations' results bit for bit (recorded bags replay exactly only
then)."""
from __future__ import annotations

import numpy as np

from vla_contracts import rotations as R
from vla_contracts.deltas import integrate_chunk


def _eq(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b)) if isinstance(a, tuple) \
        else np.array_equal(a, b)


def _rows(x: np.ndarray) -> list:
    return [tuple(r) for r in np.asarray(x, dtype=np.float64).tolist()]


def test_rotation_rows_bit_exact():
    rng = np.random.default_rng(7)
    for n in (1, 2, 3):
        for _ in range(600):
            a = R.quat_normalize(rng.normal(size=(n, 4)))
            b = R.quat_normalize(rng.normal(size=(n, 4)))
            r = rng.normal(0, 1.0, (n, 3)) * 10.0 ** rng.integers(-14, 1)
            tiny = R.quat_normalize(np.concatenate([r * 1e-9, np.ones((n, 1))], axis=1))
            assert _eq(R.quat_mul(a, b), np.array([R.qmul_f(x, y) for x, y in
                                                   zip(_rows(a), _rows(b))]))
            assert _eq(R.quat_to_rotvec(a), np.array(R.to_rotvecs_f(_rows(a))))
            assert _eq(R.quat_to_rotvec(tiny), np.array(R.to_rotvecs_f(_rows(tiny))))
            assert _eq(R.quat_from_rotvec(r), np.array(R.from_rotvecs_f(_rows(r))))
            assert _eq(R.rel_rotvec(a, b), np.array(R.rel_rotvecs_f(list(zip(_rows(a),
                                                                             _rows(b))))))
        for q in ([0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, -1.0], [0.0, 1.0, 0.0, 0.0]):
            qq = np.tile(q, (n, 1))
            assert _eq(R.quat_to_rotvec(qq), np.array(R.to_rotvecs_f(_rows(qq))))
        z = np.zeros((n, 3))
        assert _eq(R.quat_from_rotvec(z), np.array(R.from_rotvecs_f(_rows(z))))


def test_chunk_integration_bit_exact():
    """The one delta integrator (vla_contracts.deltas, on the executor's path) gives scipy's
    ``from_euler("xyz")`` and the step-by-step numpy composition bit for bit."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(8)
    for scale in (0.05, 3.5):
        e = rng.uniform(-scale, scale, (20000, 3))
        assert _eq(Rotation.from_euler("xyz", e).as_quat(), R.euler_xyz_to_quat(e))
    for n in (1, 2):
        for _ in range(100):
            p = rng.normal(size=(n, 3))
            q = R.quat_normalize(rng.normal(size=(n, 4)))
            d, rot = rng.normal(0, 0.01, (50, n, 3)), rng.normal(0, 0.05, (50, n, 3))
            step_q = Rotation.from_euler("xyz", rot.reshape(-1, 3)).as_quat().reshape(50, n, 4)
            quats = [q]
            for i in range(50):
                quats.append(R.quat_mul(step_q[i], quats[-1]))
            want = (p[None] + np.concatenate([np.zeros((1, n, 3)), np.cumsum(d, axis=0)]),
                    np.array(quats), step_q)
            got = integrate_chunk(p, q, d, rot)
            assert _eq(got[1:], want[1:])
            assert _eq(got[0][1:], p[None] + np.cumsum(d, axis=0)) and _eq(got[0][0], p)


def test_latency_quantile_is_numpys():
    from hermite_vla_ros.executor.latency import quantile

    rng = np.random.default_rng(9)
    for _ in range(3000):
        v = list(rng.uniform(0.0, 1.0, int(rng.integers(1, 30))))
        q = float(rng.choice([0.0, 0.5, 0.9, 1.0, rng.uniform()]))
        assert quantile(v, q) == float(np.quantile(np.array(v), q))
