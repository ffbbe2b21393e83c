"""Chunk executor safety: rejections with reasons, watchdog and stop, config validation."""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.config import ConfigError, flat_parameters, from_ros_parameters, load_config
from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.bench.synthetic import HOME, FlatPolicy, run_stream
from vla_contracts.chunk_spec import ChunkSpec

SPEC = ChunkSpec(T=10, W=5, K=2, rate_hz=30.0)
DT = SPEC.dt


@pytest.fixture
def ex() -> ChunkExecutor:
    e = ChunkExecutor(SPEC, ExecutorConfig(blend="ruckig"))
    e.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
    e.start(0.0)
    for i in range(1, 31):
        e.tick(i * DT)
    return e


def _good() -> np.ndarray:
    c = np.zeros((SPEC.T, 7))
    c[:, 0] = 0.001
    return c


def _bad(kind: str) -> np.ndarray:
    c = _good()
    if kind == "nan":
        c[3, 4] = np.nan
    elif kind == "inf":
        c[0, 1] = np.inf
    elif kind == "translation":
        c[5, 0:3] = [0.02, 0.01, 0.0]
    elif kind == "rotation":
        c[2, 5] = 0.2
    elif kind == "gripper":
        c[4, 6] = 1.5
    elif kind == "wrap":
        c[7, 3] = 2 * np.pi + 0.05  # ~0.05 rad as a rotation, a wild step as a command
    elif kind == "complex":
        return c + 0.01j
    return c


@pytest.mark.parametrize("chunk,reason,words", [
    (np.zeros((9, 7)), "bad_shape", "expected (T=10, D=7)"),
    (np.zeros((10, 14)), "bad_shape", "expected (T=10, D=7)"),
    ("not a chunk", "bad_shape", "numeric"),
    (_bad("nan"), "non_finite", "arm_dpitch"),
    (_bad("inf"), "non_finite", "must be finite"),
    (_bad("translation"), "delta_too_large", "max_step_translation_m"),
    (_bad("rotation"), "delta_too_large", "max_step_rotation_rad"),
    (_bad("gripper"), "gripper_out_of_range", "[0, 1]"),
    (_bad("wrap"), "delta_too_large", "multiples of 2 pi"),
    (_bad("complex"), "bad_shape", "allowed: real float or integer"),
    (_good().astype(object), "bad_shape", "dtype object"),
])
def test_malformed_chunks_rejected_nothing_executed(ex, chunk, reason, words):
    before = ex.tick(31 * DT).targets["arm"].pose.position
    res = ex.submit(chunk, 31 * DT, 31 * DT)
    assert not res.accepted and res.reason == reason and words in res.detail
    assert ex.stats.rejections[reason] == 1 and ex.stats.chunks_accepted == 0
    for i in range(32, 40):
        cmd = ex.tick(i * DT)
        assert cmd.chunk_seq == 0 and cmd.state == "holding"
        np.testing.assert_array_equal(cmd.targets["arm"].pose.position, before)


def test_timing_rejections(ex):
    now = 30 * DT
    r = ex.submit(_good(), now + 0.2, now)
    assert r.reason == "future_stamp" and "future_tolerance_s" in r.detail
    r = ex.submit(_good(), 0.05, now + 0.2)  # 1.15 s old (a negative stamp is bad_stamp)
    assert r.reason == "stale" and "max_chunk_age_s" in r.detail
    r = ex.submit(_good(), now - 9.5 * DT, now)  # 9 of 10 steps elapsed, need 2 left
    assert r.reason == "too_late" and "min_remaining_steps" in r.detail
    assert ex.submit(_good(), now - DT, now).accepted
    r = ex.submit(_good(), now - 2 * DT, now)
    assert r.reason == "out_of_order" and "waiting chunk" in r.detail
    ex.tick(31 * DT)  # the waiting chunk takes over
    r = ex.submit(_good(), now - DT, 31.5 * DT)
    assert r.reason == "older_than_current"
    counts = {k: v for k, v in ex.stats.rejections.items() if v}
    assert counts == {"future_stamp": 1, "stale": 1, "too_late": 1, "out_of_order": 1,
                      "older_than_current": 1}
    assert ex.diagnostics()["rejected.stale"] == "1"


