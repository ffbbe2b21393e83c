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


# --- every seam bounded: the least windowed seam where the targets are infeasible ------------

def _dd(pos_mm: np.ndarray) -> np.ndarray:
    """dd[u] = ||p_u - 2 p_(u-1) + p_(u-2)|| (NaN for u < 2)."""
    return np.r_[np.nan, np.nan, np.linalg.norm(np.diff(pos_mm, n=2, axis=0), axis=1)]


def _check_own_blend(bound, pos: np.ndarray, k: int) -> None:
    """The bound's own blend meets what it claims: the targets at feasible seams, its least
    windowed seam at the others, and it is the none stream outside the windows."""
    dd = _dd(bound.blend * 1e3)
    inside = np.zeros(len(pos), bool)
    for s, ok, least in zip(bound.seam_ticks, bound.feasible, bound.least_windowed):
        inside[s:s + k] = True
        win = dd[s:s + k + 2]
        if ok:
            assert win[0] <= bound.first_limit_mm * (1 + 1e-5) + 1e-9
            assert win.max() <= bound.window_limit_mm * (1 + 1e-5) + 1e-9
        assert win.max() == pytest.approx(least * bound.interior_mm, rel=1e-6)
    np.testing.assert_allclose(bound.blend[~inside], pos[~inside], rtol=0, atol=1e-15)
    dev = np.sum((bound.blend - pos) ** 2) * 1e6
    assert dev == pytest.approx(bound.per_seam_mm2.sum(), rel=1e-9, abs=1e-12)


def test_every_seam_is_bounded_and_infeasible_ones_at_their_least_windowed_seam():
    pos, seams = _stream()
    k = 2  # too short a window for a 3 mm jump at the default targets
    bound = deviation_bound(pos, seams, k)
    assert bound.n_seams == len(seams) and bound.infeasible == len(seams)
    assert bound.binding == ("window",) * len(seams) and bound.unsolved == 0
    # a window at or under the tighter target on every tick would have met both
    tight = min(bound.first_limit_mm, bound.window_limit_mm) / bound.interior_mm
    assert (bound.least_windowed > tight).all()
    _check_own_blend(bound, pos, k)
    # least: a smoothstep fade over the same window is rougher
    blend = _smoothstep_blend(pos, seams, k)
    dd = _dd(blend * 1e3)
    for s, least in zip(bound.seam_ticks, bound.least_windowed):
        assert least * bound.interior_mm <= dd[s:s + k + 2].max() * (1 + 1e-6)
    # and the seams that are feasible at a longer window keep today's problem
    mixed = deviation_bound(pos, seams, K)
    assert mixed.infeasible == 0 and mixed.binding == ("",) * len(seams)
    _check_own_blend(mixed, pos, K)


def test_an_executor_limit_that_binds_is_named_and_met_by_the_bound_blend():
    from hermite_vla_ros.analysis.seam_bound import KinematicLimits

    pos, seams = _stream()
    k = 2
    free = deviation_bound(pos, seams, k)
    inf3 = np.full(3, np.inf)
    # per-axis velocity above the stream's own outside the seams (0.5 mm/tick along x, 0.13
    # mm/tick of wiggle) and below the 1.5 mm/tick the free least-windowed blend takes in y
    v = np.array([0.6, 1.2, 0.6])
    lim = KinematicLimits(v, inf3, inf3, np.inf, -inf3, inf3)
    slow = deviation_bound(pos, seams, k, limits=lim)
    assert slow.binding == ("velocity",) * len(seams)
    assert (slow.least_windowed > free.least_windowed * 1.01).all()
    for s in slow.seam_ticks:
        step = np.abs(np.diff(slow.blend[s - 1:s + k + 1] * 1e3, axis=0))
        assert (step <= v * (1 + 1e-5)).all(), step.max(axis=0)
    _check_own_blend(slow, pos, k)
    box = KinematicLimits(inf3, inf3, inf3, np.inf, np.array([-np.inf, -1e3, -np.inf]),
                          np.array([np.inf, 1e3 * pos[:, 1].max() - 1.0, np.inf]))
    boxed = deviation_bound(pos, seams, k, limits=box)
    hit = [b for b, s in zip(boxed.binding, boxed.seam_ticks) if pos[s, 1] == pos[:, 1].max()]
    assert hit and set(hit) == {"box"}
    assert (boxed.blend[:, 1] * 1e3 <= 1e3 * pos[:, 1].max() - 1.0 + 1e-6)[
        np.concatenate([np.arange(s, s + k) for s in boxed.seam_ticks])].all()
