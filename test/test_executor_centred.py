"""The ``centred`` seam (executor/seams/centred.py, executor/handover.py) on the real core:
two chunks that disagree in velocity, so plain concatenation jumps at the horizon end."""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.bench.synthetic import HOME
from vla_contracts.chunk_spec import ChunkSpec

SPEC = ChunkSpec(T=20, W=8, rate_hz=30.0)
DT = SPEC.dt
V1 = np.array([0.05, 0.0, 0.0])  # chunk 1 velocity (m/s)
V2 = np.array([0.05, 0.06, 0.0])  # chunk 2: 6 cm/s more along y


def _chunk(v: np.ndarray) -> np.ndarray:
    c = np.zeros((SPEC.T, 7))
    c[:, :3] = v * DT
    return c


def _run(blend: str, arrive: int = 6, n: int = 40) -> dict:
    """Tick at the chunk rate; chunk 1 answers the first request at once, chunk 2 (stamped at
    tick 5) arrives at tick ``arrive`` whatever was asked: both strategies get the same chunks."""
    ex = ChunkExecutor(SPEC, ExecutorConfig(blend=blend, blend_steps=6, latency_warmup_samples=0,
                                            latency_initial_s=0.05, request_margin_s=0.05))
    ex.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
    ex.start(0.0)
    pos, own, seams, requests = [], [], [], []
    for i in range(1, n):
        t = i * DT
        if i == arrive:
            assert ex.submit(_chunk(V2), 5 * DT, t).accepted
        cmd = ex.tick(t)
        pos.append(cmd.targets["arm"].pose.position.copy())
        u = ex.unblended(t)
        own.append(u.position[0].copy() if u is not None else np.full(3, np.nan))
        if cmd.is_seam:
            seams.append(i)
        if cmd.request_chunk:
            requests.append(i)
            if len(requests) == 1:
                assert ex.submit(_chunk(V1), t, t).accepted
    return {"pos": np.array(pos), "own": np.array(own), "seams": seams, "requests": requests}


def test_centred_takes_over_half_a_seam_early_and_asks_that_much_earlier():
    rk, cn = _run("ruckig"), _run("centred")
    # chunk 1 takes over at tick 2; W = 8 -> horizon end at tick 10; half of 6 steps = 3
    assert rk["seams"][:2] == [2, 10] and cn["seams"][:2] == [2, 7]
    # the request for chunk 2 (none comes): latency 0 (chunk 1 came at once) + margin 1.5
    # ticks before the horizon end, 3 ticks more for centred
    assert _run("ruckig", arrive=99)["requests"][1] == 9
    assert _run("centred", arrive=99)["requests"][1] == 6


def test_centred_halves_the_deviation_from_plain_concatenation_at_the_same_smoothness():
    rk, cn = _run("ruckig"), _run("centred")
    k = 10 - 1  # row of the horizon-end tick (ticks start at 1)
    jump = np.linalg.norm(rk["own"][k] - rk["own"][k - 1] - (rk["own"][k - 1] - rk["own"][k - 2]))
    assert jump > 8e-3  # plain concatenation jumps by 1 cm there
    dev_rk = np.linalg.norm(rk["pos"] - rk["own"], axis=1)
    dev_cn = np.linalg.norm(cn["pos"] - cn["own"], axis=1)
    assert dev_rk[k] > 0.8 * jump  # a seam that starts at the horizon end: the whole jump
    assert max(dev_cn[k - 1], dev_cn[k]) < 0.5 * jump  # centred: split, on both sides
    assert np.sqrt(np.nanmean(dev_cn ** 2)) < 0.5 * np.sqrt(np.nanmean(dev_rk ** 2))
    dd_cn = np.linalg.norm(np.diff(cn["pos"], n=2, axis=0), axis=1)
    dd_rk = np.linalg.norm(np.diff(rk["pos"], n=2, axis=0), axis=1)
    assert dd_cn.max() < 1.2 * dd_rk.max()  # no rougher than the ruckig seam
    # on the new chunk exactly once the bridge is over (5 steps from the takeover at tick 7)
    assert np.allclose(cn["pos"][12 - 1:24], cn["own"][12 - 1:24], atol=1e-12)
    # before the takeover both follow chunk 1 alone, and unblended() is chunk 1 until tick 10
    assert np.allclose(cn["pos"][:6 - 1], rk["pos"][:6 - 1], atol=1e-15)
    assert np.allclose(cn["own"][1:k], rk["own"][1:k], atol=1e-15)


def test_a_chunk_that_comes_too_late_to_centre_gets_the_ruckig_seam():
    rk, cn = _run("ruckig", arrive=11), _run("centred", arrive=11)
    assert cn["seams"][1] == rk["seams"][1] == 11  # after the horizon end: nothing to centre on
    np.testing.assert_array_equal(cn["pos"][: len(rk["pos"])], rk["pos"])


@pytest.mark.parametrize("rate", [30.0, 250.0])
def test_centred_commands_stay_within_the_limits(rate):
    cfg = ExecutorConfig(blend="centred", control_rate_hz=rate)
    ex = ChunkExecutor(SPEC, cfg)
    ex.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
    ex.start(0.0)
    h, pos, n_req = 1.0 / rate, [], 0
    for i in range(1, int(2.0 * rate)):
        cmd = ex.tick(i * h)
        pos.append(cmd.targets["arm"].pose.position.copy())
        if cmd.request_chunk:
            n_req += 1
            v = V1 if n_req % 2 else V2 + np.array([0.0, 0.0, 0.08])
            assert ex.submit(_chunk(v), i * h, i * h).accepted
    assert ex.stats.seams >= 3
    p = np.array(pos)
    vel = np.diff(p, axis=0) / h
    acc = np.diff(vel, axis=0) / h
    assert np.all(np.abs(vel) <= np.array(cfg.max_velocity[:3]) * (1 + 1e-6))
    assert np.all(np.abs(acc) <= np.array(cfg.max_acceleration[:3]) * (1 + 1e-6))
