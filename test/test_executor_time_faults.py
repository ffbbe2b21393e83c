"""Executor core: clock jumps, stops from over-limit states, planned moves.

Each of these fails on the executor before the final limiter / motion clock: a backward tick
froze the command, a forward one stepped it; ``note_clock_jump`` and ``move_to`` did not
exist; a stop from an acceleration over the stop limit kept that acceleration.
"""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.bench.synthetic import HOME
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose
from motion_checks import Limits, check_tick_commands

SPEC = ChunkSpec(T=10, W=5, K=2, rate_hz=30.0)
DT = SPEC.dt


def _running(blend: str = "ruckig", **kw) -> ChunkExecutor:
    ex = ChunkExecutor(SPEC, ExecutorConfig(blend=blend, **kw))
    ex.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
    ex.start(0.0)
    return ex


def _moving_chunk(vx: float = 0.015) -> np.ndarray:
    c = np.zeros((SPEC.T, 7))
    c[:, 0] = vx
    return c


def _limits_ok(ex: ChunkExecutor, cmds) -> list:
    """Violations of the executor's limits over ``cmds`` (the first one at rest)."""
    return check_tick_commands(cmds, ex.arms, Limits.from_config(ex.cfg))


@pytest.mark.parametrize("jump_s", [-5.0, -0.05, 3.0, 10.0])
def test_a_clock_jump_in_the_tick_never_steps_the_command(jump_s):
    ex = _running()
    cmds = [ex.tick(DT)]
    now = DT
    for k in range(40):
        if k % 5 == 0:
            assert ex.submit(_moving_chunk(), now, now).accepted
        now += DT + (jump_s if k == 12 else 0.0)
        cmds.append(ex.tick(now))
    assert ex.stats.clock_jumps == 1 and ex.stats.last_clock_jump_s == pytest.approx(jump_s + DT)
    assert not _limits_ok(ex, cmds)
    steps = np.diff([c.targets["arm"].pose.position[0] for c in cmds])
    assert np.abs(steps).max() <= ex.cfg.max_velocity[0] * DT * (1 + 1e-6)
    assert cmds[20].state == "running" and steps[13] > 0  # the motion went on at once
    assert np.allclose(np.diff([c.motion_time for c in cmds]), DT)


def test_a_clock_jump_between_ticks_is_absorbed_and_fresh_chunks_fit():
    ex = _running()
    cmds, now = [ex.tick(DT)], DT
    for k in range(30):
        if k == 10:  # the clock callback reports the jump before the next tick
            ex.note_clock_jump(-5.0)
            now -= 5.0
        if k % 5 == 0:
            res = ex.submit(_moving_chunk(), now, now)
            assert res.accepted, res
        now += DT
        cmds.append(ex.tick(now))
    assert ex.stats.clock_jumps == 1 and ex.stats.rejections["future_stamp"] == 0
    assert not _limits_ok(ex, cmds) and cmds[-1].state == "running"


@pytest.mark.parametrize("jump_s", [5.0, -2.0])
def test_a_chunk_stamped_on_a_jumped_clock_before_the_tick_sees_the_jump(jump_s):
    """No clock callback: the first sign of the jump is a chunk submitted at the jumped time
    (stamped on that clock). It is mapped on the new clock, so it runs at once; it used to be
    mapped with the old offset, 5 s in the future: the executor waited for it with the arm
    still (found by the clock-fault property test)."""
    ex = _running()
    cmds, now = [ex.tick(DT)], DT
    for k in range(40):
        if k == 10:
            now += jump_s
        if k % 5 == 0:
            res = ex.submit(_moving_chunk(), now, now)
            assert res.accepted, res
        now += DT
        cmds.append(ex.tick(now))
    assert ex.stats.clock_jumps == 1 and ex.stats.last_clock_jump_s == pytest.approx(jump_s)
    assert not _limits_ok(ex, cmds)
    xs = np.array([c.targets["arm"].pose.position[0] for c in cmds])
    assert np.diff(xs)[11:14].min() > 0  # the motion went on at once, on the new chunk
    assert np.allclose(np.diff([c.motion_time for c in cmds]), DT)


