"""Section-6 metrics against signals with known answers."""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.analysis import metrics as M
from hermite_vla_ros.analysis.analyze import analyze
from vla_contracts.bags.reader import BagData, PoseSeries
from vla_contracts.bags.source import ReadNotes
from hermite_vla_ros.analysis.bag_synth import seam_stream


def _min_jerk_speed(duration: float, fs: float, amp: float = 0.3) -> np.ndarray:
    tau = np.arange(0.0, duration + 1e-12, 1.0 / fs) / duration
    return amp / duration * (30 * tau ** 2 - 60 * tau ** 3 + 30 * tau ** 4)


def test_jerk_of_cubic_polynomial_is_six_times_leading_coefficient():
    dt = 1 / 30
    t = np.arange(200) * dt
    coeff = np.array([0.7, -0.2, 0.05])  # m/s^3 per axis
    pos = coeff * t[:, None] ** 3 + np.array([0.1, 0.3, -0.2]) * t[:, None] ** 2 + 0.01 * t[:, None]
    j = M.jerk_per_step(pos)
    assert j.shape == (197,)
    np.testing.assert_allclose(j / dt ** 3, 6 * np.linalg.norm(coeff), rtol=1e-6)
    np.testing.assert_allclose(j, 6 * np.linalg.norm(coeff) * dt ** 3, rtol=1e-6)  # per step


def test_jerk_of_quadratic_is_zero_and_acceleration_constant():
    t = np.arange(100, dtype=float)
    pos = np.stack([0.001 * t ** 2, np.zeros_like(t), np.zeros_like(t)], axis=1)
    assert np.max(M.jerk_per_step(pos)) < 1e-12
    np.testing.assert_allclose(M.accel_per_step(pos), 0.002, rtol=1e-9)


@pytest.mark.parametrize("fs,duration", [(30.0, 1.0), (30.0, 2.5), (100.0, 1.0), (200.0, 0.8)])
def test_sparc_of_minimum_jerk_reach_in_published_range(fs, duration):
    # Balasubramanian et al. 2015: a single minimum-jerk submovement has SPARC ~ -1.4
    s = M.sparc(_min_jerk_speed(duration, fs), fs)
    assert -1.6 < s < -1.3


def test_sparc_more_negative_with_tremor_and_amplitude_invariant():
    fs = 100.0
    v = _min_jerk_speed(1.5, fs)
    t = np.arange(v.size) / fs
    tremor = v * (1.0 + 0.3 * np.sin(2 * np.pi * 6.0 * t))  # 6 Hz tremor during the reach
    assert M.sparc(tremor, fs) < M.sparc(v, fs) - 0.2
    assert M.sparc(5 * v, fs) == pytest.approx(M.sparc(v, fs), abs=1e-9)
    assert np.isnan(M.sparc(np.zeros(10), fs))


def _data(rec) -> BagData:
    series = PoseSeries(rec.tick_ns, rec.tick_ns, rec.cmd_pos,
                        np.tile([0, 0, 0, 1.0], (len(rec.tick_ns), 1)), "base")
    return BagData(path="<mem>", arm="arm", arms=["arm"], topics={}, command=series,
                   measured=None, seam_stamp_ns=rec.seam_ns, seam_log_ns=rec.seam_ns,
                   episodes=[], notes=ReadNotes())


@pytest.mark.parametrize("ratio", [2.0, 3.7, 8.0])
def test_rho_equals_injected_seam_ratio(ratio):
    m = analyze(_data(seam_stream(30, 10, 2e-4, ratio))).metrics
    assert m["rho"] == pytest.approx(ratio, rel=1e-6)
    assert m["n_seams"] == 29
    assert m["seam"]["median"] == pytest.approx(ratio * 2e-4, rel=1e-6)
    assert m["interior"]["median"] == pytest.approx(2e-4, rel=1e-6)


def test_rho_is_one_for_a_stream_without_seam_jumps():
    # one quadratic path cut into chunks every 10 ticks: handovers exist but do not jump
    t = np.arange(300, dtype=float)
    pos = np.stack([1e-5 * t ** 2, 2e-3 * t, np.full_like(t, 0.4)], axis=1)
    rec = seam_stream(30, 10, 2e-4, 1.0)
    rec.cmd_pos = pos
    m = analyze(_data(rec)).metrics
    assert m["rho"] == pytest.approx(1.0, rel=1e-6)
    assert m["n_seams"] == 29
    # and the continuous-ramp chunk stream with ratio 1
    assert analyze(_data(seam_stream(30, 10, 2e-4, 1.0))).metrics["rho"] == pytest.approx(1.0)


def test_no_recorded_seams_gives_undefined_rho():
    rec = seam_stream(10, 10, 2e-4, 4.0)
    rec.seam_ns = rec.seam_ns[:0]
    m = analyze(_data(rec)).metrics
    assert m["n_seams"] == 0 and m["rho"] is None
    assert m["interior"]["median"] is not None


def test_seam_steps_picks_handover_ticks():
    pos = np.zeros((8, 3))
    pos[:, 0] = [0, 1, 2, 3, 5, 7, 9, 11]  # delta jumps from 1 to 2 at tick 4
    seam, interior = M.seam_steps(pos, np.array([4]))
    np.testing.assert_allclose(seam, [1.0])
    np.testing.assert_allclose(interior, np.zeros(5))
    assert M.rho(seam, interior) == float("inf")
    assert M.rho(np.zeros(2), np.zeros(3)) == 1.0


def test_welch_psd_peaks_at_oscillation_frequency():
    dt = 1 / 30
    t = np.arange(900) * dt
    pos = np.stack([0.01 * np.sin(2 * np.pi * 3.0 * t), np.zeros_like(t), np.zeros_like(t)], 1)
    f, p = M.welch_psd(pos, dt, nperseg=128)
    assert abs(f[np.argmax(p)] - 3.0) < 30 / 128
    assert M.welch_psd(pos[:5], dt)[0].size == 0


def test_mann_whitney_two_sided():
    rng = np.random.default_rng(0)
    a, b = rng.normal(0, 1, 40), rng.normal(3, 1, 40)
    assert M.mann_whitney(a, b)["p"] < 1e-6
    assert M.mann_whitney(a, a)["p"] > 0.9
    assert np.isnan(M.mann_whitney(a, [])["p"])


def test_leading_hold_before_the_first_chunk_is_left_out():
    rec = seam_stream(20, 10, 2e-4, 3.0)
    hold = 30
    dt_ns = rec.dt_ns
    rec.cmd_pos = np.concatenate([np.repeat(rec.cmd_pos[:1], hold, axis=0), rec.cmd_pos])
    rec.tick_ns = rec.tick_ns[0] - dt_ns * hold + dt_ns * np.arange(len(rec.cmd_pos))
    m = analyze(_data(rec)).metrics
    assert m["episodes"][0]["leading_hold_ticks"] == hold - 2
    assert m["n_steps"] == 200 + 2
    assert m["interior"]["median"] == pytest.approx(2e-4, rel=1e-6)
    assert m["rho"] == pytest.approx(3.0, rel=1e-6)
