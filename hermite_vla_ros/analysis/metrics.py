"""Trajectory-quality metrics of docs/method.md section 6 on sampled EE translation.

All inputs are positions ``pos`` (N x 3, metres) sampled every ``dt`` seconds. "Per-step"
quantities use the control step as the time unit (a delta is metres per step, jerk is
metres per step^3); the SI value divides by ``dt**k`` for the k-th derivative.
"""
from __future__ import annotations

import math

import numpy as np

# scipy.signal / scipy.stats are imported inside welch_psd / mann_whitney: importing them takes
# seconds on a loaded machine (docs/bench/executor_core.md), and this module is on the executor
# node's import path (hermite_vla_ros.stack.episode), which needs only seam_steps / rho.

__all__ = ["deltas", "jerk_per_step", "accel_per_step", "speed", "sparc", "seam_steps",
           "summary", "rho", "welch_psd", "mann_whitney"]


def deltas(pos: np.ndarray) -> np.ndarray:
    """Per-step translation deltas ``a_t = p_t - p_{t-1}`` (N-1 x 3, m/step); row ``t-1``
    holds ``a_t``."""
    return np.diff(np.asarray(pos, dtype=np.float64), axis=0)


def jerk_per_step(pos: np.ndarray) -> np.ndarray:
    """Jerk magnitude ``||p_t - 3 p_{t-1} + 3 p_{t-2} - p_{t-3}||`` (N-3,), m/step^3.

    Third backward difference: exact for cubic polynomials (6 * leading coefficient, with
    time measured in steps). Divide by ``dt**3`` for m/s^3.
    """
    pos = np.asarray(pos, dtype=np.float64)
    if len(pos) < 4:
        return np.zeros(0)
    return np.linalg.norm(np.diff(pos, n=3, axis=0), axis=1)


def accel_per_step(pos: np.ndarray) -> np.ndarray:
    """Acceleration magnitude from the second difference (N-2,), m/step^2."""
    pos = np.asarray(pos, dtype=np.float64)
    if len(pos) < 3:
        return np.zeros(0)
    return np.linalg.norm(np.diff(pos, n=2, axis=0), axis=1)


def speed(pos: np.ndarray, dt: float) -> np.ndarray:
    """Translational speed ``||a_t|| / dt`` (N-1,), m/s."""
    return np.linalg.norm(deltas(pos), axis=1) / dt


def sparc(movement: np.ndarray, fs: float, padlevel: int = 4, fc: float = 10.0,
          amp_th: float = 0.05) -> float:
    """Spectral arc length (Balasubramanian, Melendez-Calderon, Roby-Brami, Burdet 2015).

    The speed profile's magnitude spectrum (zero-padded to ``2**(ceil(log2 N) + padlevel)``
    points, normalised to its maximum) is cut at ``fc`` Hz, then adaptively at the last
    frequency whose magnitude is still >= ``amp_th``; SPARC is minus the arc length of that
    curve with frequency normalised by the kept band. Less negative is smoother; a
    minimum-jerk reach gives about -1.40 (the paper's Fig. for a single submovement).

    Args:
        movement: speed profile (m/s), 1-D.
        fs: sampling rate, Hz.
        padlevel: zero-padding level.
        fc: maximum cut-off frequency, Hz.
        amp_th: adaptive amplitude threshold (fraction of the peak).

    Returns:
        SPARC (dimensionless, <= 0); NaN for fewer than 2 samples or a zero profile.
    """
    movement = np.asarray(movement, dtype=np.float64)
    if movement.size < 2 or not np.any(movement):
        return float("nan")
    nfft = int(2 ** (math.ceil(math.log2(movement.size)) + padlevel))
    f = np.arange(nfft) * (fs / nfft)
    mag = np.abs(np.fft.fft(movement, nfft))
    mag = mag / mag.max()
    keep = f <= fc
    f_sel, m_sel = f[keep], mag[keep]
    above = np.nonzero(m_sel >= amp_th)[0]
    f_sel = f_sel[above[0]:above[-1] + 1]
    m_sel = m_sel[above[0]:above[-1] + 1]
    if f_sel.size < 2:
        return 0.0
    df = np.diff(f_sel) / (f_sel[-1] - f_sel[0])
    return float(-np.sum(np.sqrt(df ** 2 + np.diff(m_sel) ** 2)))


