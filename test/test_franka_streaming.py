"""Franka stream forms: the rate and due times of a target stream (pure), the franky motion
each form builds for one target (exact waypoints), and the 8 cm / 2 s circle against
franky-sim streamed with the original form (``replace``: each target planned to rest) and
the default (``lookahead``: a waypoint with the stream's velocity timed to arrive when due,
then a brake point)."""
from __future__ import annotations

import numpy as np
import pytest

from robot_drivers.backend_configs import FrankaConfig
from robot_drivers.franka_streaming import (STREAM_FORMS, TargetRate, clip_speed,
                                            command_latency, rotate, rotation_vector)

Q0 = np.array([0.0, 0.0, 0.0, 1.0])


def _yaw(a: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(a / 2), np.cos(a / 2)])


def test_rate_of_a_constant_velocity_stream_is_exact():
    rate, v, w, dt = TargetRate(), np.array([0.1, -0.2, 0.05]), 0.3, 1 / 30
    for k in range(10):
        lin, ang, period, due = rate.update(v * k * dt, _yaw(w * k * dt), 1.0 + k * dt)
    assert period == pytest.approx(dt, rel=1e-6) and due == pytest.approx(dt, rel=1e-6)
    np.testing.assert_allclose(lin, v, atol=1e-9)
    np.testing.assert_allclose(ang, [0, 0, w], atol=1e-9)


def test_rate_on_a_circle_is_second_order():
    """At the newest target the estimate is much closer to the true velocity than the plain
    backward difference (which lags half a period)."""
    rate, r, om, dt = TargetRate(), 0.08, np.pi, 1 / 30
    for k in range(20):
        t = k * dt
        lin, *_ = rate.update(r * np.array([0.0, np.sin(om * t), 1 - np.cos(om * t)]), Q0, t)
    true = r * om * np.array([0.0, np.cos(om * t), np.sin(om * t)])
    p1 = r * np.array([0.0, np.sin(om * (t - dt)), 1 - np.cos(om * (t - dt))])
    backward = (r * np.array([0.0, np.sin(om * t), 1 - np.cos(om * t)]) - p1) / dt
    assert np.linalg.norm(lin - true) < 0.2 * np.linalg.norm(backward - true)


def test_a_late_target_is_due_sooner_and_a_gap_restarts_at_rest():
    rate, dt = TargetRate(), 0.04
    for k in range(5):
        rate.update(np.array([0.01 * k, 0, 0]), Q0, k * dt)
    *_, due = rate.update(np.array([0.05, 0, 0]), Q0, 5 * dt + 0.01)  # 10 ms late
    assert due == pytest.approx(dt - 0.01, abs=1e-9)
    lin, ang, _, due = rate.update(np.array([0.06, 0, 0]), Q0, 5 * dt + 1.0)  # a 1 s gap
    assert np.all(lin == 0) and np.all(ang == 0)


def test_jittered_arrivals_keep_the_grid_and_the_velocity():
    """Arrivals late by 0-3 ms (a jittery host): the period is the grid's, every target is
    due one period after its grid tick, and the velocity is not spoilt by the jitter (an
    average of the measured intervals, as before, gave 1.7 % velocity errors and due times
    up to 11 ms off the grid here)."""
    rng = np.random.default_rng(0)
    rate, dt, v = TargetRate(), 1 / 30, np.array([0.25, 0.0, 0.0])
    for k in range(60):
        late = float(rng.uniform(0.0, 0.003)) if k else 0.0
        lin, _, period, due = rate.update(v * k * dt, Q0, k * dt + late)
        if k >= 20:
            assert period == pytest.approx(dt, rel=0.01)
            # due on the grid of the earliest arrivals (at most 3 ms after the true grid)
            assert -5e-4 <= (k * dt + late + due) - (k + 1) * dt <= 0.003
            np.testing.assert_allclose(lin, v, rtol=0.01)


def test_a_missed_tick_counts_two_periods_and_a_phase_jump_restarts_the_grid():
    rate, dt, v = TargetRate(), 0.04, 0.2
    for k in range(6):
        rate.update(np.array([v * k * dt, 0, 0]), Q0, k * dt)
    lin, _, period, due = rate.update(np.array([v * 7 * dt, 0, 0]), Q0, 7 * dt)  # 6 missed
    assert period == pytest.approx(dt) and due == pytest.approx(dt)
    np.testing.assert_allclose(lin, [v, 0, 0], atol=1e-9)
    *_, due = rate.update(np.array([v * 8 * dt, 0, 0]), Q0, 8 * dt + 0.025)  # > half late
    assert due == pytest.approx(dt)  # a new grid from this arrival


