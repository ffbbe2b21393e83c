"""The final limiter's box braking: in plain floats, and its numpy reference (no ROS).

:mod:`hermite_vla_ros.executor.limiter` limits a translation DOF's next acceleration ``a'``
near a workspace wall to the largest grid value whose braking peak (jerk ``-J`` down to
``-A``, kept viable, simulated at the step ``h``) stays at or below the wall
(:func:`largest_viable_np` / :func:`peak_np`, numpy over the candidates: ~12 numpy calls
per simulated step, 250-2400 us a tick at 1 kHz). The float functions decide the same
thing per DOF with the same operations in the same order, so every candidate's verdict,
and hence every result, is the numpy one bit for bit (IEEE-754 ``+ - * /`` and ``sqrt``
are correctly rounded in numpy and in Python; :func:`mx` / :func:`mn` are ``np.maximum`` /
``np.minimum`` on non-NaN values, ties included; non-finite inputs go to numpy). Checked
against the numpy code in ``test/test_box_brake_f.py``. What makes them cheap:

- :func:`reach_f` is ``Limits.stopping_reach(h, speed)`` per DOF (same operations): a DOF
  outside it needs no braking (:func:`near_dofs`);
- :func:`largest_viable_f` tests the wish (the grid's top) first: when its peak stays
  inside, the result is the wish (numpy sets the grid's ends exactly, a row whose top is
  good keeps it through later rounds, rows are independent); otherwise it finds each
  round's largest good index by bisection where the verdict is provably monotone in
  ``a'`` (:func:`_last_good`), by a scan from the top elsewhere;
- :func:`brake_ok` simulates the jerk phase step by step (a few steps) and bounds the
  constant-deceleration phase (up to ``v / (A h)`` steps, ~125 at 1 kHz) in closed form
  with a rigorous floating-point error bound (:func:`_const_bracket`); only when the wall
  lies inside that bracket (~1e-11 m wide) does it simulate the phase step by step. The
  verdict is always the step-by-step one, never an approximation.

Units: positions m, velocities m/s, accelerations m/s^2, jerks m/s^3, the step ``h`` s; the
kinematic limits passed in are the limiter's shrunk ones (``SHRINK`` applied).
"""
from __future__ import annotations

import math

import numpy as np

GRID_T = (0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0)
"""``np.linspace(0.0, 1.0, 9)``: the grid's candidate fractions (exact; the test checks)."""

ROUNDS = 3
"""Refinement rounds of the grid search."""

MAX_SIM_STEPS = 100_000
"""The braking simulation's step cap."""

_U = 2.0 ** -53  # unit round-off of float64
_TINY = 1e-300  # per step: covers underflow in a product (absolute error <= 2^-1075)
_GRID = len(GRID_T)
BRACKET_SCALE = 1.0
"""Multiplies :func:`_const_bracket`'s margin (tests set it huge: every verdict then comes
from the step-by-step fallback)."""


def mx(a: float, b: float) -> float:
    """``np.maximum(a, b)`` for non-NaN floats (a tie gives ``b``, as numpy does)."""
    return a if a > b else b


def mn(a: float, b: float) -> float:
    """``np.minimum(a, b)`` for non-NaN floats (a tie gives ``b``)."""
    return a if a < b else b


def reach_f(speed: float, h: float, v: float, a: float, aa_j: float, k1: float,
            a2: float) -> float:
    """``Limits.stopping_reach(h, speed)`` (m) of one DOF with the same float operations:
    ``v, a`` the DOF's (unshrunk) velocity and acceleration limits, ``aa_j = a * a / j``,
    ``k1 = 2 * a / j``, ``a2 = 2 * a`` (constants of the limits); ``speed`` finite."""
    u = mn(abs(speed) + a * h, v)
    w = u + aa_j
    return u * h + w * (k1 + 2 * h) + w * w / a2 + 1e-6