def seam_steps(pos: np.ndarray, seam_idx: np.ndarray,
               tick_mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Delta discontinuity ``||a_t - a_{t-1}||`` (m/step) at seam and at interior steps.

    Args:
        pos: (N, 3) commanded positions, one per control tick.
        seam_idx: tick indices t of handovers (first tick taken from a new chunk).
        tick_mask: (N,) bool ticks to use (default all); the value at tick t is kept when
            ticks t and t - 1 are both in the mask.

    Returns:
        ``(seam_values, interior_values)``; seams at t < 2 (no previous delta) are dropped.
    """
    pos = np.asarray(pos, dtype=np.float64)
    if len(pos) < 3:
        return np.zeros(0), np.zeros(0)
    a = deltas(pos)
    dd = np.linalg.norm(np.diff(a, axis=0), axis=1)  # index j <-> tick t = j + 2
    is_seam = np.zeros(len(dd), dtype=bool)
    idx = np.asarray(seam_idx, dtype=np.int64) - 2
    is_seam[idx[(idx >= 0) & (idx < len(dd))]] = True
    if tick_mask is None:
        return dd[is_seam], dd[~is_seam]
    m = np.asarray(tick_mask, dtype=bool)
    keep = m[2:] & m[1:-1]
    return dd[is_seam & keep], dd[~is_seam & keep]


def summary(values: np.ndarray) -> dict[str, float]:
    """median, IQR (q75 - q25), q25, q75, mean, RMS, max and count (NaN when empty)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        nan = float("nan")
        return {"median": nan, "iqr": nan, "q25": nan, "q75": nan, "mean": nan, "rms": nan,
                "max": nan, "n": 0}
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "iqr": float(q75 - q25), "q25": float(q25),
            "q75": float(q75), "mean": float(v.mean()), "rms": float(np.sqrt(np.mean(v ** 2))),
            "max": float(v.max()), "n": int(v.size)}


def tail_summary(values) -> dict[str, float | int]:
    """p50, p99, max, mean and count of ``values`` (in their own unit; NaN when empty): the
    one percentile summary of benchmark timings and recorded latencies."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        nan = float("nan")
        return {"p50": nan, "p99": nan, "max": nan, "mean": nan, "n": 0}
    p50, p99 = np.percentile(v, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(v.max()),
            "mean": float(v.mean()), "n": int(v.size)}


def rho(seam_values: np.ndarray, interior_values: np.ndarray) -> float:
    """``median seam / median interior``; NaN without seams, inf for a zero interior median
    with non-zero seams, 1 when both are zero."""
    if len(seam_values) == 0 or len(interior_values) == 0:
        return float("nan")
    s, i = float(np.median(seam_values)), float(np.median(interior_values))
    if i == 0.0:
        return 1.0 if s == 0.0 else float("inf")
    return s / i


def welch_psd(pos: np.ndarray, dt: float, nperseg: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Welch PSD of EE acceleration, summed over x, y, z.

    Returns:
        ``(f, psd)``: frequencies (Hz) and power spectral density ((m/s^2)^2 / Hz); empty
        arrays for fewer than 8 acceleration samples.
    """
    pos = np.asarray(pos, dtype=np.float64)
    if len(pos) < 10:
        return np.zeros(0), np.zeros(0)
    from scipy import signal

    acc = np.diff(pos, n=2, axis=0) / dt ** 2
    f, p = signal.welch(acc, fs=1.0 / dt, nperseg=min(nperseg, len(acc)), axis=0)
    return f, p.sum(axis=1)


def mann_whitney(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Two-sided Mann-Whitney U test; ``{"u", "p", "n_a", "n_b"}`` (NaN when a sample is
    empty)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size == 0 or b.size == 0:
        return {"u": float("nan"), "p": float("nan"), "n_a": int(a.size), "n_b": int(b.size)}
    from scipy import stats

    res = stats.mannwhitneyu(a, b, alternative="two-sided")
    return {"u": float(res.statistic), "p": float(res.pvalue), "n_a": int(a.size),
            "n_b": int(b.size)}