def test_helpers_and_config_errors():
    assert np.linalg.norm(clip_speed(np.array([3.0, 4.0, 0.0]), 1.0)) == pytest.approx(1.0)
    np.testing.assert_allclose(clip_speed(np.array([0.1, 0, 0]), 1.0), [0.1, 0, 0])
    np.testing.assert_allclose(rotation_vector(_yaw(0.3), _yaw(0.1)), [0, 0, 0.2], atol=1e-12)
    np.testing.assert_allclose(rotate(_yaw(0.1), [0, 0, 0.2]), _yaw(0.3), atol=1e-12)
    assert command_latency(100.0) == pytest.approx(0.001 + 1 / (2 * np.pi * 100))
    assert command_latency(1000.0) == pytest.approx(0.001)
    with pytest.raises(ValueError, match="stream_form.*must be one of.*predict"):
        FrankaConfig(stream_form="teleport")
    with pytest.raises(ValueError, match="velocity_gain"):
        FrankaConfig(velocity_gain=0.0)
    with pytest.raises(ValueError, match="cutoff_frequency.*1000 = no filter"):
        FrankaConfig(cutoff_frequency=2000.0)
    with pytest.raises(ValueError, match="window"):
        TargetRate(window=1)
    assert FrankaConfig().stream_form in STREAM_FORMS


def test_unknown_form_is_a_clear_error():
    franky = pytest.importorskip("franky")
    from robot_drivers.franka_streaming import build_motion

    with pytest.raises(ValueError, match="known forms.*predict"):
        build_motion(franky, "teleport", np.zeros(3), Q0, np.zeros(3), np.zeros(3), 0.03, 0.03)
    with pytest.raises(ValueError, match="commanded EE pose"):
        build_motion(franky, "velocity", np.zeros(3), Q0, np.zeros(3), np.zeros(3), 0.03, 0.03)


def _wps(motion) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, int]]:
    """(position, quaternion, linear velocity, minimum_time ms) of each waypoint."""
    out = []
    for w in motion.waypoints:
        pose, vel = w.target.pose.end_effector_pose, w.target.velocity.end_effector_twist
        out.append((np.asarray(pose.translation), np.asarray(pose.quaternion),
                    np.asarray(vel.linear), w.minimum_time.to_msec()))
    return out


def test_timed_forms_arrive_ahead_by_the_latency_at_the_rounded_time():
    """``due`` 33.3 ms, latency 2.6 ms: the waypoint is planned for 30.7 ms, franky takes
    whole milliseconds (31), so it lies 0.3 ms further along the stream's velocity."""
    franky = pytest.importorskip("franky")
    from robot_drivers.franka_streaming import build_motion

    p, v, dt, lat = np.array([0.5, 0.0, 0.4]), np.array([0.0, 0.25, 0.0]), 1 / 30, 0.0026
    shift = 0.031 - (dt - lat)
    for form in ("timed", "lookahead", "predict"):
        wps = _wps(build_motion(franky, form, p, Q0, v, np.zeros(3), dt, dt, latency=lat))
        np.testing.assert_allclose(wps[0][0], p + v * shift, atol=1e-12)
        np.testing.assert_allclose(wps[0][2], v, atol=1e-12)
        assert wps[0][3] == 31
        assert len(wps) == {"timed": 1, "lookahead": 2, "predict": 3}[form]
    la = _wps(build_motion(franky, "lookahead", p, Q0, v, np.zeros(3), dt, dt, latency=lat))
    np.testing.assert_allclose(la[1][0], la[0][0] + 0.5 * v * 0.033, atol=1e-12)
    np.testing.assert_allclose(la[1][2], 0.0, atol=1e-12)  # the brake point is at rest
    assert la[1][3] == 33


def test_predict_extrapolates_the_next_target_then_brakes_inside_the_box():
    franky = pytest.importorskip("franky")
    from robot_drivers.franka_streaming import build_motion

    p, v, dt = np.array([0.5, 0.0, 0.4]), np.array([0.0, 0.25, 0.0]), 0.033
    acc = np.array([0.0, 0.0, -0.8, 0.0, 0.0, 0.5])
    wps = _wps(build_motion(franky, "predict", p, Q0, v, np.zeros(3), dt, dt,
                            acceleration=acc))
    p1 = wps[0][0]
    np.testing.assert_allclose(p1, p, atol=1e-12)  # 33 ms is whole: no shift
    p2 = p1 + v * dt + 0.5 * acc[:3] * dt ** 2
    np.testing.assert_allclose(wps[1][0], p2, atol=1e-12)
    np.testing.assert_allclose(wps[1][2], v + acc[:3] * dt, atol=1e-12)
    np.testing.assert_allclose(wps[1][1], rotate(Q0, 0.5 * acc[3:] * dt ** 2), atol=1e-12)
    np.testing.assert_allclose(wps[2][0], p2 + 0.5 * (v + acc[:3] * dt) * dt, atol=1e-12)
    np.testing.assert_allclose(wps[2][2], 0.0, atol=1e-12)
    assert [w[3] for w in wps] == [33, 33, 33]
    # a box face 5 mm ahead: the extrapolated target stops on it, at rest
    wps = _wps(build_motion(franky, "predict", p, Q0, v, np.zeros(3), dt, dt,
                            clamp=lambda x: np.minimum(x, [1.0, 0.005, 1.0])))
    assert wps[1][0][1] == pytest.approx(0.005) and wps[2][0][1] == pytest.approx(0.005)
    np.testing.assert_allclose(wps[1][2], 0.0, atol=1e-12)


