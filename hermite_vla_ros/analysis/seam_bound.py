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
variables, second-order-cone constraints), solved with scipy's SLSQP (no QP/SOCP solver such
as OSQP is installed, and SLSQP takes the quadratic constraints as they are). A handover where
SLSQP ends outside these constraints has *infeasible* targets: no window of ``k`` ticks between
the fixed ends meets them. Such a handover is bounded one step down instead:

1. the **least windowed seam** the executor's limits allow: minimise ``tau`` with
   ``dd_u^2 <= tau`` on every tick the window touches, the first included, under the
   per-axis velocity, acceleration and jerk limits, the per-tick step norm and the workspace
   box (:class:`KinematicLimits`, from the executor config);
2. the least sum of squared deviations at that windowed seam, under the same limits.

Which limit is active at step 1's optimum is reported (:data:`BINDING`): one of the
executor's, or ``window`` when none is and the ``k`` ticks between the fixed ends are what
stops a smoother seam. Every handover away from the stream's ends is then bounded, and
``rms_mm`` is over all ticks: a lower bound for blends that meet the targets at every
feasible seam and are as smooth as the limits allow at the others. A blend rougher at an
infeasible seam than its least windowed seam can deviate less there; a blend that changes
ticks outside its window is outside the model (its window's ends are not ``none``'s).

Each seam is bounded on its own; the targets are medians over seams, which a blend
could meet while breaking them at some seams. ``replay --bound`` prints the bound for a bag
per blend length and window placement (:data:`LEAD_MODES`), ``replay --sweep`` beside every
strategy. Units: positions m in, mm out; ``dd`` in mm/tick^2.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hermite_vla_ros.analysis import seam_window as SW


