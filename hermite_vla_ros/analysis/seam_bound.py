"""Lower bound on a blend's deviation from the un-blended path at given seam smoothness.

What is the least RMS deviation from plain concatenation (``none``) that *any* blend can have
while every seam stays as smooth as asked? Per handover at tick ``s`` of the ``none`` stream,
a blend may change the ``k`` command positions of its window, ``p_(s-L) .. p_(s-L+k-1)``
(``L`` = ticks of the window placed before the handover, the *lead*: 0 for a blend that starts
at the handover, as the executor's do; ``k // 2`` for one centred on it, which needs the next
chunk ``L`` ticks early). The ticks before and after the window stay on the ``none`` stream.
It must keep, with ``dd_u = ||p_u - 2 p_(u-1) + p_(u-2)||`` (m/step, the quantity of
:mod:`hermite_vla_ros.analysis.seam_window`) and ``m`` = the interior median of ``dd`` of the
``none`` stream:

- ``dd`` at its first tick ``<= rho_max * m`` (per-handover ``rho``);
- ``dd`` at every other tick that the window touches ``<= window_share * W_none * m``, with
  ``W_none`` the ``none`` stream's windowed seam ratio over the same ``k``.

Minimising the sum of squared deviations is a small convex problem per handover (3k
variables, second-order-cone constraints), solved with scipy's SLSQP. Each seam is bounded on
its own, so the result is a lower bound for blends that meet the smoothness at *every* seam;
the targets are medians over seams, which a blend could meet while breaking them at
some seams. ``replay --bound`` prints it for a bag. Units: positions m in, mm out.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hermite_vla_ros.analysis import seam_window as SW


@dataclass(frozen=True)
class SeamBound:
    """Result of :func:`deviation_bound`.

    Attributes:
        rms_mm: lower bound on the RMS deviation over all ticks of the stream (mm).
        per_seam_mm2: least sum of squared deviations per bounded handover (mm^2).
        n_seams: handovers bounded (the others are too close to the stream's ends).
        n_ticks: ticks the RMS is taken over.
        interior_mm: interior median ``m`` of the ``none`` stream (mm/step).
        none_windowed: ``none``'s windowed seam ratio over ``k`` ticks.
        first_limit_mm, window_limit_mm: the ``dd`` limits used (mm/step).
        infeasible: handovers where the solver ended outside the constraints: no blend of
            this window meets the limits there (or SLSQP did not find one); they are left out
            of ``rms_mm``, which bounds the other handovers only.
    """

    rms_mm: float
    per_seam_mm2: np.ndarray
    n_seams: int
    n_ticks: int
    interior_mm: float
    none_windowed: float
    first_limit_mm: float
    window_limit_mm: float
    infeasible: int


def _one_seam(pos: np.ndarray, s: int, k: int, first: float, window: float) -> tuple[float, bool]:
    """Least sum of squared deviations (mm^2) of a window of ``k`` ticks from ``s`` on."""
    from scipy.optimize import minimize  # lazy: scipy is heavy and only this tool needs it

    ref = pos[s:s + k]
    head, tail = pos[s - 2:s], pos[s + k:s + k + 2]
    lim2 = np.full(k + 2, window ** 2)
    lim2[0] = min(first, window) ** 2

    def full(x: np.ndarray) -> np.ndarray:
        return np.vstack([head, x.reshape(k, 3), tail])

    def cons(x: np.ndarray) -> np.ndarray:
        d2 = np.diff(full(x), n=2, axis=0)
        return lim2 - np.einsum("ij,ij->i", d2, d2)

    def obj(x: np.ndarray) -> float:
        d = x.reshape(k, 3) - ref
        return float(np.einsum("ij,ij->", d, d))

    def jac(x: np.ndarray) -> np.ndarray:
        return 2.0 * (x.reshape(k, 3) - ref).ravel()

    w = (np.arange(1, k + 1) / (k + 1))[:, None]  # start: a linear fade from the old motion
    ext = pos[s - 1] + np.arange(1, k + 1)[:, None] * (pos[s - 1] - pos[s - 2])
    x0 = ((1 - w) * ext + w * ref).ravel()
    res = minimize(obj, x0, jac=jac, constraints=[{"type": "ineq", "fun": cons}],
                   method="SLSQP", options={"maxiter": 500, "ftol": 1e-12})
    ok = bool(np.min(cons(res.x)) >= -1e-6 * max(window ** 2, 1e-12))
    return float(obj(res.x)), ok


def deviation_bound(pos: np.ndarray, seam_idx: np.ndarray, k: int, *, lead: int = 0,
                    rho_max: float = 1.1, window_share: float = 1.0 / 3.0,
                    tick_mask: np.ndarray | None = None) -> SeamBound:
    """Lower bound on the RMS deviation from the ``none`` stream ``pos`` (module docstring).

    Args:
        pos: (N, 3) commanded positions of the ``none`` stream (m), consecutive ticks.
        seam_idx: its handover ticks.
        k: blend window length (ticks, >= 2).
        lead: ticks of the window before each handover (0 <= lead < k).
        rho_max: allowed ``dd`` on the window's first tick, in interior medians.
        window_share: allowed ``dd`` elsewhere in the window, as a share of ``none``'s
            windowed seam.
        tick_mask: (N,) ticks that count for ``none``'s metrics (default all).

    Raises:
        ValueError: ``k < 2``, a lead outside ``[0, k)``, or no interior ticks.
    """
    if k < 2:
        raise ValueError(f"deviation_bound: window k must be >= 2 ticks, got {k}")
    if not 0 <= lead < k:
        raise ValueError(f"deviation_bound: lead must be in [0, k = {k}) ticks, got {lead}")
    p = np.asarray(pos, dtype=np.float64) * 1e3
    w = SW.windowed_seams(p, seam_idx, k, tick_mask)
    if w["interior"].size == 0 or w["window_max"].size == 0:
        raise ValueError("deviation_bound: the stream has no interior ticks or no handovers")
    m = float(np.median(w["interior"]))
    none_w = float(np.median(w["window_max"])) / m
    first, window = rho_max * m, window_share * none_w * m
    mask = np.ones(len(p), bool) if tick_mask is None else np.asarray(tick_mask, bool)
    costs, bad = [], 0
    for s0 in np.unique(np.asarray(seam_idx, dtype=np.int64)):
        s = int(s0) - lead
        if s < 2 or s + k + 2 > len(p) or not mask[s - 2:s + k + 2].all():
            continue
        cost, ok = _one_seam(p, s, k, first, window)
        if ok:
            costs.append(cost)
        else:
            bad += 1
    per = np.asarray(costs)
    n = int(mask.sum())
    return SeamBound(float(np.sqrt(per.sum() / max(n, 1))), per, len(costs), n, m, none_w,
                     first, window, bad)


def replay_bounds(bag: str, steps: tuple[int, ...] = (4, 5, 6, 8), *, config=None,
                  overrides: dict[str, str] | None = None, W: int | None = None,
                  arm: str | None = None, **limits: float) -> list[dict]:
    """:func:`deviation_bound` of a bag's ``none`` replay for each window ``k`` in ``steps``
    (blend_steps at the bag's control rate), for a blend that starts at the handover (lead 0)
    and one centred on it (lead ``k // 2``). ``limits``: ``rho_max`` / ``window_share``.

    Raises:
        ReplayError, BagError: the bag cannot be replayed.
    """
    from hermite_vla_ros.analysis.replay import replay
    from vla_contracts.bags.episodes import match_seams

    none = replay(bag, "none", arm=arm, config=config, overrides=dict(overrides or {}), W=W)
    cmd = none.data.command
    ns = np.asarray(cmd.stamp_ns)
    seams = match_seams(ns, np.asarray(none.data.seam_stamp_ns), [])
    period = float(np.median(np.diff(ns)))
    mask = np.ones(len(ns), bool) if none.replayed is None else np.asarray(none.replayed, bool).copy()
    mask[1:] &= np.diff(ns) < 1.5 * period  # the first tick after a gap (a new episode)
    per_step = 1.0 / (none.report["spec"]["rate_hz"] * period * 1e-9)  # ticks per chunk step
    rows = []
    for b in steps:
        k = SW.window_ticks(b, per_step)
        for lead in (0, k // 2):
            r = deviation_bound(cmd.pos, seams, k, lead=lead, tick_mask=mask, **limits)
            rows.append({"blend_steps": b, "k": k, "lead": lead, "bound_rms_mm": r.rms_mm,
                         "n_seams": r.n_seams, "none_windowed": r.none_windowed,
                         "first_limit_mm": r.first_limit_mm, "window_limit_mm": r.window_limit_mm,
                         "infeasible": r.infeasible})
    return rows
