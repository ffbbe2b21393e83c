"""What every fault-suite case asserts (test_fault_suite_*.py), on the ``/arm/ee_command``
window the :class:`fault_stack.Observer` recorded:

(a) :func:`assert_within_limits`: every command within the executor's velocity /
    acceleration / jerk per axis (rotation as angular velocity) and inside its box
    (test/motion_checks.py);
(b) :func:`assert_at_rest` and :func:`assert_stop_limits`: losing the policy ends in a stop
    within the stop limits that holds within a bounded time;
(c) the reason on ``/diagnostics`` (each case names its key or message).

:func:`lose_policy` / :func:`resumes` run the common shape of a policy-loss case.
Times: stamps in stack-clock s.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from fault_stack import ARM, WAIT_S, Command, Observer
from ros_fixtures import wait_for


def limits(cfg) -> Any:
    """The executor's limits and box (:class:`motion_checks.Limits`) of a StackConfig."""
    from motion_checks import Limits

    return Limits.from_config(cfg.executor)


def assert_within_limits(cmds: list[Command], cfg, what: str, nominal: bool = False,
                         box_margin_m: float = 0.0) -> None:
    """(a) Every command of the window within velocity / acceleration / jerk per axis
    (rotation as angular velocity) and inside the workspace box (grown by ``box_margin_m``).

    Times are the header stamps, or with ``nominal`` the arrival order at the control period
    (the arm takes one command per lock-step tick whatever the node clock said: a clock jump).
    """
    from motion_checks import check_commands

    assert len(cmds) >= 3, f"{what}: only {len(cmds)} commands in the window"
    dt = 1.0 / (cfg.executor.control_rate_hz or cfg.chunk.rate_hz)
    times = (np.arange(len(cmds)) * dt if nominal else np.array([c.stamp for c in cmds]))
    pos = np.array([c.position for c in cmds])[:, None, :]
    quat = np.array([c.quat for c in cmds])[:, None, :]
    lim = limits(cfg)
    if box_margin_m:
        lim = dataclasses.replace(lim, box_min=lim.box_min - box_margin_m,
                                  box_max=lim.box_max + box_margin_m)
    bad = check_commands(times, pos, quat, lim, arms=[ARM], from_rest=False)
    assert not bad, (f"{what}: {len(bad)} limit violations in {len(cmds)} commands; first: "
                     + "; ".join(str(v) for v in bad[:5]))


def assert_at_rest(cmds: list[Command], cfg, fault_stamp: float, what: str,
                   hold_s: float = 0.5) -> None:
    """(b) The stream ends holding one pose for at least ``hold_s`` s, reached within the
    chunk horizon (what was already planned may still run) plus the stop-time bound of
    :func:`motion_checks.stop_time_bound` after the fault at ``fault_stamp`` (s)."""
    from motion_checks import settle_index, stop_time_bound

    pos = np.array([c.position for c in cmds])
    quat = np.array([c.quat for c in cmds])
    k = settle_index(pos, quat)
    held = cmds[-1].stamp - cmds[k].stamp
    assert held >= hold_s, (f"{what}: not at rest: the command still changed {held:.3f} s "
                            f"before the end of the window (stamp {cmds[-1].stamp:.3f} s)")
    bound = cfg.chunk.T * cfg.chunk.dt + stop_time_bound(limits(cfg))
    took = cmds[k].stamp - fault_stamp
    assert took <= bound, (f"{what}: came to rest {took:.2f} s after the fault, more than the "
                           f"{bound:.2f} s bound (chunk horizon + stop time)")


def assert_stop_limits(cmds: list[Command], cfg, stop_start: float, what: str) -> None:
    """The stop (commands stamped from ``stop_start`` s on, when the last chunk ran out)
    decelerates within ``executor.stop_max_acceleration`` / ``stop_max_jerk`` (velocity
    within ``max_velocity``), to 1 %: the stop is planned in the rotation-vector chart
    around its start orientation, whose derivatives differ from the angular velocity the
    check measures by O(angle turned) when the axis changes (seen: yaw jerk 20.03 against
    20 rad/s^3). The normal limits, which the final limiter enforces, are checked to 1e-6
    by :func:`assert_within_limits`."""
    from motion_checks import Limits, check_commands

    lim = limits(cfg)
    stop = Limits(lim.velocity, np.minimum(lim.stop_acceleration, lim.acceleration),
                  np.minimum(lim.stop_jerk, lim.jerk), lim.box_min, lim.box_max)
    tail = [c for c in cmds if c.stamp >= stop_start]
    assert len(tail) >= 3, f"{what}: only {len(tail)} commands after the stop began"
    bad = check_commands(np.array([c.stamp for c in tail]),
                         np.array([c.position for c in tail])[:, None, :],
                         np.array([c.quat for c in tail])[:, None, :], stop, arms=[ARM],
                         from_rest=False, rel_tol=0.01)
    assert not bad, (f"{what}: the stop from {stop_start:.3f} s breaks the stop limits "
                     f"{len(bad)} times; first: " + "; ".join(str(v) for v in bad[:5]))