def test_waiting_chunk_takes_over_after_W_steps_with_aligned_skip(ex):
    assert ex.submit(_good(), 30 * DT, 30 * DT).accepted
    ex.tick(31 * DT)
    # the next chunk is accepted early, but the running one keeps the arm for its W steps
    assert ex.submit(_good(), 31.5 * DT, 31.6 * DT).accepted
    for i in range(32, 36):
        assert not ex.tick(i * DT).is_seam
    cmd = ex.tick(36 * DT)
    assert cmd.is_seam and cmd.skipped_steps == 4  # steps due at 32.5 .. 35.5 dt


def test_chunk_too_late_at_takeover_is_discarded_and_replaced():
    e = ChunkExecutor(SPEC, ExecutorConfig(blend="none", min_remaining_steps=7))
    e.reset({"arm": HOME}, {"arm": 0.0}, 30 * DT)  # (the first tick one period later)
    e.start(30 * DT)
    assert e.submit(_good(), 30 * DT, 30 * DT).accepted
    ticks = {i: e.tick(i * DT) for i in range(31, 34)}
    assert ticks[33].request_chunk  # lead 0.12 s before the handover at tick 36
    res = e.submit(_good(), 31.5 * DT, 34 * DT)  # the answer: 2 steps elapsed, 8 left
    assert res.accepted and res.skipped_steps == 2  # at takeover (tick 36): 4 elapsed, 6 left
    ticks.update({i: e.tick(i * DT) for i in range(34, 40)})
    assert [ticks[i].chunk_seq for i in range(31, 40)] == [1] * 9  # it never ran
    assert e.stats.rejections["too_late"] == 1 and "at takeover" in e.stats.last_reject
    assert ticks[36].request_chunk  # a replacement is asked for at once


def test_newer_chunk_replaces_waiting_one(ex):
    assert ex.submit(_good(), 30 * DT, 30 * DT).accepted
    ex.tick(31 * DT)
    a = ex.submit(_good(), 31 * DT, 31.2 * DT)
    b = ex.submit(_good(), 32 * DT, 32.1 * DT)
    assert a.accepted and b.accepted and b.seq == a.seq + 1
    seqs = {ex.tick(i * DT).chunk_seq for i in range(33, 40)}
    assert a.seq not in seqs and b.seq in seqs


def _fd(p, h):
    v = np.diff(p, axis=0) / h
    a = np.diff(v, axis=0) / h
    return v, a, np.diff(a, axis=0) / h


def test_watchdog_stops_jerk_limited_to_rest_then_resumes():
    spec = ChunkSpec(T=50, W=20, rate_hz=30.0)
    cfg = ExecutorConfig(blend="ruckig", request_timeout_s=0.5)
    r = run_stream(spec, cfg, 6.0, policy=FlatPolicy(sigma_noise=0.0), latency_s=0.1,
                   max_chunks=3)
    ex = r.executor
    assert ex.stats.watchdog_stops == 1 and ex.state == "holding"
    p = r.positions[:, 0]
    _, a, j = _fd(p, spec.dt)
    moving = np.nonzero(r.running)[0]
    stop0 = moving[-1] + 1  # first tick of the deceleration
    stop_ticks = slice(stop0 - 3, stop0 + 20)
    assert np.abs(j[stop_ticks]).max() <= cfg.stop_max_jerk[0] * 1.001
    assert np.abs(a[stop_ticks]).max() <= cfg.stop_max_acceleration[0] * 1.001
    v_before = np.linalg.norm(p[stop0] - p[stop0 - 1]) / spec.dt
    assert v_before > 0.03  # it really was moving
    rest = p[stop0 + 20:]
    assert np.ptp(rest, axis=0).max() == 0.0  # at rest: exactly zero velocity, holding
    # it keeps asking for chunks while holding, and resumes smoothly when one comes
    now = r.times[-1]
    for k in range(1, 20):
        if ex.tick(now + k * spec.dt).request_chunk:
            break
    else:
        pytest.fail("no chunk request while holding after a watchdog stop")
    t = now + k * spec.dt
    assert ex.submit(FlatPolicy(sigma_noise=0.0).chunk(9, t, spec), t, t + 0.1).accepted
    ps = [ex.tick(t + i * spec.dt) for i in range(1, 30)]
    assert ps[3].state == "running"
    pos = np.concatenate([rest[-3:], [c.targets["arm"].pose.position for c in ps]])
    _, a2, j2 = _fd(pos, spec.dt)
    assert np.abs(a2).max() <= cfg.max_acceleration[0] and np.abs(j2).max() <= cfg.max_jerk[0]


