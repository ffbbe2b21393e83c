"""Fault injection on the real stack (MuJoCo stand-in), stack side: malformed and wild chunks
on ``/action_chunk``, the camera stream stopped, a driver fault and its recovery, a jump of
the stack clock, the recorder killed with SIGKILL.

Each case starts from the stack running, injects the fault and asserts on the
``/arm/ee_command`` window (test/fault_checks.py): (a) within the executor's limits and box,
(b) a lost policy ends in a stop that holds, (c) the reason is on ``/diagnostics``, (d) the
recorded data survives; then the fault is removed and the stack runs again. One stack
(test/fault_stack.py) serves every case of the module.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from fault_checks import (assert_runs_on, assert_within_limits, lose_policy, policy_error,
                          resumes, sleep_sim)
from fault_stack import ARM, stack_fixture
from ros_fixtures import publish_until, wait_for
from vla_contracts import topics as T

pytestmark = pytest.mark.timeout(600)

stack = pytest.fixture(scope="module")(stack_fixture)


def _chunk(stack, kind: str):
    """One injected ``/action_chunk`` of ``kind`` stamped now, and the executor counter that
    must count it."""
    from hermite_vla_ros.messages import chunk_to_msg

    spec = stack.cfg.chunk
    actions = np.zeros((spec.T, spec.D))
    actions[:, spec.gripper_index] = 0.0
    stamp = stack.observer.clock
    if kind == "step_1m":  # 1 m per step on x: 50x executor.max_step_translation_m
        actions[:, 0] = 1.0
    elif kind == "rotation_2pi":  # a full turn per step: the identity rotation, still refused
        actions[:, 3] = 2 * math.pi
    elif kind == "future":
        stamp += 10.0
    msg = chunk_to_msg(actions, stamp, spec)
    if kind == "short":
        msg.points = msg.points[:-1]
    elif kind == "names":
        msg.joint_names = [f"x{i}" for i in range(spec.D)]
    elif kind == "nan":
        msg.points[3].positions[1] = float("nan")
    reason = {"step_1m": "delta_too_large", "rotation_2pi": "delta_too_large",
              "future": "future_stamp"}.get(kind, "malformed_msg")
    return msg, f"rejected.{reason}"


@pytest.mark.parametrize("kind", ["short", "names", "nan", "step_1m", "rotation_2pi", "future"])
def test_malformed_and_wild_chunks_are_refused(stack, kind):
    """An injected bad chunk (next to the real policy's) is refused with its counted reason;
    the arm keeps following the policy within the limits, no stop (unless the policy itself
    was late: on a loaded 2-core machine an inference can stall past a chunk's horizon, which
    stops the executor as it must; that is then shown from the policy's chunk times)."""
    obs = stack.observer
    stack.fresh(f"a {kind} chunk")
    start, stops, t0 = obs.mark(), int(obs.executor()["watchdog_stops"]), obs.clock
    msg, key = _chunk(stack, kind)
    before = int(obs.executor()[key])
    publish_until(lambda: obs.inject_chunk(msg),
                  lambda: int(obs.executor()[key]) > before, every_s=1.0,
                  what=f"{key} counted for a {kind} chunk (executor: {obs.executor()})")
    sleep_sim(obs, 1.0)
    assert_runs_on(stack, stops, t0, f"after a {kind} chunk")
    assert_within_limits(obs.since(start), stack.cfg, f"a {kind} chunk")


def test_camera_stream_stopped(stack):
    """No camera frames reach the policy node: it refuses the stale observation (on
    /diagnostics), the executor stops and holds; frames back: it runs again."""
    obs = stack.observer

    def stop_cameras():
        obs.relay_cameras = False

    try:
        start = lose_policy(stack, "camera stream stopped", stop_cameras,
                            policy_error(obs, "camera", level=1))
    finally:
        obs.relay_cameras = True
    resumes(stack, "camera stream stopped", start)


def test_driver_fault_and_recovery(stack):
    """A target outside the driver's box latches a driver fault (``fault_code`` on
    /diagnostics, level error); the executor's commands stay within the limits throughout;
    after /driver/recover the executor re-anchors on the arm: its first command is a measured
    pose of the arm from the recovery on, clamped into the driver's box (not where its plan
    had got to), and every command
    after it is within the limits, so nothing commands a jump.

    The measured EE speed is not the check: the fault stack's (untrained) policy wanders to
    the box edge, where the arm touches the scene and contact alone moves it by centimetres in
    a tick while its command holds still (seen: y +36, -10, -30 mm in three ticks, a held
    command)."""
    obs = stack.observer
    stack.fresh("a driver fault")
    start = obs.mark()
    # commands before the fault, so the limit check has a window: the fault can latch on the
    # first bad target, and while it holds nothing is commanded (seen: 1 command in the window)
    sleep_sim(obs, 0.3)
    outside = np.array(stack.cfg.driver.workspace_max) + 0.3
    publish_until(lambda: obs.bad_target(outside),
                  lambda: obs.status("driver_node").get("fault_code") == "workspace",
                  what="the driver's workspace fault on /diagnostics", every_s=0.1)
    assert any(lv == 2 and "workspace" in text for lv, text in obs.messages("driver_node"))
    sleep_sim(obs, 2.0)
    at_recover, recover_clock, poses_at = obs.mark(), obs.clock, len(obs.poses)
    obs.call(T.DRIVER_RECOVER)
    wait_for(lambda: obs.status("driver_node").get("fault_code") == "", what="fault cleared",
             detail=lambda: obs.status("driver_node"))
    sleep_sim(obs, 2.0)
    cmds = [c for c in obs.since(start)[:at_recover - start] if not np.allclose(c.position, outside)]
    assert_within_limits(cmds, stack.cfg, "driver fault, up to the recovery")
    after = [c for c in obs.since(at_recover) if c.stamp > recover_clock]
    assert len(after) > 10, f"only {len(after)} commands after the recovery"
    first = after[0]
    # the anchor pose may be stamped up to a tick after the command on a loaded machine (seen
    # once in a full run: no pose stamped at or before the first command matched; 2.4 mm)
    tick = 1.0 / (stack.cfg.executor.control_rate_hz or stack.cfg.chunk.rate_hz)
    measured = [m for m in obs.poses[max(poses_at - 3, 0):] if m.stamp <= first.stamp + 2 * tick]
    gap = min(np.abs(first.position - m.position).max() for m in measured)
    # the observer may miss the very pose the executor anchored on (seen twice in full runs:
    # 2.4 and 6.2 mm, with the arm moved by contact); then the anchor lies within one tick's
    # measured motion of a recorded pose
    steps = [np.abs(b.position - a.position).max() for a, b in zip(measured, measured[1:])]
    # the anchor is clamped into the driver's box (a hold outside it would fault again; seen:
    # the arm at x = 0.854 after contact, the box ends at 0.85, only 2 commands after)
    lo, hi = np.array(stack.cfg.driver.workspace_min), np.array(stack.cfg.driver.workspace_max)
    outside = max(np.abs(np.clip(m.position, lo, hi) - m.position).max() for m in measured)
    tol = max([1e-6] + steps) + outside
    assert gap <= tol, (f"the first command after the recovery ({first.stamp:.4f} s, "
                        f"{np.round(first.position, 4).tolist()}) is {gap * 1e3:.1f} mm from "
                        f"every measured pose since the recovery (their largest tick-to-tick "
                        f"step: {tol * 1e3:.1f} mm): it did not re-anchor on the arm")
    # the re-anchor is the measured pose, which may lie a few mm outside the executor's box
    # (the arm tracks with overshoot): the box is grown by 1 cm for these commands
    assert_within_limits(after, stack.cfg, "driver fault, after the recovery", box_margin_m=0.01)


@pytest.mark.parametrize("jump_s", [-5.0, 5.0])
def test_clock_jump(stack, jump_s):
    """One ``/clock`` message ``jump_s`` off the driver's clock (which then goes on): the
    arm takes one command per tick, so the commands, on the tick clock, stay within the
    limits (no step, no freeze turned into a step); the jump is counted on /diagnostics
    (``clock_jumps``) and the executor runs on."""
    obs = stack.observer
    stack.fresh(f"a {jump_s:+g} s clock jump")
    start = obs.mark()
    jumps = int(obs.executor().get("clock_jumps", "0"))
    sleep_sim(obs, 0.5)
    for _ in range(5):  # /clock is KEEP_LAST(1): one message may be overwritten unread
        obs.jump_clock(max(obs.clock + jump_s, 0.001))
        time.sleep(0.02)
    sleep_sim(obs, 3.0)
    assert_within_limits(obs.since(start), stack.cfg, f"clock jump {jump_s:+g} s", nominal=True)
    wait_for(lambda: int(obs.executor().get("clock_jumps", "0")) > jumps,
             what="clock_jumps counted on /diagnostics", detail=obs.executor)
    stack.wait_running(f"after a {jump_s:+g} s clock jump")


def test_recorder_sigkill(stack):
    """The recorder killed with SIGKILL: the motion goes on (no stop), the unclosed bag reads
    back (vla_contracts.bags.reader.read_bag) with the commands recorded up to about one
    flush interval before the kill; a restarted recorder records again."""
    from vla_contracts.bags.reader import read_bag

    obs = stack.observer
    stack.fresh("recorder SIGKILL")
    stops, t0 = int(obs.executor()["watchdog_stops"]), obs.clock
    sleep_sim(obs, 2.0 * stack.cfg.recorder.flush_interval_s + 1.0)
    killed_at = obs.clock
    stack.kill("recorder_node")
    data = read_bag(stack.bags[-1], ARM)
    assert len(data.command) > 10, f"{len(data.command)} commands in the killed recorder's bag"
    newest = data.command.stamp_ns.max() * 1e-9
    assert newest >= killed_at - 3.0 * stack.cfg.recorder.flush_interval_s, (newest, killed_at)
    sleep_sim(obs, 1.0)
    assert_runs_on(stack, stops, t0, "the recorder killed")
    n_status = len(obs.diag.by_name.get("recorder_node", []))
    stack.restart("recorder_node")
    wait_for(lambda: len(obs.diag.by_name.get("recorder_node", [])) > n_status,
             what="the restarted recorder's /diagnostics")