def reach_coef(vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray, n: int
               ) -> list[tuple[tuple[float, ...], ...]]:
    """Per arm, per translation DOF the :func:`reach_f` constants ``(v, a, a * a / j,
    2 * a / j, 2 * a)`` of the (unshrunk, flat ``6n``) limits, as floats."""
    c = [(v, a, a * a / j, 2 * a / j, 2 * a) for v, a, j in zip(vmax.tolist(), amax.tolist(),
                                                               jmax.tolist())]
    return [tuple(c[6 * k:6 * k + 3]) for k in range(n)]


class Kin:
    """One DOF's braking constants at the step ``h`` (s): ``vm, am, jm`` the shrunk limits
    (m/s, m/s^2, m/s^3); ``fast`` when the viability bound never binds while moving up
    (``v >= 0``: the bound at ``v = 0`` is already below ``-am``; it only rises as ``v``
    falls, every rounded operation being monotone), which the closed form needs."""

    __slots__ = ("h", "hh", "vm", "am", "jm", "na", "jh", "c", "fast")

    def __init__(self, h: float, vm: float, am: float, jm: float) -> None:
        self.h, self.hh, self.vm, self.am, self.jm = h, h * h, vm, am, jm
        self.na, self.jh = -am, jm * h
        self.c = h * self.na  # the velocity step of the constant phase
        self.fast = _lo_v(0.0, self) <= self.na


def _lo_v(v: float, k: Kin) -> float:
    """``viability_bounds``' lower bound at velocity ``v`` (numpy's operations)."""
    return -k.jm * (math.sqrt(k.hh + 2.0 * mx(k.vm + v, 0.0) / k.jm) - k.h)


def peak_f(x: float, v: float, a: float, k: Kin) -> float:
    """:func:`peak_np` of one post-step state ``(x, v, a)``: the largest position reached
    while braking, simulated step by step (the reference of :func:`brake_ok`)."""
    return _simulate(x, v, a, x, 0, k, None)[0]


def brake_ok(x: float, v: float, a: float, k: Kin, wall: float) -> bool:
    """Whether :func:`peak_np` of the post-step state ``(x, v, a)`` is ``<= wall``: the
    step-by-step verdict, with the constant-deceleration phase bounded in closed form."""
    return _simulate(x, v, a, x, 0, k, wall)[1]


def _simulate(x: float, v: float, a: float, peak: float, steps: int, k: Kin,
              wall: float | None) -> tuple[float, bool]:
    """(peak, peak <= wall) of the braking from ``(x, v, a)``; with a ``wall`` the constant
    phase is first bracketed (the peak returned is then only meaningful as a verdict)."""
    h, na, jh, fast = k.h, k.na, k.jh, k.fast
    live = v > 0 or a > 0
    while live and steps < MAX_SIM_STEPS:
        if fast and v >= 0:
            inner = na
        else:
            inner = _lo_v(v, k)
            inner = na if na > inner else inner
        a_ = a - jh
        a = a_ if a_ > inner else inner
        v = v + h * a
        x = x + h * v
        peak = peak if peak > x else x
        steps += 1
        live = v > 0 or a > 0
        if wall is not None and live and fast and a == na:  # constant phase, v > 0
            br = _const_bracket(x, v, peak, steps, k)
            if br is not None:
                if br[1] <= wall:
                    return peak, True
                if br[0] > wall:
                    return peak, False
            peak = _simulate(x, v, a, peak, steps, k, None)[0]  # ambiguous: step by step
            return peak, peak <= wall
    return peak, wall is None or peak <= wall