def test_stop_request_decelerates_and_rejects_further_chunks():
    spec = ChunkSpec(T=50, W=20, rate_hz=30.0)
    cfg = ExecutorConfig(blend="none")
    r = run_stream(spec, cfg, 2.0, policy=FlatPolicy(sigma_noise=0.0))
    ex = r.executor
    t = r.times[-1]
    ex.stop(t)
    cmds = [ex.tick(t + i * spec.dt) for i in range(1, 40)]
    assert cmds[0].state == "stopping" and cmds[-1].state == "holding"
    assert not any(c.request_chunk for c in cmds)
    pos = np.concatenate([r.positions[-3:, 0], [c.targets["arm"].pose.position for c in cmds]])
    _, _, j = _fd(pos, spec.dt)
    assert np.abs(j).max() <= cfg.stop_max_jerk[0] * 1.001
    assert ex.submit(np.zeros((50, 7)), t + 1.0, t + 1.0).reason == "not_running"


@pytest.mark.parametrize("blend", ["none", "ruckig", "ensemble"])
def test_stop_while_holding_at_the_box_edge_does_not_move_the_command(blend):
    """Found by the stop property (a stream it generated when run after other test files): a
    reset pose on the box face is pulled inside on the first tick, the hold then stands
    still, and ``stop()`` planned a stop from that tick's finite differences, moving a held
    command again (8 um, 'stopping' after 'holding'). Holding, ``stop()`` stays holding."""
    import property_streams as ps
    from test_executor_properties import NOMINAL

    s = ps.Stream(blend=blend, T=3, W=1, rate_hz=10.0, control_rate_hz=0.0, blend_steps=1,
                  arms=("arm",), interpolation="cubic", start=((-0.9, 0.0, 0.0, 0.0, 0.0, 0.0),),
                  chunks=(ps.ChunkEvent(gap_s=0.0, latency_s=0.25, kind="random", seed=0),),
                  stop_at_s=0.25, switch=None, faults=())
    run = ps.run_stream(s, tail_s=ps._tail(s, NOMINAL))
    assert run.stopped_at is not None and not run.accepted_at
    assert [c.state for c in run.cmds].count("stopping") == 0, [c.state for c in run.cmds]
    assert not ps.stop_problems(run, NOMINAL)


def test_executor_config_validation_names_key_and_allowed_values():
    with pytest.raises(ConfigError, match=r"executor.blend = 'smooth': must be one of \['none', "
                                          r"'ruckig', 'hermite', 'crossfade', 'ensemble', 'centred'\]"):
        from_ros_parameters({"executor.blend": "smooth"})
    with pytest.raises(ConfigError, match="control_rate_hz"):
        from_ros_parameters({"executor.control_rate_hz": 500.0})
    with pytest.raises(ConfigError, match="max_jerk"):
        from_ros_parameters({"executor.max_jerk": [1.0, 1.0, 1.0, 1.0, 1.0, -1.0]})
    with pytest.raises(ConfigError, match="unknown key"):
        from_ros_parameters({"executor.blend_stepz": 3})
    with pytest.raises(ValueError, match="below the chunk rate"):
        ChunkExecutor(ChunkSpec(rate_hz=30.0), ExecutorConfig(control_rate_hz=20.0))


@pytest.mark.parametrize("platform", ["franka_sim", "bimanual_sim"])
def test_platform_configs_carry_executor_section(platform):
    cfg = load_config(platform)
    assert cfg.executor.blend == "centred" and cfg.executor.blend_steps >= 1
    again = from_ros_parameters(flat_parameters(cfg))
    assert again.executor == cfg.executor
    ChunkExecutor(cfg.chunk, cfg.executor)  # consistent with the chunk section
