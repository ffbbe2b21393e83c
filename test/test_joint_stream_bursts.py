"""The ros2_control bridge's trajectory stream (pure core) when command stamps come
unevenly: the sender's timer runs late and catches up on its grid (two commands a fraction
of a millisecond apart, as an rclpy timer or the e2e test's streamer does on a loaded
host), and driver_node's own 30 Hz tick takes only the newest command, so the gaps between
the stamps it differences are 0.2 ms, 33 ms, 67 ms, 90 ms in any order (the stamp gaps
measured at driver_node in the in-process e2e run: 0.23 ms then 89 ms, 13.5 ms, 34 ms).

On an exact clock with the JTC model (test/jtc_standin.py) sampled at 1 kHz; the joint
targets carry 10 urad of noise (pinocchio IK stops at 1e-5 m / 1e-4 rad of error, so two
targets close in time differ by a noisy amount)."""
from __future__ import annotations

import numpy as np

from hermite_vla_ros.driver.joint_stream import JointStream
from jtc_standin import JtcModel, velocity_steps

AMP = np.array([0.3, 0.2, 0.25, 0.4, 0.3, 0.5])  # rad
OMEGA = 2 * np.pi / 2.0  # rad/s: the path's own acceleration is at most 4.9 rad/s^2
DT = 1.0 / 30.0


def _path(t: float) -> np.ndarray:
    return AMP * np.sin(OMEGA * t)


def _timeline(rng: np.random.Generator, n: int) -> tuple[list[float], list[float]]:
    """(command stamps, driver ticks), s. The sender is a 30 Hz timer 1-3 ms late; every
    7th call a host stall delays it to 0.1-1 ms before its next grid point, and the
    driver's tick that fell in the stall runs as it ends, after the late command arrived
    and before the next one (the next call is on its grid: a burst of two). The driver
    ticks at 30 Hz, phase 11 ms, 0-8 ms late."""
    stamps, ticks = [], [k * DT + 0.011 + rng.uniform(0.0, 0.008) for k in range(1, n + 1)]
    for k in range(1, n + 1):
        if k % 7 != 3:
            stamps.append(k * DT + rng.uniform(0.001, 0.003))
            continue
        late = (k + 1) * DT - rng.uniform(0.0001, 0.001)
        stamps.append(late)
        for j, tick in enumerate(ticks):
            if k * DT <= tick < late + 0.0005:
                ticks[j] = late + 0.00055
    return stamps, sorted(ticks)


def _run(fields: str, seed: int) -> np.ndarray:
    """3 s of the stream through driver_node's tick (:func:`_timeline`, 0.5 ms transport); returns the controller's joint velocity step per 1 ms sample after 0.5 s."""
    rng = np.random.default_rng(seed)
    stamps, ticks = _timeline(rng, 90)
    targets = [_path(s + DT) + rng.uniform(-1e-5, 1e-5, AMP.size) for s in stamps]
    stream, jtc = JointStream(fields, 0.1, 2), JtcModel(_path(0.0))
    ts, vs, i, last = np.arange(0.0, 3.0, 0.001), [], 0, None
    for t in ts:
        while i < len(ticks) and ticks[i] <= t:
            tick = ticks[i]
            i += 1
            newest = max((j for j, s in enumerate(stamps) if s + 0.0005 <= tick), default=None)
            if newest is None or newest == last:  # no new command: nothing is sent
                continue
            last = newest
            pts = stream.points(targets[newest], tick, stamps[newest], tick)
            if pts:  # none: the bridge publishes nothing (a burst's second command)
                jtc.replace(tick, [(p.time_from_start, p.positions, p.velocities,
                                    p.accelerations) for p in pts])
        vs.append(jtc.sample(t)[1])
    return velocity_steps(np.array(vs))[ts[1:] > 0.5]


def test_uneven_and_bursting_command_stamps_keep_the_velocity_smooth():
    """Measured: positions-only steps by 0.38-0.42 rad/s per ms; the stream's own
    velocities and accelerations by at most 0.006 (the path's own acceleration, 4.9
    rad/s^2). Before the fix (the second difference over the newest gap alone) 0.05-0.09
    here; in the in-process e2e run a 0.23 ms gap after an 89 ms one gave a 146 rad/s^2
    estimate and a 25 rad/s first point."""
    for seed in range(5):
        old, new = _run("positions", seed), _run("accelerations", seed)
        assert old.max() > 10 * new.max() and new.max() < 0.02, (seed, old.max(), new.max())
        assert np.percentile(old, 99) > 4 * np.percentile(new, 99), seed