@dataclass(frozen=True)
class KinematicLimits:
    """The executor's limits on the commanded translation, in the units of the bound: mm and
    control ticks (``from_config`` converts an :class:`ExecutorConfig`).

    Attributes:
        velocity: per-axis largest ``|p_u - p_(u-1)|`` (mm/tick).
        acceleration: per-axis largest ``|p_u - 2 p_(u-1) + p_(u-2)|`` (mm/tick^2).
        jerk: per-axis largest third difference (mm/tick^3).
        step: largest per-tick translation norm (mm).
        box_min, box_max: the workspace box (mm).
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    step: float
    box_min: np.ndarray
    box_max: np.ndarray

    @classmethod
    def from_config(cls, cfg, dt: float) -> "KinematicLimits":
        """From an executor config (m, s) at control period ``dt`` (s)."""
        return cls(np.asarray(cfg.max_velocity[:3]) * 1e3 * dt,
                   np.asarray(cfg.max_acceleration[:3]) * 1e3 * dt ** 2,
                   np.asarray(cfg.max_jerk[:3]) * 1e3 * dt ** 3,
                   float(cfg.max_step_translation_m) * 1e3,
                   np.asarray(cfg.workspace_min, float) * 1e3,
                   np.asarray(cfg.workspace_max, float) * 1e3)


BINDING = ("velocity", "acceleration", "jerk", "step", "box", "window")
"""Labels of what sets an infeasible seam's least windowed seam: one of the executor's limits
(active at the optimum), or ``window`` when none is: the ``k`` ticks between the fixed ends
cannot take the handover more smoothly, whatever the limits."""


class _Window:
    """The ticks around one window: ``x`` (k, 3) mm replaces ticks ``s .. s+k-1`` of ``p``;
    up to three fixed ticks either side carry the differences that involve ``x``. Every
    difference is affine in ``x``: :meth:`diff` and the exact Jacobians come from the same
    matrices (:meth:`affine`), so the solver needs no finite differences."""

    def __init__(self, p: np.ndarray, s: int, k: int):
        self.lo, self.hi = max(s - 3, 0), min(s + k + 3, len(p))
        self.head, self.tail, self.ref = p[self.lo:s], p[s + k:self.hi], p[s:s + k]
        self.off, self.k = s - self.lo, k
        fixed = self.full(np.zeros((k, 3)))
        self._maps = {}
        for order in (1, 2, 3):
            d = np.diff(np.eye(self.hi - self.lo), n=order, axis=0)[self.rows(order)]
            self._maps[order] = (d[:, self.off:self.off + k], d @ fixed)
        self._jacs = {order: np.kron(a, np.eye(3)) for order, (a, _) in self._maps.items()}

    def full(self, x: np.ndarray) -> np.ndarray:
        return np.vstack([self.head, x.reshape(self.k, 3), self.tail])

    def rows(self, order: int) -> slice:
        """Rows of the ``order``-th difference of :meth:`full` that involve ``x``."""
        return slice(max(self.off - order, 0), self.off + self.k)

    def affine(self, order: int) -> tuple[np.ndarray, np.ndarray]:
        """``(A (r, k), b (r, 3))`` with :meth:`diff` ``= A @ x + b``."""
        return self._maps[order]

    def diff(self, x: np.ndarray, order: int) -> np.ndarray:
        a, b = self._maps[order]
        return a @ x.reshape(self.k, 3) + b

    def linear_jac(self, order: int) -> np.ndarray:
        """Jacobian (3r, 3k) of ``diff(x, order).ravel()`` with respect to ``x.ravel()``."""
        return self._jacs[order]

    def squares(self, x: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
        """Per row, ``||diff||^2`` (r,) and its Jacobian (r, 3k)."""
        a, _ = self._maps[order]
        d = self.diff(x, order)
        return np.einsum("ij,ij->i", d, d), 2.0 * (a[:, :, None] * d[:, None, :]).reshape(
            len(a), 3 * self.k)


_BIG = 1e9  # an infinite limit, as a finite number the solver can divide by


def _slack_values(win: _Window, x: np.ndarray, lim: KinematicLimits) -> dict[str, np.ndarray]:
    """Each executor limit's slack at ``x`` (>= 0 where met): divided by the limit for the
    rates (both signs) and the step, in mm for the box."""
    out = {}
    for name, order, bound in (("velocity", 1, lim.velocity), ("acceleration", 2,
                                lim.acceleration), ("jerk", 3, lim.jerk)):
        v = (win.diff(x, order) / np.minimum(bound, _BIG)).ravel()
        out[name] = np.r_[1 - v, 1 + v]
    d = win.diff(x, 1)
    out["step"] = 1 - np.einsum("ij,ij->i", d, d) / min(lim.step, _BIG) ** 2
    out["box"] = np.r_[x - np.tile(np.maximum(lim.box_min, -_BIG), win.k),
                       np.tile(np.minimum(lim.box_max, _BIG), win.k) - x]
    return out


def _slack_jacobians(win: _Window, lim: KinematicLimits, x: np.ndarray) -> np.ndarray:
    """Jacobian of the concatenated :func:`_slack_values` at ``x`` (rows in the same order);
    only the step's rows depend on ``x``, the others are the affine maps' constant parts."""
    rows = []
    for order, bound in ((1, lim.velocity), (2, lim.acceleration), (3, lim.jerk)):
        jac = win.linear_jac(order) * np.tile(1.0 / np.minimum(bound, _BIG),
                                              win.affine(order)[0].shape[0])[:, None]
        rows += [-jac, jac]
    rows.append(-win.squares(x, 1)[1] / min(lim.step, _BIG) ** 2)
    eye = np.eye(3 * win.k)
    return np.vstack(rows + [eye, -eye])


def _limited_seam(p: np.ndarray, s: int, k: int, lim: KinematicLimits
                  ) -> tuple[float, float, str, np.ndarray, bool]:
    """An infeasible seam: the least windowed seam (max ``dd`` over the ``k + 2`` ticks the
    window touches, mm/tick^2) that a window meeting the executor's limits can have, then the
    least sum of squared deviations (mm^2) at that windowed seam.

    Two SLSQP solves with exact Jacobians: minimise ``tau >= ||dd_u||^2``, then minimise the
    deviation with ``||dd_u||^2 <= tau* (1 + 1e-6)``; both under the limits (linear, and the
    step norm).

    Returns:
        ``(cost mm^2, least windowed seam mm/tick^2, binding label, window x (k, 3) mm,
        solved)``; ``solved`` False: the second solve lost the limits and the first one's
        window (feasible, not least-deviating) is returned.
    """
    from scipy.optimize import minimize

    win = _Window(p, s, k)
    n = 3 * k

    def dd2(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v, jac = win.squares(x, 2)
        return v[-(k + 2):], jac[-(k + 2):]

    def limits(x: np.ndarray) -> np.ndarray:
        return np.concatenate(list(_slack_values(win, x, lim).values()))

    def limits_jac(x: np.ndarray) -> np.ndarray:
        return _slack_jacobians(win, lim, x)

    def obj(x: np.ndarray) -> float:
        d = x.reshape(k, 3) - win.ref
        return float(np.einsum("ij,ij->", d, d))

    def tau_cons(y: np.ndarray) -> np.ndarray:
        return y[-1] - dd2(y[:-1])[0]

    def tau_jac(y: np.ndarray) -> np.ndarray:
        jac = dd2(y[:-1])[1]
        return np.hstack([-jac, np.ones((len(jac), 1))])

    x0 = win.ref.ravel().copy()
    y0 = np.r_[x0, dd2(x0)[0].max()]
    zero = np.zeros((len(limits(x0)), 1))  # the limits do not involve tau
    res = minimize(lambda y: y[-1], y0, jac=lambda y: np.r_[np.zeros(n), 1.0], method="SLSQP",
                   constraints=[{"type": "ineq", "fun": tau_cons, "jac": tau_jac},
                                {"type": "ineq", "fun": lambda y: limits(y[:-1]),
                                 "jac": lambda y: np.hstack([limits_jac(y[:-1]), zero])}],
                   options={"maxiter": 500, "ftol": 1e-14})
    xs = res.x[:-1]
    tau = float(dd2(xs)[0].max())
    slack = {name: float(v.min()) for name, v in _slack_values(win, xs, lim).items()}
    active = min(slack, key=slack.get)
    binding = active if slack[active] < 1e-4 else "window"
    cap = tau * (1 + 1e-6) + 1e-12
    res = minimize(obj, xs, jac=lambda x: 2.0 * (x.reshape(k, 3) - win.ref).ravel(),
                   method="SLSQP", options={"maxiter": 500, "ftol": 1e-12},
                   constraints=[{"type": "ineq", "fun": lambda x: cap - dd2(x)[0],
                                 "jac": lambda x: -dd2(x)[1]},
                                {"type": "ineq", "fun": limits, "jac": limits_jac}])
    ok = np.min(cap - dd2(res.x)[0]) >= -1e-6 * cap and limits(res.x).min() >= -1e-6
    x = res.x if ok else xs  # SLSQP lost feasibility: keep the least-windowed window
    return obj(x), float(np.sqrt(dd2(x)[0].max())), binding, x.reshape(k, 3), bool(ok)


@dataclass(frozen=True)
class SeamBound:
    """Result of :func:`deviation_bound`.

    Attributes:
        rms_mm: lower bound on the RMS deviation over all ticks of the stream (mm), every
            bounded handover counted: at the targets where they are feasible, at the least
            windowed seam the limits allow where they are not.
        per_seam_mm2: least sum of squared deviations per bounded handover (mm^2).
        n_seams: handovers bounded (the others are too close to the stream's ends).
        n_ticks: ticks the RMS is taken over.
        interior_mm: interior median ``m`` of the ``none`` stream (mm/step).
        none_windowed: ``none``'s windowed seam ratio over ``k`` ticks.
        first_limit_mm, window_limit_mm: the ``dd`` limits of the targets (mm/step).
        infeasible: handovers where no blend of the window meets both targets (SLSQP ended
            outside them); bounded at their least windowed seam instead.
        feasible: (n_seams,) bool, per bounded handover.
        least_windowed: (n_seams,) the bound blend's largest ``dd`` in each window, in
            interior medians (at most the targets where feasible).
        binding: (n_seams,) what sets it on infeasible handovers (:data:`BINDING`), ``""``
            on feasible ones.
        seam_ticks: (n_seams,) first tick of each bounded window.
        leads: (n_seams,) ticks of each bounded window before its handover.
        blend: (N, 3) the bound's own blend (m): the ``none`` stream with every bounded
            window replaced by its optimum.
        unsolved: infeasible handovers where the second solve lost the limits (their
            least-windowed window is counted instead; 0 when the solver behaved).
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
    feasible: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    least_windowed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    binding: tuple[str, ...] = ()
    seam_ticks: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    leads: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    blend: np.ndarray | None = None
    unsolved: int = 0

    def binding_counts(self) -> dict[str, int]:
        """Infeasible handovers per binding label (:data:`BINDING` order, zeros left out)."""
        return {b: n for b in BINDING if (n := self.binding.count(b))}


def _one_seam(pos: np.ndarray, s: int, k: int, first: float, window: float
              ) -> tuple[float, bool, np.ndarray]:
    """Least sum of squared deviations (mm^2) of a window of ``k`` ticks from ``s`` on, whether
    SLSQP ended inside the limits (the seam's targets are *feasible*), and the window (k, 3)."""
    from scipy.optimize import minimize  # lazy: scipy is heavy and only this tool needs it

    win = _Window(pos, s, k)
    ref = win.ref
    lim2 = np.full(k + 2, window ** 2)
    lim2[0] = min(first, window) ** 2

    def cons(x: np.ndarray) -> np.ndarray:
        return lim2 - win.squares(x, 2)[0]

    def cons_jac(x: np.ndarray) -> np.ndarray:
        return -win.squares(x, 2)[1]

    def obj(x: np.ndarray) -> float:
        d = x.reshape(k, 3) - ref
        return float(np.einsum("ij,ij->", d, d))

    def jac(x: np.ndarray) -> np.ndarray:
        return 2.0 * (x.reshape(k, 3) - ref).ravel()

    w = (np.arange(1, k + 1) / (k + 1))[:, None]  # start: a linear fade from the old motion
    ext = pos[s - 1] + np.arange(1, k + 1)[:, None] * (pos[s - 1] - pos[s - 2])
    x0 = ((1 - w) * ext + w * ref).ravel()
    res = minimize(obj, x0, jac=jac, constraints=[{"type": "ineq", "fun": cons,
                                                    "jac": cons_jac}],
                   method="SLSQP", options={"maxiter": 500, "ftol": 1e-12})
    ok = bool(np.min(cons(res.x)) >= -1e-6 * max(window ** 2, 1e-12))
    return float(obj(res.x)), ok, res.x.reshape(k, 3)


def deviation_bound(pos: np.ndarray, seam_idx: np.ndarray, k: int, *,
                    lead: int | np.ndarray = 0, rho_max: float = 1.1,
                    window_share: float = 1.0 / 3.0, tick_mask: np.ndarray | None = None,
                    limits: KinematicLimits | None = None,
                    rms_ticks: int | None = None) -> SeamBound:
    """Lower bound on the RMS deviation from the ``none`` stream ``pos`` (module docstring).

    Args:
        pos: (N, 3) commanded positions of the ``none`` stream (m), consecutive ticks.
        seam_idx: its handover ticks.
        k: blend window length (ticks, >= 2).
        lead: ticks of the window before each handover (0 <= lead < k): one for all, or one
            per entry of ``seam_idx`` (what each handover's chunk arrival allows).
        rho_max: allowed ``dd`` on the window's first tick, in interior medians.
        window_share: allowed ``dd`` elsewhere in the window, as a share of ``none``'s
            windowed seam.
        tick_mask: (N,) ticks that count for ``none``'s metrics (default all).
        limits: the executor's limits for handovers where the targets are infeasible (default:
            none, only the window's fixed ends bind there).
        rms_ticks: ticks the RMS is taken over (default: those of ``tick_mask``).

    Raises:
        ValueError: ``k < 2``, a lead outside ``[0, k)``, or no interior ticks.
    """
    if k < 2:
        raise ValueError(f"deviation_bound: window k must be >= 2 ticks, got {k}")
    seam_idx = np.asarray(seam_idx, dtype=np.int64)
    leads = np.broadcast_to(np.asarray(lead, dtype=np.int64), seam_idx.shape)
    if leads.size and not ((leads >= 0) & (leads < k)).all():
        raise ValueError(f"deviation_bound: lead must be in [0, k = {k}) ticks, got "
                         f"{lead if np.ndim(lead) == 0 else sorted(set(leads.tolist()))}")
    p = np.asarray(pos, dtype=np.float64) * 1e3
    w = SW.windowed_seams(p, seam_idx, k, tick_mask)
    if w["interior"].size == 0 or w["window_max"].size == 0:
        raise ValueError("deviation_bound: the stream has no interior ticks or no handovers")
    m = float(np.median(w["interior"]))
    none_w = float(np.median(w["window_max"])) / m
    first, window = rho_max * m, window_share * none_w * m
    if limits is None:
        inf = np.full(3, np.inf)
        limits = KinematicLimits(inf, inf, inf, np.inf, -inf, inf)  # only the ends bind
    mask = np.ones(len(p), bool) if tick_mask is None else np.asarray(tick_mask, bool)
    out = p.copy()
    costs, feas, least, binding, ticks, leads_used, unsolved = [], [], [], [], [], [], 0
    order = np.argsort(seam_idx, kind="stable")
    _, first_of = np.unique(seam_idx[order], return_index=True)
    for j in order[first_of]:
        s = int(seam_idx[j]) - int(leads[j])
        if s < 2 or s + k + 2 > len(p) or not mask[s - 2:s + k + 2].all():
            continue
        cost, ok, x = _one_seam(p, s, k, first, window)
        label = ""
        if not ok:
            cost, _, label, x, solved = _limited_seam(p, s, k, limits)
            unsolved += not solved
        out[s:s + k] = x
        dd = np.linalg.norm(np.diff(np.vstack([p[s - 2:s], x, p[s + k:s + k + 2]]), n=2,
                                    axis=0), axis=1)
        costs.append(cost)
        feas.append(ok)
        least.append(float(dd.max()) / m)
        binding.append(label)
        ticks.append(s)
        leads_used.append(int(leads[j]))
    per = np.asarray(costs)
    n = int(mask.sum()) if rms_ticks is None else int(rms_ticks)
    return SeamBound(float(np.sqrt(per.sum() / max(n, 1))), per, len(costs), n, m, none_w,
                     first, window, int(len(feas) - sum(feas)), np.asarray(feas, bool),
                     np.asarray(least), tuple(binding), np.asarray(ticks, np.int64),
                     np.asarray(leads_used, np.int64), out * 1e-3, unsolved)


def stream_leads(tick_ns: np.ndarray, seams: np.ndarray, arrival_ns: np.ndarray,
                 cap: int) -> np.ndarray:
    """Per handover the lead its chunk's arrival allows (ticks, ``0 .. cap``): the ticks from
    the first one at or after the latest chunk arrival before the handover up to it.

    Args:
        tick_ns: (N,) tick stamps (ns); seams: handover tick indices; arrival_ns: chunk
            arrival stamps on the same clock (ns); cap: the largest lead asked for.
    """
    arr = np.sort(np.asarray(arrival_ns, dtype=np.int64))
    out = np.zeros(len(seams), np.int64)
    for i, s in enumerate(np.asarray(seams, dtype=np.int64)):
        j = int(np.searchsorted(arr, tick_ns[s], side="right")) - 1
        if j >= 0:
            first = int(np.searchsorted(tick_ns, arr[j], side="left"))
            out[i] = min(max(int(s) - first, 0), cap)
    return out


LEAD_MODES = ("start", "stream", "centred")
"""Where a bound's windows sit: starting at the handover (lead 0, as the executor's blends
do), as early as each chunk's arrival allows (at most ``k // 2``), or centred (``k // 2``,
needs every chunk that early)."""


def stream_bound(none, k: int, lead_mode: str = "stream", *, cfg=None, **targets: float
                 ) -> SeamBound:
    """:func:`deviation_bound` of a ``none`` :class:`ReplayResult` over ``k``-tick windows
    placed as ``lead_mode`` says (:data:`LEAD_MODES`), with the executor limits of ``cfg``
    (default :class:`ExecutorConfig`) and the RMS over the replayed ticks (as ``replay
    --sweep`` takes its deviations). ``targets``: ``rho_max`` / ``window_share``.

    Raises:
        ValueError: an unknown ``lead_mode`` (lists the valid ones).
    """
    from hermite_vla_ros.analysis.arrivals import exec_time
    from hermite_vla_ros.executor.config import ExecutorConfig
    from vla_contracts.bags.episodes import match_seams

    if lead_mode not in LEAD_MODES:
        raise ValueError(f"lead mode {lead_mode!r} unknown; valid: {list(LEAD_MODES)}")
    cmd = none.data.command
    ns = np.asarray(cmd.stamp_ns)
    seams = match_seams(ns, np.asarray(none.data.seam_stamp_ns), [])
    period = float(np.median(np.diff(ns)))
    replayed = np.ones(len(ns), bool) if none.replayed is None else np.asarray(none.replayed, bool)
    mask = replayed.copy()
    mask[1:] &= np.diff(ns) < 1.5 * period  # the first tick after a gap (a new episode)
    # a step over the final limiter's per-tick translation is the reset onto a new episode's
    # first pose (the limiter passes none within an episode): no handover spans it
    cfg = cfg or ExecutorConfig()
    step = np.linalg.norm(np.diff(np.asarray(cmd.pos, np.float64), axis=0), axis=1)
    mask[1:] &= step <= cfg.max_step_translation_m * (1 + 1e-6)
    if lead_mode == "start":
        lead: int | np.ndarray = 0
    elif lead_mode == "centred":
        lead = k // 2
    else:
        arrival = exec_time(cmd, np.array([c.log_ns for c in none.data.chunks], np.int64))
        lead = stream_leads(ns, seams, arrival, k // 2)
    lim = KinematicLimits.from_config(cfg, period * 1e-9)
    return deviation_bound(cmd.pos, seams, k, lead=lead, tick_mask=mask, limits=lim,
                           rms_ticks=int(replayed.sum()), **targets)


def replay_bounds(bag: str, steps: tuple[int, ...] = (4, 5, 6, 8), *, config=None,
                  overrides: dict[str, str] | None = None, W: int | None = None,
                  arm: str | None = None, **targets: float) -> list[dict]:
    """:func:`stream_bound` of a bag's ``none`` replay for each window ``k`` in ``steps``
    (blend_steps at the bag's control rate) and each of :data:`LEAD_MODES`, every handover
    bounded. ``targets``: ``rho_max`` / ``window_share``.

    Raises:
        ReplayError, BagError: the bag cannot be replayed.
    """
    from hermite_vla_ros.analysis.replay import executor_config, replay

    over = dict(overrides or {})
    none = replay(bag, "none", arm=arm, config=config, overrides=over, W=W)
    ns = np.asarray(none.data.command.stamp_ns)
    rate = none.report["spec"]["rate_hz"]
    tick_rate = 1e9 / float(np.median(np.diff(ns)))
    cfg = executor_config(config, "none", over, tick_rate, rate)
    per_step = tick_rate / rate  # ticks per chunk step
    rows = []
    for b in steps:
        k = SW.window_ticks(b, per_step)
        for mode in LEAD_MODES:
            r = stream_bound(none, k, mode, cfg=cfg, **targets)
            rows.append(bound_row(r) | {"blend_steps": b, "k": k, "lead_mode": mode,
                                        "lead": float(np.median(r.leads)) if r.leads.size
                                        else 0.0})
    return rows


def bound_row(r: SeamBound) -> dict:
    """JSON-ready figures of one :class:`SeamBound`."""
    return {"bound_rms_mm": r.rms_mm, "n_seams": r.n_seams,
            "feasible_seams": int(r.feasible.sum()), "infeasible": r.infeasible,
            "binding": r.binding_counts(), "unsolved": r.unsolved,
            "none_windowed": r.none_windowed, "first_limit_mm": r.first_limit_mm,
            "window_limit_mm": r.window_limit_mm,
            "least_windowed_infeasible_median": float(np.median(
                r.least_windowed[~r.feasible])) if (~r.feasible).any() else None}
