"""The executor's plain-float seam and tick arithmetic (executor/path.py float methods,
executor/seam_error.py) gives the numpy formulations' results bit for bit: the reference
implementations below are the numpy code these replaced (so recorded bags keep replaying
exactly)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hermite_vla_ros.executor import blend as B
from hermite_vla_ros.executor.motion import MotionState
from hermite_vla_ros.executor.path import ChunkPath, FunctionPath, HoldPath, PoseSample
from hermite_vla_ros.executor.seams.landing import LandingPath
from hermite_vla_ros.executor import seam_error as SE
from vla_contracts import rotations as R


# ----------------------------------------------------------------- numpy reference code
def ref_chunk_sample(c: ChunkPath, t: float) -> PoseSample:
    u = (t - c.stamp) / c.dt
    j = int(min(max(math.floor(u), 0), c.T - 1))
    f = min(max(u - j, 0.0), 1.0)
    if c.tangents is not None and 0.0 < f < 1.0:
        f2, f3 = f * f, f * f * f
        pos = ((2 * f3 - 3 * f2 + 1) * c.positions[j] + (f3 - 2 * f2 + f) * c.tangents[j]
               + (-2 * f3 + 3 * f2) * c.positions[j + 1] + (f3 - f2) * c.tangents[j + 1])
    else:
        pos = c.positions[j] + f * (c.positions[j + 1] - c.positions[j])
    quat = R.quat_mul(R.quat_from_rotvec(f * c.step_rotvecs[j]), c.quats[j]) if f > 0 \
        else c.quats[j].copy()
    g = int(min(max(math.ceil(u - 1e-6) - 1, 0), c.T - 1))
    return PoseSample(pos, quat, c.grippers[g].copy())


def ref_chunk_velocity(c: ChunkPath, t: float) -> np.ndarray:
    u = (t - c.stamp) / c.dt
    if u < -1e-9 or u >= c.T - 1e-9:
        return np.zeros((c.positions.shape[1], 6))
    j = int(min(max(math.floor(u + 1e-9), 0), c.T - 1))
    lin = (c.positions[j + 1] - c.positions[j]) / c.dt
    return np.concatenate([lin, c.step_rotvecs[j] / c.dt], axis=-1)


class RefLanding:
    def __init__(self, sample, t_land: float, h: float) -> None:
        self.t_land = t_land
        s0, s1, s2 = (sample(t_land + k * h) for k in (0, 1, 2))
        self.pose = s0
        self.a = (s2.position - 2 * s1.position + s0.position) / (h * h)
        self.v = (s1.position - s0.position) / h - 0.5 * h * self.a
        self.w = R.rel_rotvec(s1.quat, s0.quat) / h

    def sample(self, t: float) -> PoseSample:
        d = t - self.t_land
        q = R.quat_mul(R.quat_from_rotvec(d * self.w), self.pose.quat) if d != 0.0 \
            else self.pose.quat.copy()
        return PoseSample(self.pose.position + d * self.v + (0.5 * d * d) * self.a, q,
                          self.pose.gripper.copy())

    def velocity(self, t: float) -> np.ndarray:
        return np.concatenate([self.v + (t - self.t_land) * self.a, self.w], axis=-1)


def ref_start_error(start: MotionState, sample, h: float, start_pose=None):
    def chart(p, q, q_ref):
        return np.concatenate([p, R.rel_rotvec(q, q_ref)], axis=-1).reshape(-1)
    p0, q0 = start_pose if start_pose is not None else (start.position, start.quat)
    s = [sample(start.t + k * h) for k in (-1, 0, 1, 2)]
    ref = s[1]
    e0 = chart(p0, q0, ref.quat) - chart(ref.position, ref.quat, ref.quat)
    v = [np.concatenate([(b.position - a.position) / h, R.rel_rotvec(b.quat, a.quat) / h], -1)
         for a, b in zip(s[:-1], s[1:])]
    v_back, v_fwd, a_fwd = v[0], v[1], (v[2] - v[1]) / h
    if start.continuous_f() is not None:
        v_cmd, a_cmd = (np.array(x).reshape(-1, 6) for x in start.continuous_f())
    else:
        p = start.steps[0]  # the command's velocity at start.t over its own last step
        v_cmd, a_cmd = start.velocity + 0.5 * p * start.acceleration, start.acceleration
    return (e0, (v_cmd - (v_fwd - 0.5 * h * a_fwd)).reshape(-1), (a_cmd - a_fwd).reshape(-1),
            (start.velocity - v_back).reshape(-1))


# ----------------------------------------------------------------------------- fixtures
def _chunk(rng, n: int, cubic: bool, scale: float = 1e-3) -> ChunkPath:
    T = int(rng.integers(2, 40))
    chunk = np.zeros((T, n, 7))
    chunk[..., :3] = rng.normal(0, scale, (T, n, 3))
    chunk[..., 3:6] = rng.normal(0, 3 * scale, (T, n, 3)) * rng.integers(0, 2, (T, n, 1))
    chunk[..., 6] = rng.uniform(-0.2, 1.2, (T, n))
    p = rng.normal(0, 0.3, (n, 3))
    q = R.quat_normalize(rng.normal(size=(n, 4)))
    c = ChunkPath.integrate(1, chunk.reshape(T, 7 * n), float(rng.uniform(0, 5)), 1 / 30, p, q,
                            cubic=cubic)
    # the step rotation vectors (computed in floats) are the shared function's
    assert np.array_equal(c.step_rotvecs,
                          R.quat_to_rotvec(R.euler_xyz_to_quat(chunk[..., 3:6])))
    return c


def _same(a: PoseSample, b: PoseSample) -> bool:
    return (np.array_equal(a.position, b.position) and np.array_equal(a.quat, b.quat)
            and np.array_equal(a.gripper, b.gripper))


def _start(rng, n: int, t: float, cont: bool) -> MotionState:
    p = float(rng.choice([1e-3, 1 / 30])) * float(rng.uniform(0.8, 1.2))  # a jittered step
    st = MotionState(t, rng.normal(0, 0.3, (n, 3)), R.quat_normalize(rng.normal(size=(n, 4))),
                     rng.normal(0, 0.05, (n, 6)), rng.normal(0, 0.5, (n, 6)),
                     np.zeros(n), steps=(p, p))
    if cont:
        st._cont_f = (rng.normal(0, 0.05, 6 * n).tolist(), rng.normal(0, 0.5, 6 * n).tolist())
        st.cont_source = object()
    return st


# -------------------------------------------------------------------------------- tests
@pytest.mark.parametrize("cubic", [True, False])
def test_chunk_and_landing_paths_bit_exact(cubic):
    rng = np.random.default_rng(1)
    for _ in range(60):
        n = int(rng.integers(1, 3))
        c = _chunk(rng, n, cubic)
        times = list(c.stamp + rng.uniform(-0.1, 1.2 * c.T * c.dt, 12))
        times += [c.stamp + k * c.dt for k in range(c.T + 2)]  # step times: f == 0
        for t in times:
            assert _same(c.sample(t), ref_chunk_sample(c, t))
            assert np.array_equal(c.velocity(t), ref_chunk_velocity(c, t))
        t_land, h = float(rng.choice(times)), float(rng.choice([1e-3, 4e-3, 1 / 30]))
        fast, ref = LandingPath(c, t_land, h), RefLanding(lambda t: ref_chunk_sample(c, t),
                                                         t_land, h)
        for t in times[:6] + [t_land]:
            assert _same(fast.sample(t), ref.sample(t))
            assert np.array_equal(fast.velocity(t), ref.velocity(t))
        # the batch and the memo give what single samples give
        for got, t in zip(c.samples_f(times[:5]), times[:5]):
            assert _same(PoseSample(np.array(got[0]), np.array(got[1]), c.gripper_at(got[2])),
                         ref_chunk_sample(c, t))


def test_start_error_and_add_error_bit_exact():
    rng = np.random.default_rng(2)
    for i in range(80):
        n = int(rng.integers(1, 3))
        c = _chunk(rng, n, cubic=bool(i % 2))
        h = float(rng.choice([1e-3, 1 / 30]))
        t = c.stamp + float(rng.uniform(0, c.T * c.dt))
        st = _start(rng, n, t, cont=bool(i % 3))
        pose = None if i % 4 else (rng.normal(0, 0.3, (n, 3)),
                                   R.quat_normalize(rng.normal(size=(n, 4))))
        lp = LandingPath(c, t + 0.2, h)
        ref_lp = RefLanding(lambda s: ref_chunk_sample(c, s), t + 0.2, h)
        fn = FunctionPath(c.sample)
        fn_rows = FunctionPath(c.sample, rows=lambda ts: [(p, q, (c, g))
                                                          for p, q, g in c.samples_f(ts)])
        for path, ref in ((c, lambda s: ref_chunk_sample(c, s)), (lp, ref_lp.sample),
                          (fn, lambda s: ref_chunk_sample(c, s)),
                          (fn_rows, lambda s: ref_chunk_sample(c, s))):
            got = SE.start_error(st, path, h, pose)
            want = ref_start_error(st, ref, h, pose)
            assert all(np.array_equal(np.array(a), b) for a, b in zip(got, want))
            e = rng.normal(0, 1e-2, 6 * n)
            p = ref(t)
            want_s = PoseSample(p.position + e.reshape(-1, 6)[:, :3],
                                R.from_rel_rotvec(e.reshape(-1, 6)[:, 3:], p.quat), p.gripper)
            assert _same(SE.add_error(path, t, e.tolist()), want_s)
        hold = HoldPath(PoseSample(st.position, st.quat, st.gripper))
        got = SE.start_error(st, hold, h)
        want = ref_start_error(st, hold.sample, h)
        assert all(np.array_equal(np.array(a), b) for a, b in zip(got, want))


def test_reused_planner_plans_what_a_fresh_ruckig_plans():
    """Seams share one Ruckig instance and input per thread: a plan does not depend on the
    plans before it (every field is set each time)."""
    import ruckig

    rng = np.random.default_rng(4)
    c = _chunk(rng, 1, cubic=True)
    vmax, amax, jmax = np.full(6, 1.0), np.full(6, 10.0), np.full(6, 500.0)
    starts = [_start(rng, 1, c.stamp + 0.3 + 0.01 * k, cont=bool(k % 2)) for k in range(6)]
    for st in starts:
        st.position = c.sample(st.t).position + rng.normal(0, 2e-3, (1, 3))
    first = {}
    for soft in ("min_acceleration", "min_jerk", False, "min_acceleration"):
        for k, st in enumerate(starts):
            b = B.RuckigBlend(st, c, 0.2, 1e-3, vmax, amax, jmax, soft=soft)
            key = (soft, k)
            traj = [b.traj.at_time(tau) for tau in np.linspace(0, b.duration, 7)]
            if key in first:
                assert first[key] == (b.duration, traj)
            first[key] = (b.duration, traj)
    # and a fresh Ruckig with the same input plans the same trajectory
    otg, inp = SE.planner(6)
    fresh = ruckig.Trajectory(6)
    ruckig.Ruckig(6).calculate(inp, fresh)
    mine = ruckig.Trajectory(6)
    otg.calculate(inp, mine)
    assert fresh.duration == mine.duration and fresh.at_time(0.05) == mine.at_time(0.05)
