"""The limits on a real arm's clock: jittered ticks at the chunk rate and at 1 kHz, a tick late
by 0.3 s while a chunk runs, and what the check itself measures (test/motion_checks.py:
divided differences on the stamps; a late tick starts a new segment from rest).

The scenario is the one that broke the limits before: with config/franka_sim.yaml's limits,
two chunks at the 2 cm step limit that reverse, far from the workspace box."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import ruckig

from hermite_vla_ros.config import load_config
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.executor.stops import MoveTrajectory
from motion_checks import Limits, arrays_from_commands, check_commands
from vla_contracts.poses import Pose

CFG = load_config("config/franka_sim.yaml")
START = Pose(np.array([0.4, -0.2, 0.4]), np.array([0.0, 0.0, 0.0, 1.0]))  # far from the box


def _executor(**changes) -> ChunkExecutor:
    ex = ChunkExecutor(CFG.chunk, dataclasses.replace(CFG.executor, **changes))
    ex.reset({"arm": START}, {"arm": 0.0}, 0.0)
    ex.start(0.0)
    return ex


def _reversing(sign: float) -> np.ndarray:
    c = np.zeros((CFG.chunk.T, 7))
    c[:, 0:2] = sign * 0.9999 * CFG.executor.max_step_translation_m / np.sqrt(2)  # x and y
    c[:, 4] = sign * 0.05  # and a turn about y
    return c


def _run(ex: ChunkExecutor, steps, until_s: float = 1.5) -> tuple[list, list[float]]:
    """Tick ``ex`` at the given steps (s) from 0, the two reversing chunks arriving when the
    first and (0.9 W steps later) the second are due; returns (commands, stamps)."""
    cmds, stamps, t, sent = [], [], 0.0, 0
    W_s = CFG.chunk.W * CFG.chunk.dt
    for h in steps:
        t += h
        if t > until_s:
            break
        if sent == 0 and t > 0.05 or sent == 1 and t > 0.05 + 0.9 * W_s:
            assert ex.submit(_reversing(1.0 if sent == 0 else -1.0), t - 0.02, t).accepted
            sent += 1
        cmds.append(ex.tick(t))
        stamps.append(t)
    return cmds, stamps


def _violations(ex: ChunkExecutor, cmds: list, stamps: list[float]) -> list:
    """The check on the stamps the node publishes, from rest at the reset pose."""
    _, p, q, g = arrays_from_commands(cmds, ["arm"])
    t = np.concatenate([[0.0], stamps])
    p = np.concatenate([[[START.position]], p])
    q = np.concatenate([[[START.quat_xyzw]], q])
    return check_commands(t, p, q, Limits.from_config(ex.cfg), arms=["arm"], from_rest=True,
                          period=ex.control_period, late_tick_factor=ex.cfg.late_tick_factor)


def _jittered(period: float, share: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    while True:
        yield period * (1.0 + rng.uniform(-share, share))


@pytest.mark.parametrize("blend", ["centred", "ruckig", "none"])
@pytest.mark.parametrize("rate_hz,share", [(0.0, 0.05), (0.0, 0.2), (1000.0, 0.01),
                                           (1000.0, 0.05), (1000.0, 0.2)])
def test_jittered_ticks_keep_the_limits(blend, rate_hz, share):
    """Before: +-5 % at 30 Hz gave 1.08x the acceleration limit, +-1 % (10 us) at 1 kHz 1.7x
    the jerk limit and +-5 % 4.6x."""
    ex = _executor(blend=blend, control_rate_hz=rate_hz)
    cmds, stamps = _run(ex, _jittered(ex.control_period, share))
    assert ex.stats.seams >= 2 and ex.stats.limit_hits["workspace_brake"] == 0  # far from it
    bad = _violations(ex, cmds, stamps)
    assert not bad, "; ".join(str(v) for v in bad[:5])


@pytest.mark.parametrize("blend", ["centred", "ruckig"])
def test_a_late_tick_resends_the_held_command_and_resumes_from_rest(blend):
    """One tick 0.3 s late (under ``max_tick_gap_s``) while a chunk runs at the chunk rate.
    Before: the command jumped 90 mm in that tick, catching up nine steps."""
    ex = _executor(blend=blend)
    P = ex.control_period

    def steps():
        t = 0.0
        while True:
            h = 0.3 if 1.0 <= t < 1.0 + P else P
            t += h
            yield h

    cmds, stamps = _run(ex, steps())
    k = next(i for i in range(1, len(stamps)) if stamps[i] - stamps[i - 1] > 0.25)
    x = [c.targets["arm"].pose.position[0] for c in cmds]
    assert x[k] == x[k - 1] and cmds[k].state == "running"  # the held command, sent again
    assert ex.stats.late_ticks == 1 and ex.stats.last_late_tick_s == pytest.approx(0.3)
    assert ex.diagnostics()["late_ticks"] == "1"
    level, message = ex.health()
    assert level == "warn" and "late_ticks=1" in message and "resumed from rest" in message
    assert max(abs(b - a) for a, b in zip(x, x[1:])) <= CFG.executor.max_velocity[0] * P * 1.001
    assert not _violations(ex, cmds, stamps)
    assert ex.stats.chunks_accepted == 2 and ex.stats.seams == 2  # the second chunk still ran


def test_after_a_late_tick_requests_and_chunks_go_on():
    """The schedule recovers: chunks requested after the gap are accepted and executed, and
    the latency estimate does not keep the gap."""
    ex = _executor(blend="centred")
    P, t, lat, outstanding = ex.control_period, 0.0, 0.1, None
    seqs = []
    for k in range(400):
        t += 0.3 if k == 150 else P
        if outstanding is not None and t >= outstanding + lat:
            assert ex.submit(_reversing(0.1), outstanding, t).accepted
            outstanding = None
        cmd = ex.tick(t)
        if cmd.request_chunk:
            outstanding = t
        seqs.append(cmd.chunk_seq)
    assert ex.stats.late_ticks == 1
    assert len(set(seqs[160:])) >= 4 and ex.state == "running"  # chunks kept coming and ran
    assert ex.latency.estimate == pytest.approx(lat, abs=2 * P)


def test_a_late_tick_ends_a_stop_and_replans_a_move():
    ex = _executor(blend="ruckig")
    P = ex.control_period
    t = 0.0
    for _ in range(3):
        t += P
        ex.tick(t)
    assert ex.submit(_reversing(1.0), t, t).accepted
    for _ in range(10):
        t += P
        ex.tick(t)
    ex.stop(t)
    t += P
    assert ex.tick(t).state == "stopping"
    t += 0.2  # late: the driver held the command, the arm is at rest
    cmd = ex.tick(t)
    assert cmd.state == "holding" and ex.stats.late_ticks == 1
    target = Pose(np.array([0.55, 0.05, 0.42]), START.quat_xyzw)
    ex.move_to({"arm": target}, {"arm": 0.0}, t)
    for _ in range(5):
        t += P
        assert ex.tick(t).state == "moving"
    t += 0.2
    ex.tick(t)
    assert ex.stats.late_ticks == 2 and isinstance(ex._transition, (type(None), MoveTrajectory))
    for _ in range(200):
        t += P
        cmd = ex.tick(t)
    assert cmd.state == "holding"
    np.testing.assert_allclose(cmd.targets["arm"].pose.position, target.position, atol=1e-9)


def test_a_gap_under_the_factor_is_not_late():
    """A step of 1.9 periods is in-segment: the command moves on (within the limits)."""
    ex = _executor(blend="none")
    P = ex.control_period

    def steps():
        t = 0.0
        while True:
            h = 1.9 * P if 1.0 <= t < 1.0 + P else P
            t += h
            yield h

    cmds, stamps = _run(ex, steps())
    k = next(i for i in range(1, len(stamps)) if stamps[i] - stamps[i - 1] > 1.5 * P)
    assert cmds[k].targets["arm"].pose.position[0] != cmds[k - 1].targets["arm"].pose.position[0]
    assert ex.stats.late_ticks == 0 and not _violations(ex, cmds, stamps)


# ---------------------------------------------------------------------- the check itself
def _limited_trajectory() -> ruckig.Trajectory:
    """A trajectory at the franka_sim translation limits, planned in continuous time."""
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [0.3], [0.0], [0.0]
    inp.max_velocity = [CFG.executor.max_velocity[0]]
    inp.max_acceleration = [CFG.executor.max_acceleration[0]]
    inp.max_jerk = [CFG.executor.max_jerk[0]]
    traj = ruckig.Trajectory(1)
    ruckig.Ruckig(1).calculate(inp, traj)
    return traj


def _sampled(traj: ruckig.Trajectory, period: float, share: float, seed: int):
    rng = np.random.default_rng(seed)
    t = np.cumsum(period * (1.0 + rng.uniform(-share, share, int(traj.duration / period) + 50)))
    t = np.concatenate([[0.0], t[t < traj.duration + 0.05]])
    x = np.array([traj.at_time(min(float(s), traj.duration))[0][0] for s in t])
    p = np.zeros((len(t), 1, 3))
    p[:, 0, 0] = 0.5 + x
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1, 1))
    return t, p, q


def test_divided_differences_keep_any_sampling_of_a_limited_trajectory():
    """The check as the arm sees it: a trajectory within the limits in continuous time, sampled
    on jittered ticks at 1 kHz, passes; the last-interval form ``(v_k - v_{k-1}) / h_k`` that
    the check used before reads it over the acceleration limit (up to 1.25x)."""
    traj = _limited_trajectory()
    lim = Limits.from_config(CFG.executor)
    worst_old = 0.0
    for seed in range(5):
        t, p, q = _sampled(traj, 1e-3, 0.2, seed)
        assert not check_commands(t, p, q, lim, from_rest=True)
        v = np.diff(p[:, 0, 0]) / np.diff(t)
        a_old = np.diff(v) / np.diff(t)[1:]
        worst_old = max(worst_old, np.abs(a_old).max() / lim.acceleration[0])
    assert worst_old > 1.05


def test_the_check_flags_a_moved_late_tick_and_restarts_from_rest():
    lim = Limits.from_config(CFG.executor)
    P = 1 / 30
    t = np.array([0.0, P, 2 * P, 2 * P + 0.3, 3 * P + 0.3, 4 * P + 0.3])
    p = np.tile([0.5, 0.0, 0.4], (6, 1, 1))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (6, 1, 1))
    p[1:, 0, 0] += np.array([0.001, 0.002, 0.002, 0.003, 0.004])  # held at the late tick
    kw = dict(period=P, late_tick_factor=2.0)
    assert not check_commands(t, p, q, lim, **kw)
    moved = p.copy()
    moved[3:, 0, 0] += 0.005  # the late tick moved by 5 mm: a step the arm would see
    assert [v.quantity for v in check_commands(t, moved, q, lim, **kw)] == ["resume"]
    fast = p.copy()
    fast[4:, 0, 0] += [0.01, 0.02]  # 0.3 m/s from rest in one tick after the gap: 9 m/s^2
    found = {v.quantity for v in check_commands(t, fast, q, lim, **kw)}
    assert "acceleration" in found
    assert not check_commands(t, fast, q, lim)  # across the gap, as one segment, it reads fine