def sleep_sim(obs: Observer, seconds: float) -> None:
    """Wait until ``seconds`` of stack time passed (liveness bound :data:`WAIT_S`)."""
    end = obs.clock + seconds
    wait_for(lambda: obs.clock >= end, WAIT_S + seconds, what=f"{seconds:g} s of stack time",
             detail=lambda: f"clock {obs.clock:.3f} s")



def lose_policy(stack, fault: str, inject, reason) -> int:
    """Inject ``fault`` (``inject()``), wait for the stop to hold, check (a), (b) and the
    ``reason()`` on /diagnostics (a truthy value); returns the index of the window's first
    command."""
    obs = stack.observer
    stack.fresh(fault)
    stops = int(obs.executor()["watchdog_stops"])
    start, fault_stamp = obs.mark(), obs.clock
    inject()
    stack.wait_state("holding", f"after {fault}")
    sleep_sim(obs, 1.0)
    cmds = obs.since(start)
    assert_within_limits(cmds, stack.cfg, f"{fault}: commands until the hold")
    assert_at_rest(cmds, stack.cfg, fault_stamp, fault)
    spec, last_seam = stack.cfg.chunk, max(obs.seams)
    skipped = int(obs.executor()["last_skipped_steps"])
    assert_stop_limits(cmds, stack.cfg, last_seam + (spec.T - skipped + 1) * spec.dt, fault)
    wait_for(lambda: int(obs.executor()["watchdog_stops"]) > stops, what="watchdog_stops counted",
             detail=obs.executor)
    wait_for(reason, what=f"the reason of {fault} on /diagnostics",
             detail=lambda: obs.messages("policy_node")[-3:])
    return start


def resumes(stack, fault: str, start: int) -> None:
    """After the fault is removed the stack runs again, and the restart is within limits."""
    stack.wait_running(f"after {fault} was removed")
    sleep_sim(stack.observer, 1.0)
    assert_within_limits(stack.observer.since(start), stack.cfg, f"{fault}: stop, hold and resume")


def policy_error(obs, *words: str, level: int = 2):
    """A policy_node status of at least ``level`` (1 warn, 2 error) naming one of ``words``
    (case-insensitive) was published."""
    return lambda: any(lv >= level and any(w.lower() in text.lower() for w in words)
                       for lv, text in obs.messages("policy_node"))


def assert_runs_on(stack, stops: int, since_clock: float, what: str) -> None:
    """After a fault that must not stop the arm: the executor is ``running`` with no watchdog
    stop since ``stops`` were counted (at stack clock ``since_clock``, s), unless the policy's
    own chunk times show it late. On a loaded 2-core machine an inference can stall past a
    chunk's horizon, which stops the executor as it must; a chunk with fewer than
    ``min_remaining_steps`` left is refused (too_late), so the executor runs out unless the next
    one comes within ``(T - min_remaining_steps) / rate`` of its predecessor's stamp. Then the
    executor must run again once the policy is back. Any other stop (or state) fails."""
    obs = stack.observer
    ex = obs.executor()  # one /diagnostics status: state and counter agree
    if int(ex["watchdog_stops"]) == stops:
        assert ex["state"] == "running", f"{what}: the executor is {ex['state']!r}: {ex}"
        return
    spec, cfg = stack.cfg.chunk, stack.cfg.executor
    horizon = (spec.T - cfg.min_remaining_steps) / spec.rate_hz
    late = obs.policy_late(since_clock, horizon, cfg.max_chunk_age_s)
    assert late, f"a watchdog stop ({what}) while every policy chunk came in time: {ex}"
    stack.wait_running(f"{what}, after the policy was late ({late})")
