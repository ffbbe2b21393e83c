"""The seam deviation bound (analysis/seam_bound.py): a feasible optimum, never above a blend
that meets the same limits, lower for a centred window; on a synthetic jumpy stream."""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.analysis import seam_window as SW
from hermite_vla_ros.analysis.seam_bound import deviation_bound

W, K, JUMP_M = 20, 6, 3e-3


def _stream(n_seams: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Constant velocity (0.5 mm/tick along x) with a small deterministic wiggle, and a 3 mm
    jump (alternating in y) at each handover: plain concatenation of disagreeing chunks."""
    n = W * (n_seams + 1)
    u = np.arange(n)
    pos = np.zeros((n, 3))
    pos[:, 0] = 5e-4 * u
    pos[:, 2] = 1e-4 * np.sin(1.3 * u)
    seams = np.arange(W, n, W)
    for j, s in enumerate(seams):
        pos[s:, 1] += JUMP_M * (1 if j % 2 == 0 else -1)
    return pos, seams


def _smoothstep_blend(pos: np.ndarray, seams: np.ndarray, k: int) -> np.ndarray:
    """A blend that starts at each handover: the jump faded out with a quintic smoothstep
    over k ticks (the old motion extrapolated by the jump's offset)."""
    out = pos.copy()
    for s in seams:
        err = pos[s - 1] + (pos[s - 1] - pos[s - 2]) - pos[s]
        for j in range(k):
            w = (j + 1) / (k + 1)
            out[s + j] = pos[s + j] + err * (1 - w * w * w * (10 - 15 * w + 6 * w * w))
    return out


def test_the_bound_is_feasible_and_below_a_blend_meeting_the_same_limits():
    pos, seams = _stream()
    blend = _smoothstep_blend(pos, seams, K)
    win = SW.windowed_seams(pos * 1e3, seams, K)
    m = float(np.median(win["interior"]))
    none_w = float(np.median(win["window_max"])) / m
    dd = np.r_[np.nan, np.nan, np.linalg.norm(np.diff(blend * 1e3, n=2, axis=0), axis=1)]
    first = max(dd[s] for s in seams)
    rest = max(np.nanmax(dd[s + 1:s + K + 2]) for s in seams)
    rho_max, share = 1.001 * first / m, 1.001 * rest / (none_w * m)
    bound = deviation_bound(pos, seams, K, rho_max=rho_max, window_share=share)
    assert bound.infeasible == 0 and bound.n_seams == len(seams)
    achieved = float(np.sqrt(np.mean(np.sum((blend - pos) ** 2, axis=1)))) * 1e3
    assert 0 < bound.rms_mm <= achieved, (bound.rms_mm, achieved)
    # the limits are what the blend itself used, so the bound is not far below it either
    assert bound.rms_mm > 0.3 * achieved


def test_a_centred_window_has_a_lower_bound_and_tight_limits_a_higher_one():
    pos, seams = _stream()
    start = deviation_bound(pos, seams, K, lead=0)
    centred = deviation_bound(pos, seams, K, lead=K // 2)
    loose = deviation_bound(pos, seams, K, lead=0, rho_max=3.0, window_share=0.6)
    assert centred.infeasible == 0 and start.infeasible == 0
    assert centred.rms_mm < 0.7 * start.rms_mm
    assert loose.rms_mm < start.rms_mm
    # a seam must start where the old motion goes: the first window tick carries the jump
    assert start.rms_mm > 1e3 * JUMP_M * np.sqrt(0.5 / W)


@pytest.mark.parametrize("k, lead", [(1, 0), (6, 6), (6, -1)])
def test_bad_window_or_lead_is_refused(k, lead):
    pos, seams = _stream(2)
    with pytest.raises(ValueError, match="deviation_bound"):
        deviation_bound(pos, seams, k, lead=lead)
