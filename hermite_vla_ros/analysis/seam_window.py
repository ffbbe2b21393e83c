"""Windowed seam metrics: what a handover does over the ticks after it, not only at its first.

Per-handover ``rho`` (:func:`hermite_vla_ros.analysis.metrics.rho`, the paper's) looks at the
first tick of each new chunk only; a blend that moves the discontinuity into the following
ticks scores well while the jerk stays. These metrics look at a window of ``k`` ticks:

- **windowed seam** of one handover at tick ``t``: the largest ``||a_u - a_(u-1)||``
  (m/step, ``a_u = p_u - p_(u-1)``) for ``u`` in ``t .. t + k`` (the ``k`` ticks of a blend of
  length ``k`` plus the tick that lands on the new chunk, so a blend cannot push its step one
  tick past the window); ``k`` = the blend length in ticks. Reported as the median over
  handovers, and as that median's ratio to the **interior median** (the median of
  ``||a_u - a_(u-1)||`` over ticks in no window);
- **window jerk RMS**: RMS of the third difference ``||p_u - 3 p_(u-1) + 3 p_(u-2) - p_(u-3)||``
  over the window ticks (m/step^3; ``/ dt^3`` for m/s^3);
- **noise floor**: the same windowed maximum over the ``k + 1`` ticks just *before* each
  handover (the running chunk's own interior, clipped to ticks after the previous window),
  divided by the interior median: what a perfect blend could reach on this stream, since the
  largest of ``k + 1`` noisy interior values is above their median.

Inputs are commanded positions (N, 3) m at consecutive control ticks; numpy only.
"""
from __future__ import annotations

import numpy as np

__all__ = ["window_ticks", "windowed_seams"]


def window_ticks(blend_steps: int, ticks_per_step: float) -> int:
    """Window length ``k`` (ticks) of a blend of ``blend_steps`` chunk steps at
    ``ticks_per_step`` control ticks per chunk step (>= 1)."""
    return max(int(round(blend_steps * ticks_per_step)), 1)


def windowed_seams(pos: np.ndarray, seam_idx: np.ndarray, k: int,
                   tick_mask: np.ndarray | None = None) -> dict:
    """Windowed seam metrics of one contiguous stream (module docstring).

    Args:
        pos: (N, 3) commanded positions (m), one per tick.
        seam_idx: tick indices of handovers (first tick of each new chunk).
        k: window length in ticks (the blend length; >= 1).
        tick_mask: (N,) bool ticks that count (default all): a value at tick ``u`` counts
            when ticks ``u``, ``u - 1`` (and for the jerk ``u - 2``, ``u - 3``) are in it.

    Returns:
        ``{"window_max": (n_seams,) m/step per handover, "interior": values outside windows,
        "window_jerk": jerk values in windows (m/step^3), "floor_max": per-handover
        pre-window maxima, "k": k}``; handovers before tick 2 are dropped.

    Raises:
        ValueError: ``k < 1``.
    """
    if k < 1:
        raise ValueError(f"seam window k must be >= 1 tick, got {k}")
    pos = np.asarray(pos, dtype=np.float64)
    n = len(pos)
    out = {"window_max": np.zeros(0), "interior": np.zeros(0), "window_jerk": np.zeros(0),
           "floor_max": np.zeros(0), "k": int(k)}
    if n < 3:
        return out
    mask = np.ones(n, bool) if tick_mask is None else np.asarray(tick_mask, bool)
    dd = np.full(n, np.nan)  # dd[u] = ||a_u - a_(u-1)||, u >= 2
    dd[2:] = np.linalg.norm(np.diff(pos, n=2, axis=0), axis=1)
    ok2 = np.zeros(n, bool)
    ok2[2:] = mask[2:] & mask[1:-1] & mask[:-2]
    jerk = np.full(n, np.nan)
    ok3 = np.zeros(n, bool)
    if n >= 4:
        jerk[3:] = np.linalg.norm(np.diff(pos, n=3, axis=0), axis=1)
        ok3[3:] = ok2[3:] & mask[:-3]
    seams = np.unique(np.asarray(seam_idx, dtype=np.int64))
    seams = seams[(seams >= 2) & (seams < n)]
    in_win = np.zeros(n, bool)
    wmax, floor, wjerk = [], [], []
    prev_end = 0
    for s in seams:
        u = np.arange(s, min(s + k + 1, n))
        in_win[u] = True
        good = u[ok2[u]]
        if good.size:
            wmax.append(float(np.max(dd[good])))
        wjerk.extend(jerk[u[ok3[u]]].tolist())
        before = np.arange(max(s - k - 1, prev_end, 2), s)
        before = before[ok2[before]]
        if before.size:
            floor.append(float(np.max(dd[before])))
        prev_end = int(u[-1]) + 1
    interior = dd[ok2 & ~in_win]
    out.update(window_max=np.array(wmax), interior=interior, window_jerk=np.array(wjerk),
               floor_max=np.array(floor))
    return out


def summarise(raw: dict, dt: float) -> dict:
    """JSON-ready summary of (pooled) :func:`windowed_seams` output at control period ``dt``
    (s): ``windowed_seam`` (median m/step), ``windowed_rho`` (that / interior median),
    ``window_interior_median``, ``window_jerk_rms`` (m/step^3) and ``_si`` (m/s^3),
    ``noise_floor_rho``, ``k`` (ticks), ``n``."""
    wm, inner, wj, fl = (np.asarray(raw[x]) for x in ("window_max", "interior", "window_jerk",
                                                        "floor_max"))
    nan = float("nan")
    med_i = float(np.median(inner)) if inner.size else nan
    med_w = float(np.median(wm)) if wm.size else nan
    med_f = float(np.median(fl)) if fl.size else nan
    jr = float(np.sqrt(np.mean(wj ** 2))) if wj.size else nan

    def ratio(x: float) -> float:
        if not np.isfinite(x) or not np.isfinite(med_i):
            return nan
        if med_i == 0.0:
            return 1.0 if x == 0.0 else float("inf")
        return x / med_i

    return {"k": int(raw["k"]), "n": int(wm.size), "windowed_seam": med_w,
            "windowed_seam_max": float(wm.max()) if wm.size else nan,
            "window_interior_median": med_i, "windowed_rho": ratio(med_w),
            "window_jerk_rms": jr, "window_jerk_rms_si": jr / dt ** 3,
            "noise_floor_rho": ratio(med_f)}


def pool(raws: list[dict]) -> dict:
    """Concatenate several :func:`windowed_seams` outputs (same ``k``)."""
    if not raws:
        return {"window_max": np.zeros(0), "interior": np.zeros(0), "window_jerk": np.zeros(0),
                "floor_max": np.zeros(0), "k": 1}
    return {key: np.concatenate([np.asarray(r[key]) for r in raws])
            for key in ("window_max", "interior", "window_jerk", "floor_max")} | {
        "k": raws[0]["k"]}