@pytest.mark.parametrize("back_and_forth", [False, True])
def test_a_tick_at_the_clock_jump_target_is_a_new_tick(back_and_forth):
    """The stack's pattern: the jump callback reports the node clock's jump, and the next
    tick comes exactly at the jumped-to time (e.g. an injected /clock 5 s back, then the
    driver's next /clock, one period after its last: reported as a +5 s + DT jump). That tick
    is a new one: motion advances one period and the command keeps its velocity (it was
    taken for a repeated tick and the command froze for a tick: a velocity dip the arm
    followed, ~30x the speed in m/s^2)."""
    ex = _running()
    cmds, now = [ex.tick(DT)], DT
    for k in range(30):
        if k % 5 == 0:
            assert ex.submit(_moving_chunk(), now, now).accepted
        if k == 12:
            if back_and_forth:
                ex.note_clock_jump(-5.0)
                ex.note_clock_jump(5.0 + DT)
            else:
                ex.note_clock_jump(3.0 + DT)
                now += 3.0
        now += DT
        cmds.append(ex.tick(now))
    assert np.allclose(np.diff([c.motion_time for c in cmds]), DT)
    steps = np.diff([c.targets["arm"].pose.position[0] for c in cmds])
    assert steps[12] > 0.5 * steps[11] > 0, steps[10:15]  # no frozen tick at the jump
    assert not _limits_ok(ex, cmds)


def test_stop_from_full_acceleration_keeps_the_stop_limits_after_the_ramp():
    ex = _running("none", control_rate_hz=250.0)
    h = 1 / 250.0
    now, cmds = h, [ex.tick(h)]  # at rest
    c = np.zeros((SPEC.T, 7))
    c[:, 0] = 0.02  # 0.6 m/s: accelerating hard at the start
    assert ex.submit(c, h, h).accepted
    for _ in range(10):
        now += h
        cmds.append(ex.tick(now))
    ex.stop(now)
    start = len(cmds)
    while cmds[-1].state != "holding":
        now += h
        cmds.append(ex.tick(now))
        assert now < 10.0
    assert now - cmds[start - 1].stamp <= ex.stop_time_bound_s
    assert not _limits_ok(ex, cmds)
    x = np.array([cm.targets["arm"].pose.position[0] for cm in cmds])
    acc = np.diff(x, 2) / h ** 2
    ramp = int(np.ceil(ex.cfg.max_acceleration[0] / ex.cfg.max_jerk[0] / h)) + 3
    assert np.abs(acc[start + ramp:]).max() <= ex.cfg.stop_max_acceleration[0] * 1.05
    held = [ex.tick(now + k * h) for k in range(1, 6)]  # holding: the very same command
    assert all(np.array_equal(c.targets["arm"].pose.position, cmds[-1].targets["arm"].pose.position)
               and c.state == "holding" for c in held)


def test_move_to_plans_within_the_stop_limits_and_holds_at_the_target():
    ex = _running()
    target = Pose(HOME.position + np.array([0.1, -0.05, 0.08]), HOME.quat_xyzw)
    now, cmds = 0.0, [ex.tick(0.0 + DT)]
    now = DT
    duration = ex.move_to({"arm": target}, {"arm": 1.0}, now)
    assert ex.state == "moving" and 0.2 < duration < 5.0
    while now < DT + duration + 0.5:
        now += DT
        cmds.append(ex.tick(now))
    assert cmds[-1].state == "holding" and not _limits_ok(ex, cmds)
    np.testing.assert_allclose(cmds[-1].targets["arm"].pose.position, target.position, atol=1e-9)
    assert cmds[-1].targets["arm"].gripper == pytest.approx(1.0)
    assert not ex.submit(_moving_chunk(), now, now).accepted  # chunks wait for a new start


@pytest.mark.parametrize("bad, words", [
    ({"arm": Pose(np.array([5.0, 0.0, 0.3]), np.array([0, 0, 0, 1.0]))}, "outside the executor"),
    ({"other": HOME}, "exactly the arms"),
])
def test_move_to_refuses_bad_targets_naming_why(bad, words):
    ex = _running()
    with pytest.raises(ValueError, match=words):
        ex.move_to(bad, {k: 0.0 for k in bad}, 0.0)