def _const_bracket(x0: float, v0: float, p0: float, steps: int, k: Kin
                   ) -> tuple[float, float] | None:
    """Bounds ``(lo, hi)`` on the peak the step-by-step braking reaches from ``(x0, v0)``
    (``v0 > 0``, acceleration ``-A`` from now on, peak so far ``p0``), or None where the
    bound's assumptions fail (then the caller simulates).

    From here every step is ``v <- fl(v + c)``, ``x <- fl(x + fl(h v))`` with the constant
    ``c = fl(h (-A)) < 0`` (``fast``: the viability bound stays below ``-A`` while ``v > 0``),
    until the first ``v <= 0`` (step ``K``). Positions rise while ``v > 0``, so the peak is
    ``max(p0, x_{K-1})``. With unit round-off ``u``, ``W = max(v0, |c|)``, ``Kb`` an upper bound
    on ``K`` and ``X = 2 (|x0| + Kb h W)`` (bounds every ``|x|`` met, ``Kb u << 1``):

    - velocities: each step adds an error ``<= u W``, so ``|v_k - (v0 + k c)| <= k u W``;
    - positions: ``|x_m - S(m)| <= u m (m + 1) h W + u m X + m 2^-1075`` with
      ``S(m) = x0 + h (m v0 + c m (m + 1) / 2)`` (exact arithmetic);
    - the step count: with ``|c| > 2 Kb u W`` at most one velocity's sign can differ from the
      exact sequence, and that velocity is ``<= Kb u W`` in size, so ``x_{K-1}`` is within
      ``h Kb u W`` (plus the above) of ``S(m*)``, ``m* = ceil(v0 / |c|) - 1`` (the maximum of
      ``S`` over integers); ``q = fl(v0 / |c|)`` puts ``m*`` in ``{ceil(q) - 2 .. ceil(q)}``;
      the largest ``S`` evaluated there (each to ``5 u h W Kb (Kb + 3) / 2 + u X``) is within
      that of ``S(m*)``, so ``Kb = ceil(q) + 2``.

    Together ``|x_{K-1} - S_max| <= 4 u Kb (Kb + 3) h W + u (Kb + 1) X + 2 Kb 2^-1075``; the
    margin used is twice that and more (it also covers rounding of the bound's own
    arithmetic)."""
    c = k.c
    if not c < 0.0:
        return None
    q = v0 / -c
    if not q < 1e12:
        return None
    nq = math.ceil(q)
    kb = nq + 2
    w = mx(v0, -c)
    if steps + kb >= MAX_SIM_STEPS or not -c > 2.0 * kb * _U * w:
        return None
    h = k.h
    hw = h * w
    xb = 2.0 * (abs(x0) + kb * hw)
    s_max = -math.inf
    for m in (nq - 2, nq - 1, nq):
        if m >= 0:
            s = x0 + h * (m * v0 + c * (m * (m + 1) // 2))
            if s > s_max:
                s_max = s
    margin = BRACKET_SCALE * (8.0 * _U * (kb + 3) * (kb * hw + xb) + kb * _TINY)
    return mx(p0, s_max - margin), mx(p0, s_max + margin)


def largest_viable_f(x: float, v: float, lo: float, hi: float, wall: float, k: Kin) -> float:
    """Row of :func:`largest_viable_np` for one DOF (finite inputs): the largest ``a'`` on the
    grid search over ``[lo, hi]`` whose braking peak stays ``<= wall``, else ``lo``.

    Per round the numpy code keeps the largest good grid index; this finds the same index
    with fewer peaks (:func:`_last_good`). A good top (only possible in the first round:
    later rounds' top is the previous round's first bad value) ends the search, the later
    rounds leaving that row's result as it is."""
    h = k.h
    memo: dict[float, bool] = {}

    def good(cand: float) -> bool:
        g = memo.get(cand)  # -0.0 and 0.0 share an entry: both give the same verdict
        if g is None:
            vv = v + h * cand
            g = memo[cand] = brake_ok(x + h * vv, vv, cand, k, wall)
        return g

    best, a_lo, a_hi = lo, lo, hi
    top = len(GRID_T) - 1
    for _ in range(ROUNDS):
        d = a_hi - a_lo
        grid = [a_lo + d * t for t in GRID_T]
        grid[0], grid[top] = a_lo, a_hi
        # a_lo <= a_hi keeps the grid non-decreasing: fl(d t) and fl(a_lo + .) are monotone,
        # and a_lo + fl(0.875 d) < a_lo + D = a_hi (D the exact difference) rounds to <= a_hi
        monotone = 0.0 <= d < math.inf and _lo_v(mn(v + h * a_lo, 0.0), k) <= k.na
        i = _last_good(grid, good, monotone, memo.get(a_lo, False))
        if i == top:
            return mx(best, a_hi)
        if i >= 0:
            best = mx(best, grid[i])
        else:
            i = 0
        a_lo, a_hi = grid[i], grid[i + 1]
    return best


def _last_good(grid: list[float], good, monotone: bool, bottom_good: bool) -> int:
    """The largest index ``i`` of ``grid`` with ``good(grid[i])``, -1 if none.

    ``monotone``: the grid is non-decreasing and the viability bound at ``v_min = min(v',
    0)`` (``v'`` the smallest candidate's post-step velocity) is ``<= -A``. The simulation
    only steps from states with ``v > 0`` or ``a > 0`` (``a > 0`` raises ``v``; a state that
    fell to ``v <= 0`` has ``a < 0`` and stops), so every velocity it evaluates the bound at
    is ``>= v_min``, where the bound (non-increasing in ``v``: every rounded operation is
    monotone) is ``<= -A``. So each step is ``a <- max(a - J h, -A)``, ``v <- v + h a``,
    ``x <- x + h v``, monotone in the state, and the stop test (``v <= 0`` and ``a <= 0``)
    holds for a smaller state whenever it holds for a larger one: a larger candidate gives a
    componentwise larger state at every step, stops no earlier and peaks at least as high.
    The good values are then a prefix of the grid, and bisection finds its end; otherwise
    the grid is scanned from the top. ``bottom_good``: ``grid[0]`` is known to be good."""
    top = len(grid) - 1
    if good(grid[top]):
        return top
    if monotone:
        lo, hi = (0 if bottom_good else -1), top  # good(grid[lo]) (or lo = -1), not hi's
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if good(grid[mid]):
                lo = mid
            else:
                hi = mid
        return lo
    i = top - 1
    while i >= 0 and not good(grid[i]):
        i -= 1
    return i


def near_dofs(p0: list, walls: list, v0: list, h: float, coef: list
              ) -> list[tuple[int, int, float, float]] | None:
    """The translation DOFs within their exact braking reach of a wall, as
    ``(flat index in 6n, side (+1 upper / -1 lower), position m, wall m)``, upper sides first
    (``limiter._brake_for_box``'s order); None where a needed speed is not finite.

    Args:
        p0: per arm the position ``[x, y, z]`` (m).
        walls: per arm ``limiter._walls_f``'s row (upper walls, lower walls, reach at the
            velocity limit; m).
        v0: the last command's velocities, flat ``6n``.
        h: step (s).
        coef: per arm, per translation DOF the :func:`reach_f` constants
            ``(v, a, aa_j, k1, a2)``.
    """
    ups: list[tuple[int, int, float, float]] = []
    downs: list[tuple[int, int, float, float]] = []
    for arm, (pos, row, cf) in enumerate(zip(p0, walls, coef)):
        if (row[0] - pos[0] >= row[6] and row[1] - pos[1] >= row[7]
                and row[2] - pos[2] >= row[8] and pos[0] - row[3] >= row[6]
                and pos[1] - row[4] >= row[7] and pos[2] - row[5] >= row[8]):
            continue  # beyond the reach of any viable state (exact reach <= that)
        for d in range(3):
            i = 6 * arm + d
            s = v0[i]
            if not math.isfinite(s):
                return None
            r = reach_f(s, h, *cf[d])
            if row[d] - pos[d] < r:
                ups.append((i, 1, pos[d], row[d]))
            if pos[d] - row[3 + d] < r:
                downs.append((i, -1, pos[d], row[3 + d]))
    return ups + downs


def brake_for_box_f(near: list, v0: list, a_new: list, lo: list, hi: list, h: float,
                    kin: tuple) -> list[float] | None:
    """``limiter._brake_for_box``'s result (flat ``6n`` accelerations) for the DOFs in
    ``near`` (:func:`near_dofs`), in floats; None where an input is not finite (numpy
    decides). ``a_new`` is the interval-clamped wish, ``[lo, hi]`` the intervals, ``kin`` the
    shrunk limits ``(vmax, amax, jmax)`` (flat ``6n`` float lists)."""
    vmax, amax, jmax = kin
    out = list(a_new)
    for i, side, xk, wall in near:
        if not (math.isfinite(xk) and math.isfinite(lo[i]) and math.isfinite(hi[i])
                and math.isfinite(out[i])):
            return None
        k = Kin(h, vmax[i], amax[i], jmax[i])
        if side > 0:
            out[i] = largest_viable_f(xk, v0[i], lo[i], out[i], wall, k)
        else:
            out[i] = -largest_viable_f(-xk, -v0[i], -hi[i], -out[i], -wall, k)
    return out


# ------------------------------------- numpy: the reference, and the limiter's for any input
def viability_bounds(v: np.ndarray, h: float, vmax: np.ndarray, jmax: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Interval of ``a'`` (per DOF) for which ``v' = v + h a'`` is viable: ``v' + a'|a'|/(2J)``
    within ``[-vmax, vmax]``."""
    up = np.maximum(vmax - v, 0.0)
    dn = np.maximum(vmax + v, 0.0)
    hi = jmax * (np.sqrt(h * h + 2.0 * up / jmax) - h)
    lo = -jmax * (np.sqrt(h * h + 2.0 * dn / jmax) - h)
    return lo, hi


def peak_np(x: np.ndarray, v: np.ndarray, a: np.ndarray, h: float, lim: tuple) -> np.ndarray:
    """Largest position reached when braking (jerk ``-J`` down to ``-A``, kept viable) from
    the post-step state ``(x, v, a)`` (arrays of one shape) at step ``h``, until moving down."""
    vmax, amax, jmax = lim
    x, v, a = x.copy(), v.copy(), a.copy()
    peak = x.copy()
    live = (v > 0) | (a > 0)
    for _ in range(MAX_SIM_STEPS):
        if not live.any():
            break
        lo_v, _ = viability_bounds(v, h, vmax, jmax)
        a = np.where(live, np.maximum(a - jmax * h, np.maximum(-amax, lo_v)), a)
        v = np.where(live, v + h * a, v)
        x = np.where(live, x + h * v, x)
        peak = np.maximum(peak, x)
        live = live & ((v > 0) | (a > 0))
    return peak


def largest_viable_np(x: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                      wall: np.ndarray, h: float, lim: tuple) -> np.ndarray:
    """Largest ``a'`` in ``[lo, hi]`` (per DOF, arrays (m,)) whose braking peak stays <=
    ``wall``, to within ``(hi - lo) / (_GRID - 1)^ROUNDS``; ``lo`` (the strongest braking
    available, viable for a constant ``h``) where no grid value is."""
    m = x.size
    lim_k = tuple(np.repeat(z, _GRID) for z in lim)
    walls = np.repeat(wall, _GRID)

    def ok(cand: np.ndarray) -> np.ndarray:  # cand (m, _GRID) -> bool (m, _GRID)
        vv = v[:, None] + h * cand
        xx = x[:, None] + h * vv
        peak = peak_np(xx.ravel(), vv.ravel(), cand.ravel(), h, lim_k)
        return (peak <= walls).reshape(m, _GRID)

    best = lo.copy()
    a_lo, a_hi = lo.copy(), hi.copy()
    rows = np.arange(m)
    for _ in range(ROUNDS):
        grid = a_lo[:, None] + (a_hi - a_lo)[:, None] * np.linspace(0.0, 1.0, _GRID)
        grid[:, 0], grid[:, -1] = a_lo, a_hi  # the ends exactly (a viable wish passes unchanged)
        good = ok(grid)
        any_good = good.any(axis=1)
        k = np.where(any_good, _GRID - 1 - np.argmax(good[:, ::-1], axis=1), 0)
        best = np.where(any_good, np.maximum(best, grid[rows, k]), best)
        if good[:, -1].all():
            break
        nxt = np.minimum(k + 1, _GRID - 1)
        a_lo, a_hi = grid[rows, k], grid[rows, nxt]
    return best
