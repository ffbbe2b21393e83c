"""The final limiter's box braking in plain floats (executor/box_brake_f.py) and the limiter's
float path for limited commands (``limiter._limit_f``) give the numpy reference's results
bit for bit (signed zeros included): ``peak_np`` / ``largest_viable_np`` /
``limiter._guard_np``, on random states near the walls and on an executor run braking at a
wall with a jittered clock; each test also counts that every branch it covers was taken."""
from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np
import pytest

from hermite_vla_ros.executor import box_brake_f as B
from hermite_vla_ros.executor import limiter as L
from vla_contracts import rotations as R


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def same_arrays(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal shapes and bits (``-0.0`` differs from ``0.0``)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def limits(kind: str, n: int) -> L.Limits:
    v, a, j = {"franka": (1.0, 8.0, 3000.0), "slow": (0.5, 5.0, 500.0),
               "soft_jerk": (0.1, 20.0, 100.0)}[kind]  # soft_jerk: the viability bound binds
    return L.Limits(np.tile([v] * 3 + [2 * v] * 3, n), np.tile([a] * 3 + [2 * a] * 3, n),
                    np.tile([j] * 3 + [2 * j] * 3, n), np.array([0.2, -0.5, 0.0]),
                    np.array([0.8, 0.5, 0.7]))


def kin(lim: L.Limits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return lim.vmax * L.SHRINK, lim.amax * L.SHRINK, lim.jmax * L.SHRINK


STEPS = (1e-3, 4e-3, 1 / 30)


class Counter:
    """Wraps a module function and counts its calls by a key of (args, result)."""

    def __init__(self, monkeypatch, name: str, key) -> None:
        self.real, self.key, self.counts = getattr(B, name), key, {}
        monkeypatch.setattr(B, name, self)

    def __call__(self, *args):
        out = self.real(*args)
        k = self.key(args, out)
        self.counts[k] = self.counts.get(k, 0) + 1
        return out


def test_constants_are_the_numpy_grid():
    assert list(B.GRID_T) == np.linspace(0.0, 1.0, len(B.GRID_T)).tolist()
    assert (B.mx(-0.0, 0.0), B.mx(0.0, -0.0)) == (0.0, -0.0)
    assert [bits(B.mx(a, b)) for a, b in ((-0.0, 0.0), (0.0, -0.0))] == [
        bits(float(np.maximum(np.array([a]), np.array([b]))[0])) for a, b in ((-0.0, 0.0),
                                                                               (0.0, -0.0))]
    assert [bits(B.mn(a, b)) for a, b in ((-0.0, 0.0), (0.0, -0.0))] == [
        bits(float(np.minimum(np.array([a]), np.array([b]))[0])) for a, b in ((-0.0, 0.0),
                                                                               (0.0, -0.0))]


def test_reach_is_stopping_reach_bit_for_bit():
    rng = np.random.default_rng(1)
    for kind in ("franka", "slow", "soft_jerk"):
        lim = limits(kind, 2)
        coef = L._reach_coef(lim, 2)
        for _ in range(300):
            h = float(rng.uniform(2e-4, 0.05))
            speed = rng.normal(0, 1.0, 12) * 10.0 ** rng.uniform(-4, 0.5)
            ref = lim.stopping_reach(h, speed).tolist()
            for arm in range(2):
                for d in range(3):
                    i = 6 * arm + d
                    assert bits(B.reach_f(float(speed[i]), h, *coef[arm][d])) == bits(ref[i])


def _post_step_states(rng, lim: L.Limits, m: int, h: float):
    """``m`` states (x, v, a) after one step, viable or not, and walls near their peaks."""
    vmax, amax, jmax = (z[0] for z in kin(lim))
    v = rng.uniform(-1.1, 1.1, m) * vmax
    a = rng.uniform(-1.1, 1.1, m) * amax
    x = rng.uniform(0.3, 0.6, m)
    return x, v, a, (np.full(m, vmax), np.full(m, amax), np.full(m, jmax))


@pytest.mark.parametrize("kind", ["franka", "slow", "soft_jerk"])
def test_peak_and_verdict_match_numpy(kind, monkeypatch):
    rng = np.random.default_rng({"franka": 2, "slow": 3, "soft_jerk": 4}[kind])
    lim = limits(kind, 1)
    brackets = Counter(monkeypatch, "_const_bracket", lambda a, out: out is not None)
    verdicts = {True: 0, False: 0}
    for h in STEPS + (float(rng.uniform(2e-4, 0.05)),):
        x, v, a, lk = _post_step_states(rng, lim, 400, h)
        ref = B.peak_np(x, v, a, h, lk)
        k = B.Kin(h, lk[0][0], lk[1][0], lk[2][0])
        for i in range(x.size):
            xi, vi, ai, p = float(x[i]), float(v[i]), float(a[i]), float(ref[i])
            assert bits(B.peak_f(xi, vi, ai, k)) == bits(p)
            # walls at, just below and just above the peak (the bracket's ambiguous cases),
            # and some way off on both sides
            for wall in (p, math.nextafter(p, -1.0), math.nextafter(p, 2.0), p - 1e-12,
                         p + 1e-12, p - 1e-4, p + 1e-4):
                got = B.brake_ok(xi, vi, ai, k, wall)
                assert got == (p <= wall)
                verdicts[got] += 1
    assert verdicts[True] > 1000 and verdicts[False] > 1000
    if kind != "soft_jerk":  # there the viability bound binds: no closed form
        assert brackets.counts.get(True, 0) > 500


def test_bracket_falls_back_to_the_step_by_step_verdict(monkeypatch):
    """With a huge margin every closed-form bracket is ambiguous: the verdicts (now all from
    the step-by-step fallback) are still numpy's."""
    monkeypatch.setattr(B, "BRACKET_SCALE", 1e15)
    rng = np.random.default_rng(5)
    lim = limits("franka", 1)
    x, v, a, lk = _post_step_states(rng, lim, 300, 1e-3)
    ref = B.peak_np(x, v, a, 1e-3, lk)
    k = B.Kin(1e-3, lk[0][0], lk[1][0], lk[2][0])
    for i in range(x.size):
        for wall in (float(ref[i]), float(ref[i]) - 1e-9, float(ref[i]) + 1e-9):
            assert B.brake_ok(float(x[i]), float(v[i]), float(a[i]), k, wall) == (ref[i] <= wall)


def test_bracket_holds_the_simulated_peak():
    """The closed form's bounds contain the step-by-step peak of the constant phase."""
    rng = np.random.default_rng(6)
    checked = 0
    for _ in range(3000):
        h = float(rng.choice([2.5e-4, 1e-3, 4e-3, 1 / 30, rng.uniform(2e-4, 0.05)]))
        k = B.Kin(h, 1.0, float(rng.uniform(0.5, 20.0)), float(rng.uniform(50.0, 5000.0)))
        if not k.fast:
            continue
        x0, v0 = float(rng.uniform(-2.0, 2.0)), float(rng.uniform(1e-6, 1.0))
        br = B._const_bracket(x0, v0, x0, 0, k)
        peak = B._simulate(x0, v0, k.na, x0, 0, k, None)[0]
        if br is not None:
            assert br[0] <= peak <= br[1]
            assert br[1] - br[0] < 1e-9
            checked += 1
    assert checked > 2000


def _rows(rng, lim: L.Limits, m: int, h: float):
    """Rows (x, v, lo, hi, wall) as ``_brake_for_box`` hands them to the search: viable
    ``(v, a)``, the interval ``[lo, hi]`` and a wish inside it, a wall around the peaks of
    the strongest braking and of the wish."""
    vmax, amax, jmax = (z[:1].repeat(m) for z in kin(lim))
    v = rng.uniform(-1.0, 1.0, m) * vmax
    lo_v, hi_v = B.viability_bounds(v, h, vmax, jmax)
    a = np.clip(rng.uniform(-1.0, 1.0, m) * amax, lo_v, hi_v)
    lo = np.maximum(np.maximum(a - jmax * h, -amax), lo_v)
    hi = np.maximum(np.minimum(np.minimum(a + jmax * h, amax), hi_v), lo)
    wish = lo + (hi - lo) * rng.uniform(-0.2, 1.2, m)
    wish = np.minimum(np.maximum(wish, lo), hi)
    x = rng.uniform(0.3, 0.6, m)
    lk = (vmax, amax, jmax)
    p_lo, p_wish = (B.peak_np(x + h * (v + h * c), v + h * c, c, h, lk) for c in (lo, wish))
    wall = p_lo + (p_wish - p_lo) * rng.uniform(-0.1, 1.1, m)  # mostly between the two
    return x, v, lo, wish, wall, lk


@pytest.mark.parametrize("kind", ["franka", "slow", "soft_jerk"])
def test_largest_viable_matches_numpy_row_by_row(kind, monkeypatch):
    rng = np.random.default_rng({"franka": 7, "slow": 8, "soft_jerk": 9}[kind])
    lim = limits(kind, 1)
    paths = Counter(monkeypatch, "_last_good", lambda a, out: (a[2], out == len(a[0]) - 1))
    results = {"wish": 0, "lower": 0, "lo": 0}
    for h in STEPS + (float(rng.uniform(2e-4, 0.05)),):
        x, v, lo, wish, wall, lk = _rows(rng, lim, 250, h)
        ref = B.largest_viable_np(x, v, lo, wish, wall, h, lk)  # all rows at once
        for i in range(x.size):
            k = B.Kin(h, float(lk[0][i]), float(lk[1][i]), float(lk[2][i]))
            got = B.largest_viable_f(float(x[i]), float(v[i]), float(lo[i]), float(wish[i]),
                                     float(wall[i]), k)
            assert bits(got) == bits(float(ref[i])), (kind, h, i)
            results["wish" if got == wish[i] else "lo" if got == lo[i] else "lower"] += 1
    assert min(results.values()) > 20, results
    monotone = sum(c for (mono, top), c in paths.counts.items() if mono and not top)
    scanned = sum(c for (mono, top), c in paths.counts.items() if not mono and not top)
    if kind == "soft_jerk":  # the viability bound binds: no bisection
        assert scanned > 100 and monotone == 0, paths.counts
    else:
        assert monotone > 100, paths.counts


def _near_wall_states(rng, lim: L.Limits, n: int, h: float):
    """A last command near a box wall moving towards it, and a wish one step on."""
    lo_box, hi_box = lim.box_lo, lim.box_hi
    pos = rng.uniform(lo_box + 0.05, hi_box - 0.05, (n, 3))
    vel = rng.normal(0, 0.05, (n, 6))
    acc = rng.normal(0, 1.0, (n, 6))
    reach = lim.stopping_reach(h)[:3]
    for k in range(n):
        for d in rng.choice(3, size=int(rng.integers(1, 4)), replace=False):
            up = rng.random() < 0.5
            gap = reach[d] * rng.uniform(0.0, 1.0) ** 2
            pos[k, d] = hi_box[d] - gap if up else lo_box[d] + gap
            vel[k, d] = (1 if up else -1) * lim.vmax[d] * rng.uniform(0, 1.0)
    quat = R.quat_normalize(rng.normal(size=(n, 4)))
    sc = 10.0 ** rng.uniform(-3, 0)
    want_p = pos + h * vel[:, :3] + 0.5 * h * h * (acc[:, :3] + rng.normal(0, 30 * sc, (n, 3)))
    want_q = R.from_rel_rotvec(h * vel[:, 3:] + rng.normal(0, h * h * 10 * sc, (n, 3)), quat)
    return pos, quat, vel, acc, want_p, want_q


def _check_guard(args: tuple, seen: dict) -> None:
    ref = L._guard_np(*args)
    got = L.guard_f(*args)
    full = L.guard(*args)
    for out in (got[:5], full):
        assert all(same_arrays(a, b) for a, b in zip(out[:4], ref[:4]))
        assert dataclasses.asdict(out[4]) == dataclasses.asdict(ref[4])
    r = ref[4]
    seen["braked" if r.braked else "clamped" if r.clamped else "passed"] += 1
    seen["floats"] += got[5] is not None


def test_guard_near_walls_matches_numpy():
    rng = np.random.default_rng(10)
    seen = {"braked": 0, "clamped": 0, "passed": 0, "floats": 0}
    for i in range(1500):
        n = int(rng.integers(1, 3))
        lim = limits(("franka", "slow", "soft_jerk")[i % 3], n)
        h = float(rng.choice(STEPS)) * float(rng.uniform(0.5, 1.6))
        _check_guard(_near_wall_states(rng, lim, n, h) + (h, lim), seen)
    assert min(seen.values()) > 100, seen


def test_executor_braking_at_a_wall_matches_numpy(monkeypatch):
    """Every limiter call of a jittered 1 kHz run that brakes at the box walls: the float
    paths give the numpy results."""
    from hermite_vla_ros.config import load_config
    from hermite_vla_ros.executor.core import ChunkExecutor
    from hermite_vla_ros.executor.fake_clock import fake_clock
    from hermite_vla_ros.executor.synthetic import HOME, FlatPolicy, FlatSource
    from vla_contracts.poses import Pose

    calls = []
    real = L.guard_f

    def record(*args):
        calls.append(tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args[:8]))
        return real(*args)

    import hermite_vla_ros.executor.limit_stage as LS
    monkeypatch.setattr(LS, "guard_f", record)
    cfg = load_config("franka_sim")
    ec = dataclasses.replace(cfg.executor, control_rate_hz=1000.0, blend="centred")
    ex = ChunkExecutor(cfg.chunk, ec)
    home = Pose(np.array([0.45, 0.55, 0.05]), HOME.quat_xyzw)
    ex.reset({a: home for a in cfg.chunk.arms}, {a: 0.0 for a in cfg.chunk.arms}, 0.0)
    ex.start(0.0)
    rng = np.random.default_rng(11)
    src = FlatSource(FlatPolicy(radius_m=0.15, period_s=4.0, sigma_bias=1e-3), cfg.chunk,
                     0.05, None)
    for _ in fake_clock(ex, np.cumsum(1e-3 * rng.uniform(0.5, 1.6, 2500)), src):
        pass
    monkeypatch.undo()
    seen = {"braked": 0, "clamped": 0, "passed": 0, "floats": 0}
    for args in calls:
        _check_guard(args, seen)
    assert seen["braked"] > 300 and seen["passed"] > 300, seen
