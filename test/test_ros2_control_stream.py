"""The ros2_control bridge's trajectory stream (pure core) against a model of
joint_trajectory_controller sampling (test/jtc_standin.py: linear / cubic / quintic by the
fields given, each replacement starting from the controller's own state), on a simulated
clock: a 6-joint sinusoid streamed at 30 Hz with a jittery host (2 ms random lateness,
every tenth tick 12 ms late), the controller sampled at 1 kHz."""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.driver.joint_stream import JointStream
from jtc_standin import JtcModel, velocity_steps
from robot_drivers.backend_configs import Ros2ControlConfig

AMP = np.array([0.3, 0.2, 0.25, 0.4, 0.3, 0.5])  # rad
OMEGA = 2 * np.pi / 2.0  # rad/s
DT = 1.0 / 30.0


def _path(t: float) -> np.ndarray:
    return AMP * np.sin(OMEGA * t)


def _run(fields: str, point_time_s: float = 0.1, seed: int = 0,
         stamped: bool = False) -> dict[str, float]:
    """Stream 3 s; returns the largest and p99 joint velocity step per 1 ms sample (rad/s),
    RMS joint acceleration (rad/s^2) and RMS tracking error (rad) after 0.5 s. ``stamped``:
    each command carries its stamp (tick k: k * DT, the executor's clock = this one) and
    the trajectory its send time as header stamp."""
    rng = np.random.default_rng(seed)
    stream, jtc = JointStream(fields, point_time_s, 2), JtcModel(_path(0.0))
    ticks = [k * DT + abs(rng.normal(0.0, 0.002)) + (0.012 if k % 10 == 5 else 0.0)
             for k in range(1, 91)]
    ts, vs, qs, i = np.arange(0.0, 3.0, 0.001), [], [], 0
    for t in ts:
        while i < len(ticks) and ticks[i] <= t:  # tick k commands the pose due at tick k+1
            stamp = (i + 1) * DT if stamped else None
            pts = stream.points(_path((i + 2) * DT), ticks[i], stamp, ticks[i])
            jtc.replace(ticks[i], [(p.time_from_start, p.positions, p.velocities,
                                    p.accelerations) for p in pts],
                        ticks[i] if stamped else None)
            i += 1
        q, v, _ = jtc.sample(t)
        qs.append(q)
        vs.append(v)
    keep = ts > 0.5
    steps = velocity_steps(np.array(vs))[keep[1:]]
    err = np.linalg.norm(np.array(qs) - np.array([_path(t) for t in ts]), axis=1)[keep]
    return {"step_max": float(steps.max()), "step_p99": float(np.percentile(steps, 99)),
            "acc_rms": float(np.sqrt(np.mean((steps / 1e-3) ** 2))),
            "rms": float(np.sqrt(np.mean(err ** 2)))}


def test_velocities_and_accelerations_remove_the_per_tick_velocity_steps():
    """Measured: positions-only at time_from_start = dt steps the joint velocity by up to
    ~2 rad/s within a millisecond (a late tick: the controller stopped at the last point),
    at 0.1 s by ~0.28 rad/s while lagging 0.12 rad; with velocities (cubic) or accelerations
    (quintic) the largest step is ~0.03 rad/s per ms and the RMS error 0.005 rad; with
    command stamps and a stamped header 0.005 rad/s per ms (the path's own acceleration)
    and 0.0006 rad (the first point three periods ahead, extrapolated)."""
    old_dt, old = _run("positions", DT), _run("positions", 0.1)
    for fields, stamped in (("velocities", False), ("accelerations", False),
                            ("accelerations", True)):
        new = _run(fields, stamped=stamped)
        assert old_dt["step_max"] > 30 * new["step_max"], (fields, old_dt, new)
        assert old["step_max"] > 5 * new["step_max"], (fields, old, new)
        assert old["step_p99"] > 4 * new["step_p99"], (fields, old, new)
        # and it tracks the stream closer than either (0.005 rad against 0.009 and 0.12)
        assert new["rms"] < old_dt["rms"] and new["rms"] < 0.1 * old["rms"], (old, old_dt, new)
    stamped = _run("accelerations", stamped=True)
    assert old["step_max"] > 30 * stamped["step_max"] and stamped["rms"] < 1e-3, stamped


def test_points_carry_the_fields_and_end_at_rest():
    stream = JointStream("accelerations", 0.1, 2)
    v = np.array([0.2, -0.1])
    for k in range(6):
        pts = stream.points(v * k * DT, 10.0 + k * DT)
    assert [p.time_from_start for p in pts] == pytest.approx([DT, 2 * DT, 3 * DT], rel=1e-6)
    np.testing.assert_allclose(pts[0].velocities, v, atol=1e-9)
    np.testing.assert_allclose(pts[0].accelerations, 0.0, atol=1e-9)
    np.testing.assert_allclose(pts[1].positions, pts[0].positions + v * DT, atol=1e-9)
    assert np.all(pts[-1].velocities == 0) and np.all(pts[-1].accelerations == 0)
    np.testing.assert_allclose(pts[-1].positions, pts[1].positions + 0.5 * v * DT, atol=1e-9)
    cubic = JointStream("velocities", 0.1, 1).points(np.zeros(2), 0.0)
    assert cubic[0].accelerations is None and cubic[0].velocities is not None
    (only,) = JointStream("positions", 0.25, 2).points(np.ones(2), 0.0)
    assert only.time_from_start == 0.25 and only.velocities is None
    stream.reset()  # recovery: the next target starts at rest
    assert np.all(stream.points(np.ones(2), 11.0)[0].velocities == 0)


def test_bad_stream_settings_are_clear_errors():
    with pytest.raises(ValueError, match="point_fields.*must be one of"):
        Ros2ControlConfig(point_fields="jerks")
    with pytest.raises(ValueError, match="lookahead_points"):
        Ros2ControlConfig(lookahead_points=-1)
    with pytest.raises(ValueError, match="point_fields"):
        JointStream("jerks")
