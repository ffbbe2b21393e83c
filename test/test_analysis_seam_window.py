"""Windowed seam metrics (hermite_vla_ros/analysis/seam_window.py): a blend that moves the
step change into the ticks after the handover scores well on per-handover rho but not on the
windowed seam; the jerk in the window and the noise floor are reported."""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.analysis import metrics as M
from hermite_vla_ros.analysis import seam_window as SW


def _stream(delay: int, n_seams: int = 6, spacing: int = 20, jump: float = 2e-3,
            noise: float = 1e-4, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 3): per-tick deltas with white noise, and at each handover a velocity
    step of ``jump`` m/tick that takes effect ``delay`` ticks after the handover tick."""
    rng = np.random.default_rng(seed)
    n = spacing * (n_seams + 1)
    d = np.tile([1e-3, 0.0, 0.0], (n, 1)) + rng.normal(0, noise, (n, 3))
    seams = np.arange(1, n_seams + 1) * spacing
    sign = 1.0
    for s in seams:
        d[s + delay:, 1] += sign * jump  # row t-1 of d is the delta a_t
        sign = -sign
    pos = np.vstack([np.zeros(3), np.cumsum(d, axis=0)])
    return pos, seams + 1  # a jump in delta row r shows at tick r + 1


def test_moving_the_step_past_the_first_tick_is_caught():
    honest, seams = _stream(delay=0)
    gamed, _ = _stream(delay=2)
    rho = {k: M.rho(*M.seam_steps(p, seams)) for k, p in (("honest", honest), ("gamed", gamed))}
    win = {k: SW.summarise(SW.windowed_seams(p, seams, 5), 1 / 30)
           for k, p in (("honest", honest), ("gamed", gamed))}
    assert rho["honest"] > 5 and rho["gamed"] < 2  # rho is fooled by the delay
    assert win["gamed"]["windowed_rho"] > 5  # the window is not
    assert win["gamed"]["windowed_rho"] == pytest.approx(win["honest"]["windowed_rho"], rel=0.3)
    # a delay past the window is caught too (k + 1 ticks: the landing tick counts)
    late, _ = _stream(delay=5)
    assert SW.summarise(SW.windowed_seams(late, seams, 5), 1 / 30)["windowed_rho"] > 5


def test_window_jerk_and_noise_floor():
    pos, seams = _stream(delay=0)
    smooth, _ = _stream(delay=0, jump=0.0)
    s_jump = SW.summarise(SW.windowed_seams(pos, seams, 4), 0.01)
    s_none = SW.summarise(SW.windowed_seams(smooth, seams, 4), 0.01)
    assert s_jump["window_jerk_rms"] > 2.5 * s_none["window_jerk_rms"]
    assert s_jump["window_jerk_rms_si"] == pytest.approx(s_jump["window_jerk_rms"] / 0.01 ** 3)
    # without seams the window max is just the largest of k + 1 noise values: the floor
    assert 1.0 < s_none["windowed_rho"] < 4.0
    assert s_none["noise_floor_rho"] == pytest.approx(s_none["windowed_rho"], rel=0.5)
    assert s_jump["k"] == 4 and s_jump["n"] == len(seams)


def test_window_bad_input_and_edges():
    with pytest.raises(ValueError, match="k must be >= 1"):
        SW.windowed_seams(np.zeros((10, 3)), np.array([3]), 0)
    out = SW.summarise(SW.windowed_seams(np.zeros((2, 3)), np.array([1]), 3), 0.1)
    assert out["n"] == 0 and np.isnan(out["windowed_rho"])
    assert SW.window_ticks(5, 1.0) == 5 and SW.window_ticks(5, 1000 / 30) == 167
    assert SW.window_ticks(1, 0.1) == 1
