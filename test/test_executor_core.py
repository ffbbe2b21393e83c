"""Chunk executor core on a fake clock: integration, horizon, latency alignment, seams."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.seams import registry
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.executor.path import ChunkPath
from hermite_vla_ros.bench.synthetic import HOME, FlatPolicy, mean_deviation, run_stream, seam_ratio
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose

SPEC = ChunkSpec(T=10, W=5, K=2, rate_hz=30.0)
DT = SPEC.dt
AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def _global(t: np.ndarray) -> tuple[np.ndarray, Rotation]:
    """A smooth motion that rests until t = 0.3 s, then curves and turns."""
    tau = np.maximum(np.asarray(t, float) - 0.3, 0.0)
    pos = HOME.position + np.stack([0.05 * (1 - np.cos(1.5 * tau)), 0.03 * tau**2 / (1 + tau),
                                    -0.01 * np.sin(tau) ** 2], axis=-1)
    rot = Rotation.from_rotvec(np.outer(0.2 * tau**2 / (1 + tau), AXIS)) * Rotation.from_quat(
        HOME.quat_xyzw)
    return pos, rot


def _consistent_chunk(stamp: float, spec: ChunkSpec = SPEC) -> np.ndarray:
    """Chunk whose deltas are exactly the steps of :func:`_global` from ``stamp``."""
    t = stamp + np.arange(spec.T + 1) * spec.dt
    pos, rot = _global(t)
    d_rot = rot[1:] * rot[:-1].inv()  # left-multiplied per-step rotation
    chunk = np.zeros((spec.T, 7))
    chunk[:, 0:3] = np.diff(pos, axis=0)
    chunk[:, 3:6] = d_rot.as_euler("xyz")
    chunk[:, 6] = (t[1:] > 0.6).astype(float)
    return chunk


def _executor(blend: str = "ruckig", spec: ChunkSpec = SPEC, **kw) -> ChunkExecutor:
    ex = ChunkExecutor(spec, ExecutorConfig(blend=blend, **kw))
    ex.reset({a: HOME for a in spec.arms}, {a: 0.0 for a in spec.arms}, 0.0)
    ex.start(0.0)
    return ex


def _drive(ex: ChunkExecutor, n_ticks: int, chunk_fn, latency_steps: float = 2.5):
    """Tick on the step grid; answer each request with chunk_fn(stamp) after a latency."""
    inflight, cmds = [], []
    for i in range(1, n_ticks + 1):
        now = i * ex.control_period
        while inflight and inflight[0][0] <= now + 1e-12:
            arrive, stamp = inflight.pop(0)
            assert ex.submit(chunk_fn(stamp), stamp, arrive).accepted
        cmd = ex.tick(now)
        if cmd.request_chunk:
            inflight.append((now + latency_steps * DT, now))
        cmds.append(cmd)
    return cmds


@pytest.mark.parametrize("blend", registry.names())
def test_exact_reproduction_without_seams(blend):
    """Chunks that continue each other exactly are executed exactly, whatever the strategy."""
    ex = _executor(blend)
    cmds = _drive(ex, 90, _consistent_chunk)
    assert ex.stats.seams >= 10 and sum(ex.stats.rejections.values()) == 0
    t = np.array([c.stamp for c in cmds])
    pos, rot = _global(t)
    got_p = np.array([c.targets["arm"].pose.position for c in cmds])
    got_q = Rotation.from_quat(np.array([c.targets["arm"].pose.quat_xyzw for c in cmds]))
    assert np.max(np.abs(got_p - pos)) < 1e-9
    assert np.max((got_q * rot.inv()).magnitude()) < 1e-9
    grip = np.array([c.targets["arm"].gripper for c in cmds])
    np.testing.assert_array_equal(grip, (t > 0.6 + 1e-9).astype(float))
    assert not any(ex.stats.limit_hits.values()), ex.stats.limit_hits


def test_rotation_composed_on_so3_not_by_adding_euler():
    chunk = np.zeros((SPEC.T, 7))
    chunk[:, 3:6] = [0.05, -0.04, 0.07]
    path = ChunkPath.integrate(1, chunk, 0.0, DT, HOME.position[None], HOME.quat_xyzw[None])
    expect = Rotation.from_quat(HOME.quat_xyzw)
    for i in range(SPEC.T):
        expect = Rotation.from_euler("xyz", chunk[i, 3:6]) * expect
    assert (Rotation.from_quat(path.quats[-1, 0]) * expect.inv()).magnitude() < 1e-12
    naive = Rotation.from_euler("xyz", chunk[:, 3:6].sum(0)) * Rotation.from_quat(HOME.quat_xyzw)
    assert (Rotation.from_quat(path.quats[-1, 0]) * naive.inv()).magnitude() > 1e-3


def test_latency_alignment_skips_exactly_the_elapsed_steps():
    ex = _executor("none")
    for i in range(1, 34):
        ex.tick(i * DT)  # hold until t = 1.1 s (every tick: a gap would be a late tick)
    stamp = 30 * DT
    chunk = np.zeros((SPEC.T, 7))
    chunk[:, 0] = 0.0002 * (np.arange(SPEC.T) + 1)  # distinct per-step deltas, within limits
    res = ex.submit(chunk, stamp, stamp + 3.4 * DT)
    assert res.accepted and res.skipped_steps == 3  # steps 0, 1, 2 were due before now
    cmd = ex.tick(34 * DT)
    assert cmd.is_seam and cmd.seam_stamp == pytest.approx(34 * DT) and cmd.skipped_steps == 3
    # the tick at stamp + 4 dt executes step 3: anchor + deltas 0..3
    x = cmd.targets["arm"].pose.position[0]
    assert x == pytest.approx(HOME.position[0] + chunk[:4, 0].sum(), abs=1e-12)
    assert ex.tick(35 * DT).targets["arm"].pose.position[0] == pytest.approx(
        HOME.position[0] + chunk[:5, 0].sum(), abs=1e-12)


def test_receding_horizon_handover_every_W_steps_and_latency_hidden():
    spec = ChunkSpec(T=50, W=20, rate_hz=30.0)
    r = run_stream(spec, ExecutorConfig(blend="ruckig"), 12.0, latency_s=0.1,
                   warmup_latency_s=0.9)
    seam_t = r.times[r.seams]
    gaps = np.round(np.diff(seam_t[2:]) / spec.dt).astype(int)
    assert set(gaps.tolist()) == {spec.W}  # the arm never idles: the next chunk is always there
    assert r.running[np.argmax(r.running):].all()
    ex = r.executor
    assert ex.latency.estimate == pytest.approx(0.1, abs=1e-6)  # warm-up spike forgotten
    assert ex.stats.watchdog_stops == 0 and sum(ex.stats.rejections.values()) == 0
    assert ex.stats.skipped_steps_total > 0


def _fd(pos: np.ndarray, h: float):
    v = np.diff(pos, axis=0) / h
    a = np.diff(v, axis=0) / h
    return v, a, np.diff(a, axis=0) / h


def test_seam_ratio_and_deviation_on_jumping_stream():
    """The Done-when numbers: ruckig rho <= 1.5 and mean deviation <= 2 mm; none jumps."""
    spec = ChunkSpec(T=50, W=20, rate_hz=30.0)
    res = {}
    for blend in registry.names():
        r = run_stream(spec, ExecutorConfig(blend=blend), 20.0, latency_s=0.1)
        rho, _, _ = seam_ratio(r.positions, r.seams, r.running)
        res[blend] = (rho, mean_deviation(r.positions, r.unblended, r.running), r)
    # plain concatenation: every command is the chunk's own path (anchored at its stamp)
    assert res["none"][0] > 5.0 and res["none"][1] < 1e-12
    assert res["none"][2].executor.stats.limit_hits["acceleration"] == 0
    assert res["ruckig"][0] <= 1.5 and res["ruckig"][1] <= 2e-3
    assert res["hermite"][0] < res["none"][0] / 2
    for blend in ("ruckig", "hermite", "crossfade", "ensemble"):
        r = res[blend][2]
        step = np.linalg.norm(np.diff(r.positions[:, 0], axis=0), axis=-1)[1:]
        seam = r.seams[2:] & r.running[2:]
        # position continuity: no seam step larger than the largest interior step
        assert step[seam].max() <= 1.05 * step[~seam & r.running[2:]].max(), blend


@pytest.mark.parametrize("blend", ["ruckig", "hermite"])
def test_velocity_continuity_at_seams(blend):
    spec = ChunkSpec(T=50, W=20, rate_hz=30.0)
    ref = run_stream(spec, ExecutorConfig(blend="none"), 10.0, latency_s=0.1)
    r = run_stream(spec, ExecutorConfig(blend=blend), 10.0, latency_s=0.1)
    for run in (ref, r):
        v, _, _ = _fd(run.positions[:, 0], spec.dt)
        dv = np.linalg.norm(np.diff(v, axis=0), axis=-1)  # velocity change at tick 2..
        seam = run.seams[2:] & run.running[1:-1]
        run.dv_seam = dv[seam]
        run.dv_inner = np.median(dv[~run.seams[2:] & run.running[1:-1]])
    assert np.median(ref.dv_seam) > 5 * ref.dv_inner  # plain concatenation jumps
    assert np.max(r.dv_seam) < 0.25 * np.max(ref.dv_seam)
    assert np.median(r.dv_seam) < 2.0 * r.dv_inner


def test_ruckig_respects_acceleration_and_jerk_limits():
    spec = ChunkSpec(T=50, W=20, rate_hz=30.0)
    amax = (0.3, 0.3, 0.3, 0.6, 0.6, 0.6)
    jmax = (3.0, 3.0, 3.0, 6.0, 6.0, 6.0)
    cfg = ExecutorConfig(blend="ruckig", max_acceleration=amax, max_jerk=jmax)
    smooth = FlatPolicy(sigma_noise=0.0)
    r = run_stream(spec, cfg, 15.0, policy=smooth, latency_s=0.1)
    first = int(np.argmax(r.seams))
    _, a, j = _fd(r.positions[first - 3:, 0], spec.dt)
    assert r.executor.stats.seams >= 20
    assert np.abs(a).max(axis=0).max() <= amax[0] * 1.001
    assert np.abs(j).max(axis=0).max() <= jmax[0] * 1.001
    # the same stream without blending violates them (so this test can fail)
    loose = run_stream(spec, ExecutorConfig(blend="none"), 15.0, policy=smooth, latency_s=0.1)
    _, a2, j2 = _fd(loose.positions[first - 3:, 0], spec.dt)
    assert np.abs(j2).max() > 10 * jmax[0]


def test_interpolates_between_chunk_steps_at_higher_control_rate():
    ex = _executor("none", control_rate_hz=240.0)  # 8 ticks per chunk step
    h = ex.control_period
    for i in range(1, 9):
        ex.tick(i * h)
    chunk = np.zeros((SPEC.T, 7))
    chunk[:, 1] = 0.0002  # gentle enough that the limiter stays out of it at 240 Hz
    assert ex.submit(chunk, 8 * h, 8 * h).accepted
    ys = [ex.tick(i * h).targets["arm"].pose.position[1] for i in range(9, 9 + 40)]
    expect = HOME.position[1] + 0.0002 * (np.arange(1, 41) / 8.0)
    np.testing.assert_allclose(ys, expect, atol=1e-12)


def test_bimanual_chunk_drives_both_arms():
    spec = ChunkSpec(T=10, W=5, rate_hz=30.0, arms=("left", "right"))
    ex = _executor("ruckig", spec)
    chunk = np.zeros((10, 14))
    chunk[:, 0] = 0.001  # left moves +x
    chunk[:, 8] = -0.002  # right moves -y
    chunk[:, 13] = 1.0  # right gripper closes
    ex.tick(DT)
    assert ex.submit(chunk, DT, DT).accepted
    for i in range(2, 12):
        cmd = ex.tick(i * DT)
    left, right = cmd.targets["left"], cmd.targets["right"]
    assert left.pose.position[0] > HOME.position[0] + 0.005 and left.pose.position[1] == pytest.approx(0)
    assert right.pose.position[1] < -0.01 and right.pose.position[0] == pytest.approx(HOME.position[0])
    assert left.gripper == 0.0 and right.gripper == 1.0


def test_workspace_box_brakes_to_rest_at_the_edge():
    """Driving into the box top: the command brakes before it and reaches the edge at rest,
    within the limits, without the hard clip (which would be an instantaneous stop)."""
    ex = _executor("none", workspace_max=(0.9, 0.9, 0.36))
    chunk = np.zeros((SPEC.T, 7))
    chunk[:, 2] = 0.004  # up from z = 0.35
    ex.tick(DT)
    ex.submit(chunk, DT, DT)
    zs = np.array([ex.tick(i * DT).targets["arm"].pose.position[2] for i in range(2, 16)])
    assert zs.max() <= 0.36 and zs[-1] == pytest.approx(0.36, abs=1e-4)
    v = np.diff(zs) / DT
    assert abs(v[-1]) < 1e-6 and np.all(np.abs(np.diff(v)) / DT <= 8.0 * (1 + 1e-6))
    assert ex.stats.limit_hits["workspace_brake"] > 0 and ex.stats.limit_hits["workspace_clip"] == 0


def test_idle_before_reset_commands_nothing():
    ex = ChunkExecutor(SPEC, ExecutorConfig())
    cmd = ex.tick(0.1)
    assert cmd.state == "idle" and cmd.targets is None and not cmd.request_chunk
    assert ex.submit(np.zeros((10, 7)), 0.0, 0.1).reason == "not_running"
    with pytest.raises(RuntimeError, match="reset"):
        ex.start(0.0)
    with pytest.raises(ValueError, match="exactly the arms"):
        ex.reset({"left": HOME}, {"left": 0.0}, 0.0)


def test_measured_blend_start():
    ex = _executor("ruckig", blend_from="measured")
    ex.tick(DT)
    off = Pose(HOME.position + [0.0, 0.004, 0.0], HOME.quat_xyzw)
    ex.submit(np.zeros((SPEC.T, 7)), DT, DT)
    cmd = ex.tick(2 * DT, measured={"arm": off})
    # the transition starts at the measured pose and converges to the chunk (at rest at HOME)
    assert cmd.is_seam and cmd.targets["arm"].pose.position[1] > 0.003
    for i in range(3, 12):
        cmd = ex.tick(i * DT, measured={"arm": off})
    assert cmd.targets["arm"].pose.position[1] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("order", [("ruckig", "ensemble", "crossfade"), ("ensemble", "none", "hermite")])
def test_strategy_switch_at_run_time(order):
    spec = ChunkSpec(T=50, W=20, rate_hz=30.0)
    ex = ChunkExecutor(spec, ExecutorConfig(blend=order[0]))
    ex.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
    ex.start(0.0)
    pol, inflight, pos = FlatPolicy(), [], []
    for i in range(1, 300):
        now = i * spec.dt
        if i in (100, 200):
            ex.reconfigure(blend=order[i // 100], blend_steps=4)
        while inflight and inflight[0][0] <= now + 1e-9:
            _, st, k = inflight.pop(0)
            assert ex.submit(pol.chunk(k, st, spec), st, now).accepted
        cmd = ex.tick(now)
        if cmd.request_chunk:
            inflight.append((now + 0.1, now, len(inflight) + i))
        pos.append(cmd.targets["arm"].pose.position)
    assert ex.cfg.blend == order[2] and ex.stats.watchdog_stops == 0 and ex.state == "running"
    step = np.linalg.norm(np.diff(pos, axis=0), axis=-1)
    assert step.max() < 0.02  # no jump at the switches
    with pytest.raises(ValueError, match="cannot change at run time"):
        ex.reconfigure(control_rate_hz=250.0)
    with pytest.raises(ValueError, match="must be one of"):
        ex.reconfigure(blend="smooth")


def test_reconfigured_blend_steps_run_as_if_built_with_them():
    """``reconfigure(blend_steps=...)`` changes every use of the seam length (re-plans after
    the final limiter, the end-of-stream check): the commands equal, bit for bit, those of an
    executor built with that value (1 kHz, low velocity limits, so the limiter re-plans)."""
    from hermite_vla_ros.bench.fake_clock import fake_clock
    from hermite_vla_ros.bench.synthetic import FlatSource

    spec = ChunkSpec(T=50, W=20, rate_hz=30.0)
    cfg = ExecutorConfig(blend="ruckig", blend_steps=2, control_rate_hz=1000.0,
                         max_velocity=(0.05, 0.05, 0.05, 0.3, 0.3, 0.3))
    runs = []
    for built_with in (2, 8):
        ex = ChunkExecutor(spec, dataclasses.replace(cfg, blend_steps=built_with))
        ex.reconfigure(blend_steps=2)
        ex.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
        ex.start(0.0)
        ticks = fake_clock(ex, (i * 1e-3 for i in range(1, 1501)),
                           FlatSource(FlatPolicy(), spec, 0.1))
        runs.append((np.array([t.cmd.targets["arm"].pose.position for t in ticks]),
                     ex.stats.replans))
    assert runs[0][1] > 0  # the limiter re-planned: the seam length was used
    assert np.array_equal(runs[0][0], runs[1][0]) and runs[0][1] == runs[1][1]


def test_cubic_interpolation_is_exact_at_steps_and_smooth_between():
    chunk = np.zeros((SPEC.T, 7))
    chunk[:, 0] = 0.001 * (1 + np.sin(np.arange(SPEC.T)))  # varying per-step deltas
    acc = {}
    for interp in ("linear", "cubic"):
        ex = _executor("none", control_rate_hz=240.0, interpolation=interp)  # 8 ticks / step
        h = ex.control_period
        for i in range(1, 9):
            ex.tick(i * h)
        assert ex.submit(chunk, 8 * h, 8 * h).accepted
        xs = np.array([ex.tick(i * h).targets["arm"].pose.position[0] for i in range(9, 9 + 72)])
        steps = HOME.position[0] + np.cumsum(chunk[:, 0])
        np.testing.assert_allclose(xs[7::8], steps[:9], atol=1e-12)  # exact at every step time
        acc[interp] = np.abs(np.diff(xs, 2)[8:-8]).max() / h**2
        assert ex.stats.limit_hits["acceleration"] == 0
    assert acc["cubic"] < 0.3 * acc["linear"]  # no velocity staircase


def test_a_reset_pose_outside_the_box_is_held_inside_it():
    """A measured pose 5 mm past the box top (contact): the executor holds the nearest pose
    inside its box, so no command leaves the box (the limiter lets nothing farther out, but
    does not pull a hold in)."""
    ex = ChunkExecutor(SPEC, ExecutorConfig(workspace_max=(0.9, 0.9, 0.36)))
    outside = Pose(np.array([0.45, 0.0, 0.365]), HOME.quat_xyzw)
    ex.reset({"arm": outside}, {"arm": 0.0}, 0.0)
    ex.start(0.0)
    zs = [ex.tick(i * DT).targets["arm"].pose.position[2] for i in range(1, 10)]
    assert zs == [0.36] * 9
