"""Franka stream forms: the finite-difference rate of a target stream (pure), and the
8 cm / 2 s circle against franky-sim streamed with the original form (``replace``: each
target planned to rest) and the default (``lookahead``: a timed waypoint with the stream's
velocity, then a brake point)."""
from __future__ import annotations

import numpy as np
import pytest

from robot_drivers.backend_configs import FrankaConfig
from robot_drivers.franka_streaming import TargetRate, clip_speed, rotation_vector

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
    assert due == pytest.approx(dt - 0.01, abs=4e-3)
    lin, ang, _, due = rate.update(np.array([0.06, 0, 0]), Q0, 5 * dt + 1.0)  # a 1 s gap
    assert np.all(lin == 0) and np.all(ang == 0)


def test_helpers_and_config_errors():
    assert np.linalg.norm(clip_speed(np.array([3.0, 4.0, 0.0]), 1.0)) == pytest.approx(1.0)
    np.testing.assert_allclose(clip_speed(np.array([0.1, 0, 0]), 1.0), [0.1, 0, 0])
    np.testing.assert_allclose(rotation_vector(_yaw(0.3), _yaw(0.1)), [0, 0, 0.2], atol=1e-12)
    with pytest.raises(ValueError, match="stream_form.*must be one of"):
        FrankaConfig(stream_form="teleport")
    with pytest.raises(ValueError, match="velocity_gain"):
        FrankaConfig(velocity_gain=0.0)


def test_unknown_form_is_a_clear_error():
    franky = pytest.importorskip("franky")
    from robot_drivers.franka_streaming import build_motion

    with pytest.raises(ValueError, match="known forms"):
        build_motion(franky, "teleport", np.zeros(3), Q0, np.zeros(3), np.zeros(3), 0.03, 0.03)


@pytest.mark.timeout(120)
def test_default_stream_tracks_the_fast_circle_better_without_more_jerk():
    """franky's 1 kHz command stream on the 8 cm / 2 s circle: the default form (lookahead)
    is closer to the circle than the original, with less jerk (measured on this machine,
    medians of 3-4 runs: replace 3.5 mm RMS, lookahead 0.84-1.9 mm, timed 0.77-1.1 mm; jerk
    RMS 630-655 against 330-365 and 320-370 m/s^3)."""
    pytest.importorskip("franky")
    pytest.importorskip("franky_sim")
    from robot_drivers.franka_track import FrankySim, track_circle

    assert FrankaConfig().stream_form == "lookahead"
    results = {}
    for form in ("replace", "lookahead"):
        fsim = FrankySim()
        try:
            results[form] = track_circle(fsim, form, duration_s=3.0)
        finally:
            fsim.close()
    old, new = results["replace"], results["lookahead"]
    assert not old.fault and not new.fault, (old.fault, new.fault)
    # single runs scatter on franky-sim (lookahead 0.65-2.7 mm, replace 3.3-3.7 mm; jerk
    # RMS 300-430 against 550-700 m/s^3)
    assert new.cmd[0] < old.cmd[0], f"{new.line()}\n{old.line()}"
    assert new.cmd[2] < 0.8 * old.cmd[2], f"jerk: {new.line()}\n{old.line()}"
    assert old.cmd[0] > 2.0  # the original form really lags this circle (the 4.8 mm)