def test_velocity_form_corrects_the_commanded_pose_at_the_due_time():
    franky = pytest.importorskip("franky")
    from robot_drivers.franka_streaming import build_motion

    p, v, dt = np.array([0.5, 0.01, 0.4]), np.array([0.0, 0.25, 0.0]), 0.03
    cmd = (np.array([0.5, 0.0, 0.4]), Q0)  # 10 mm behind; the stream covers 7.5 mm in 30 ms
    m = build_motion(franky, "velocity", p, Q0, v, np.zeros(3), dt, dt, cmd, velocity_gain=10.0)
    np.testing.assert_allclose(np.asarray(m.target.end_effector_twist.linear),
                               v + 10.0 * (p - cmd[0] - v * dt), atol=1e-12)


class _RecordingRobot:
    """Stands in for franky.Robot in ``FrankaDriver._send``: records each move."""

    def __init__(self) -> None:
        self.moves: list[tuple[object, dict]] = []

    def move(self, motion, **kwargs) -> None:
        self.moves.append((motion, kwargs))


def test_driver_streams_predict_with_the_latency_the_box_and_the_cutoff():
    """The driver's own wiring: the filter's cutoff goes to franky, the timed waypoint is
    ahead by that filter's lag plus one cycle, the extrapolated waypoints stay in the box."""
    franky = pytest.importorskip("franky")
    from robot_drivers.franka_driver import FrankaDriver
    from robot_drivers.workspace import WorkspaceBox
    from vla_contracts.poses import EETarget, Pose

    now = {"t": 10.0}
    cfg = FrankaConfig(cutoff_frequency=400.0, stream_form="predict")
    drv = FrankaDriver(arms=("arm",), config=cfg,
                       workspace=WorkspaceBox(upper=(0.9, 0.03, 1.0)),
                       clock=lambda: now["t"])
    drv._robot, drv._franky, drv._errors = _RecordingRobot(), franky, (RuntimeError,)
    dt, v = 0.04, 0.25  # the stream moves +y towards the box face at y = 0.03
    for k in range(4):
        now["t"] = 10.0 + k * dt
        drv._send({"arm": EETarget(Pose(np.array([0.5, v * k * dt, 0.4]), Q0), 0.0)})
    motion, kwargs = drv._robot.moves[-1]
    assert kwargs == {"asynchronous": True, "cutoff_frequency": 400.0}
    wps = _wps(motion)
    assert wps[0][3] == round((dt - command_latency(400.0)) * 1e3) == 39  # 40 - 1.4 ms
    assert wps[0][0][1] == pytest.approx(0.03)  # the whole-ms shift would leave the box
    assert wps[1][0][1] == pytest.approx(0.03) and wps[2][0][1] == pytest.approx(0.03)
    np.testing.assert_allclose(wps[1][2], 0.0, atol=1e-12)


@pytest.mark.timeout(120)
def test_default_stream_tracks_the_fast_circle_better_without_more_jerk():
    """franky's 1 kHz command stream on the 8 cm / 2 s circle: the default form (lookahead)
    is closer to the circle than the original, with less jerk (measured on this machine,
    medians of 3-5 runs: replace 3.9 mm RMS, lookahead 0.6-1.3 mm; jerk RMS 580-680 against
    330-440 m/s^3; scripts/franka_track_circle.py)."""
    pytest.importorskip("franky")
    pytest.importorskip("franky_sim")
    from robot_drivers.franka_track import FrankySim, track_circle

    assert FrankaConfig().stream_form == "lookahead"
    runs = {"replace": [], "lookahead": []}
    for _ in range(3):  # interleaved, like scripts/franka_track_circle.py --repeats
        for form in runs:
            fsim = FrankySim()
            try:
                runs[form].append(track_circle(fsim, form, duration_s=3.0))
            finally:
                fsim.close()
    assert not any(r.fault for rs in runs.values() for r in rs)
    # single runs scatter on franky-sim (its reported commanded acceleration, which franky
    # starts every replacing motion from, is garbage at times near the top of the circle;
    # lookahead 0.3-11 mm RMS, replace 3.4-4.2 mm; one CI run had lookahead at 12.9 ms lag):
    # compare the median run of each form by its lag (lookahead 1.6-5 ms, replace 13-15)
    old, new = (sorted(rs, key=lambda r: r.lag_ms)[1] for rs in (runs["replace"], runs["lookahead"]))
    assert new.lag_ms < 0.5 * old.lag_ms, f"{new.line()}\n{old.line()}"
    assert new.cmd[0] < 1.5 * old.cmd[0], f"{new.line()}\n{old.line()}"
    # jerk RMS per run: lookahead 260-460, replace 525-680 m/s^3
    assert new.cmd[2] < 0.95 * old.cmd[2], f"jerk: {new.line()}\n{old.line()}"
    assert old.cmd[0] > 2.0  # the original form really lags this circle (the 4.8 mm)
