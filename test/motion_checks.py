"""Limit checks of a stream of EE commands (numpy only, no ROS): the executor's guarantee.

Shared by the executor property tests and the fault-injection suite (which feeds it the
commands seen on a ROS topic). Units: positions m, times s, quaternions unit ``x, y, z, w``;
limits per axis ``(x, y, z, roll, pitch, yaw)`` as in ``ExecutorConfig``: translation m/s,
m/s^2, m/s^3; rotation rad/s, rad/s^2, rad/s^3.

What is checked, for commands ``k`` at their stamps ``t_k`` (per arm, per axis), is what the
arm sees: Newton divided differences on the stamps,

- velocity ``v_k = f[t_{k-1}, t_k] = (p_k - p_{k-1}) / (t_k - t_{k-1})``; rotation: angular
  velocity ``w_k = rotvec(q_k * q_{k-1}^-1) / (t_k - t_{k-1})`` (base-frame components,
  checked against the ``roll, pitch, yaw`` entries of the limits), whose divided differences
  are those of the accumulated rotation vector;
- acceleration ``a_k = 2 f[t_{k-2}, t_{k-1}, t_k] = 2 (v_k - v_{k-1}) / (t_k - t_{k-2})``;
- jerk ``j_k = 6 f[t_{k-3}, ..., t_k] = 3 (a_k - a_{k-1}) / (t_k - t_{k-3})``.

By the mean-value theorem for divided differences (``n! f[t_0..t_n] = f^(n)(xi)`` for some
``xi`` in ``[t_0, t_n]``, or a weighted mean of ``f^(n)`` when that is only piecewise
continuous), these are bounded by the continuous-time bounds for *any* sampling of a
trajectory that respects them: jitter, late and early ticks. On an exact period they are the
backward differences ``(v_k - v_{k-1}) / h`` and ``(a_k - a_{k-1}) / h``; differencing over
the last interval only reads up to 1.25x the limit under jitter for a trajectory that keeps it.
``|x| <= limit * (1 + rel_tol) + abs_tol + r``, where ``r`` is what moving each command by
``POS_TOL`` (1e-12 m or rad, floating-point round-off) can change the difference:
``n! * POS_TOL * sum_i 1 / prod_{j != i} |t_i - t_j|`` for the ``n + 1`` stamps of the window
(negligible at regular ticks, e.g. 0.008 m/s^3 on the jerk at 1 kHz; large only for windows of
ticks microseconds apart, where no position in floating point resolves a jerk).

- **Segments**: with ``period`` and ``late_tick_factor`` given, a step longer than
  ``late_tick_factor * period`` (``LATE_TOL`` relative slack) is a late tick: the driver held
  the previous command over the gap, so a new segment starts at that sample. The sample must
  repeat the held command (to ``abs_tol``: ``resume``, else the arm would see a step), and
  the differences restart from rest there.
- ``from_rest``: the first segment starts at rest (``v = a = 0`` there, e.g. the reset pose);
  a rest start is modelled as the first sample held at two earlier instants spaced like the
  first step, so sample 1 already gets a velocity, acceleration and jerk. Otherwise velocity
  starts at sample 1, acceleration at 2 and jerk at 3.
- ``h == 0`` (a repeated tick) must repeat the previous command exactly (``repeat``), and is
  left out of the differences; ``h < 0`` is a ``time`` violation (the stamps must be
  monotonic) and the sample is left out too.
- positions inside the box ``[box_min, box_max]`` (``workspace``, +-abs_tol), grippers in
  ``[0, 1]`` (``gripper``), every value finite (``finite``).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vla_contracts.rotations import rel_rotvec

AXES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
QUANTITIES: tuple[str, ...] = ("velocity", "acceleration", "jerk", "workspace", "gripper",
                               "repeat", "time", "finite", "resume")
REL_TOL = 1e-6
ABS_TOL = 1e-9
LATE_TOL = 1e-6
"""Relative slack on ``late_tick_factor * period``, as the executor's (a step of exactly that
many periods rounds either way)."""
POS_TOL = 1e-12
"""Round-off of a commanded position (m) or rotation (rad) the differences are judged with."""


@dataclass(frozen=True)
class Limits:
    """Per-axis limits ``(x, y, z, roll, pitch, yaw)`` and the position box (m).

    ``stop_acceleration`` / ``stop_jerk`` are only used by :func:`stop_time_bound`.
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray
    stop_acceleration: np.ndarray | None = None
    stop_jerk: np.ndarray | None = None

    @classmethod
    def from_config(cls, cfg: object) -> "Limits":
        """From an object with ``ExecutorConfig``'s limit fields (``max_velocity``, ...)."""
        f = lambda name: np.asarray(getattr(cfg, name), float)  # noqa: E731
        return cls(f("max_velocity"), f("max_acceleration"), f("max_jerk"), f("workspace_min"),
                   f("workspace_max"), f("stop_max_acceleration"), f("stop_max_jerk"))


@dataclass(frozen=True)
class Violation:
    """One failed check: sample index ``tick`` (in the checked arrays), its time (s), the arm,
    the axis (one of :data:`AXES`, or ``""``), the quantity (one of :data:`QUANTITIES`), the
    offending value and the limit it broke (same units)."""

    tick: int
    time: float
    arm: str
    axis: str
    quantity: str
    value: float
    limit: float

    def __str__(self) -> str:
        return (f"tick {self.tick} (t={self.time:.6f} s) arm {self.arm!r} {self.quantity}"
                f"{'[' + self.axis + ']' if self.axis else ''} = {self.value:.6g}, "
                f"limit {self.limit:.6g}")


def check_commands(times: np.ndarray, positions: np.ndarray, quats: np.ndarray,
                   limits: Limits, grippers: np.ndarray | None = None,
                   arms: Sequence[str] | None = None, from_rest: bool = True,
                   rel_tol: float = REL_TOL, abs_tol: float = ABS_TOL,
                   period: float | None = None,
                   late_tick_factor: float | None = None) -> list[Violation]:
    """All limit violations of a command stream (see the module docstring).

    Args:
        times: (K,) command stamps (s): the clock the arm lives in.
        positions: (K, n, 3) positions (m) of n arms.
        quats: (K, n, 4) orientations (unit xyzw; sign-insensitive).
        limits: velocity/acceleration/jerk (6,) each and the box (3,) each.
        grippers: optional (K, n) gripper commands (checked in [0, 1]).
        arms: n arm names for the report (default ``arm0, arm1, ...``).
        from_rest: sample 0 is at rest (v = a = 0).
        period: nominal control period (s); with ``late_tick_factor``, a longer step than
            their product starts a new segment (module docstring).
        late_tick_factor: see ``period`` (``executor.late_tick_factor``).

    Raises:
        ValueError: the array shapes do not agree, or only one of ``period`` /
            ``late_tick_factor`` is given.
    """
    t = np.asarray(times, float)
    p = np.asarray(positions, float)
    q = np.asarray(quats, float)
    if p.ndim != 3 or p.shape[2] != 3 or q.shape != p.shape[:2] + (4,) or t.shape != p.shape[:1]:
        raise ValueError(f"expected times (K,), positions (K, n, 3), quats (K, n, 4); got "
                         f"{t.shape}, {p.shape}, {q.shape}")
    if (period is None) != (late_tick_factor is None):
        raise ValueError("period and late_tick_factor go together (both or neither)")
    n = p.shape[1]
    names = list(arms) if arms is not None else [f"arm{i}" for i in range(n)]
    if len(names) != n:
        raise ValueError(f"{len(names)} arm names for {n} arms")
    g = None if grippers is None else np.asarray(grippers, float).reshape(len(t), n)
    lim = [np.asarray(x, float) for x in (limits.velocity, limits.acceleration, limits.jerk)]
    lo, hi = np.asarray(limits.box_min, float), np.asarray(limits.box_max, float)
    out: list[Violation] = []

    def add(ks: np.ndarray, values: np.ndarray, slack: np.ndarray, quantity: str,
            limit: np.ndarray) -> None:
        """Violations where ``values`` (K', n, m) exceed ``limit`` (m,) at samples ``ks``
        (``slack`` (K',): the round-off allowance of each window)."""
        bound = limit * (1 + rel_tol) + abs_tol + slack[:, None, None]
        for r, i, ax in np.argwhere(np.abs(values) > bound):
            out.append(Violation(int(ks[r]), float(t[ks[r]]), names[i], AXES[ax], quantity,
                                 float(values[r, i, ax]), float(limit[ax])))

    def step(k: int, j: int) -> float:
        """The largest change from sample j to sample k (m or rad)."""
        return max(float(np.max(np.abs(p[k] - p[j]))),
                   float(np.max(np.abs(rel_rotvec(q[k], q[j])))))

    finite = np.isfinite(t) & np.isfinite(p).all(axis=(1, 2)) & np.isfinite(q).all(axis=(1, 2))
    for k in np.flatnonzero(~finite):
        out.append(Violation(int(k), float(t[k]), "", "", "finite", float("nan"), 0.0))
    ok = np.flatnonzero(finite)
    for r, i, ax in np.argwhere((p[ok] < lo - abs_tol) | (p[ok] > hi + abs_tol)):
        x = float(p[ok[r], i, ax])
        out.append(Violation(int(ok[r]), float(t[ok[r]]), names[i], AXES[ax], "workspace", x,
                             float(lo[ax] if x < lo[ax] else hi[ax])))
    if g is not None:
        for r, i in np.argwhere((g[ok] < -abs_tol) | (g[ok] > 1 + abs_tol)):
            x = float(g[ok[r], i])
            out.append(Violation(int(ok[r]), float(t[ok[r]]), names[i], "", "gripper", x,
                                 float(x > 0)))
    late = np.inf if period is None else float(period) * float(late_tick_factor) * (1 + LATE_TOL)
    segments: list[list[int]] = []  # samples with a positive time step to the previous kept one
    for k in ok:
        k = int(k)
        if not segments:
            segments.append([k])
            continue
        j = segments[-1][-1]
        if t[k] > t[j] + late:
            if step(k, j) > abs_tol:
                out.append(Violation(k, float(t[k]), "", "", "resume", step(k, j), abs_tol))
            segments.append([k])
        elif t[k] > t[j]:
            segments[-1].append(k)
        elif t[k] < t[j]:
            out.append(Violation(k, float(t[k]), "", "", "time", float(t[k] - t[j]), 0.0))
        elif not (np.array_equal(p[k], p[j]) and np.array_equal(q[k], q[j])
                  and (g is None or np.array_equal(g[k], g[j]))):
            out.append(Violation(k, float(t[k]), "", "", "repeat", step(k, j), 0.0))
    for i, seg in enumerate(segments):
        rest = from_rest or i > 0
        for quantity, ks, values, slack in divided_differences(t, p, q, np.array(seg, int),
                                                               rest):
            add(ks, values, slack, quantity,
                lim[("velocity", "acceleration", "jerk").index(quantity)])
    return sorted(out, key=lambda v: v.tick)


def divided_differences(t: np.ndarray, p: np.ndarray, q: np.ndarray, ks: np.ndarray,
                        from_rest: bool) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """Velocity, acceleration and jerk (module docstring) of the samples ``ks`` (increasing
    stamps ``t[ks]``) as ``(quantity, sample indices, values (K', n, 6), round-off slack
    (K',))``; ``from_rest``: ``ks[0]`` is held at two earlier instants spaced like the first
    step."""
    if len(ks) < 2:
        return []
    tt, pp, qq = t[ks], p[ks], q[ks]
    if from_rest:
        h1 = tt[1] - tt[0]
        tt = np.concatenate([[tt[0] - 2 * h1, tt[0] - h1], tt])
        pp = np.concatenate([pp[:1], pp[:1], pp])
        qq = np.concatenate([qq[:1], qq[:1], qq])
    dt = np.diff(tt)[:, None, None]
    v = np.concatenate([np.diff(pp, axis=0), rel_rotvec(qq[1:], qq[:-1])], axis=-1) / dt
    a = 2 * np.diff(v, axis=0) / (tt[2:] - tt[:-2])[:, None, None]
    j = 3 * np.diff(a, axis=0) / (tt[3:] - tt[:-3])[:, None, None]
    slack = [_round_off(tt, n) for n in (1, 2, 3)]
    if from_rest:  # leave out the differences among the virtual rest samples (zero)
        return [("velocity", ks[1:], v[2:], slack[0][2:]),
                ("acceleration", ks[1:], a[1:], slack[1][1:]), ("jerk", ks[1:], j, slack[2])]
    return [("velocity", ks[1:], v, slack[0]), ("acceleration", ks[2:], a, slack[1]),
            ("jerk", ks[3:], j, slack[2])]


def _round_off(tt: np.ndarray, n: int) -> np.ndarray:
    """Per window of ``n + 1`` consecutive stamps: how far moving each sample by ``POS_TOL``
    can move ``n!`` times the divided difference (``n! POS_TOL sum_i 1 / prod_{j != i}
    |t_i - t_j|``)."""
    m = len(tt) - n
    if m <= 0:
        return np.zeros(0)
    total = np.zeros(m)
    for i in range(n + 1):
        prod = np.ones(m)
        for j in range(n + 1):
            if j != i:
                prod *= np.abs(tt[i:i + m] - tt[j:j + m])
        total += 1.0 / prod
    return float(math.factorial(n)) * POS_TOL * total


def arrays_from_commands(commands: Sequence[object], arms: Sequence[str]
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(times, positions, quats, grippers)`` of the commands with targets.

    ``commands`` are ``TickCommand``-like objects (``targets: {arm: EETarget} | None``, time
    from ``motion_time`` when present, else ``stamp``); those without targets are skipped.
    """
    cmds = [c for c in commands if getattr(c, "targets", None) is not None]
    times = np.array([float(getattr(c, "motion_time", c.stamp)) for c in cmds], float)
    pos = np.array([[c.targets[a].pose.position for a in arms] for c in cmds], float)
    quat = np.array([[c.targets[a].pose.quat_xyzw for a in arms] for c in cmds], float)
    grip = np.array([[c.targets[a].gripper for a in arms] for c in cmds], float)
    k, n = len(cmds), len(arms)
    return times, pos.reshape(k, n, 3), quat.reshape(k, n, 4), grip.reshape(k, n)


def check_tick_commands(commands: Sequence[object], arms: Sequence[str], limits: Limits,
                        from_rest: bool = True, rel_tol: float = REL_TOL,
                        abs_tol: float = ABS_TOL, period: float | None = None,
                        late_tick_factor: float | None = None) -> list[Violation]:
    """:func:`check_commands` over ``TickCommand``-like objects (see
    :func:`arrays_from_commands`); with ``from_rest`` the first one must be the rest pose
    (e.g. the first command after ``reset``, or the reset pose prepended by the caller)."""
    t, p, q, g = arrays_from_commands(commands, arms)
    return check_commands(t, p, q, limits, g, arms, from_rest, rel_tol, abs_tol, period,
                          late_tick_factor)


def stop_time_bound(limits: Limits) -> float:
    """A generous bound (s) on the time from any within-limit state to rest under the stop
    limits: ``2 * max_axis(v_max / a_stop + a_max / j_stop) + 1``, where ``a_stop`` and
    ``j_stop`` are the stop limits capped by the motion limits.

    Raises:
        ValueError: the limits carry no stop limits.
    """
    if limits.stop_acceleration is None or limits.stop_jerk is None:
        raise ValueError("stop_time_bound needs Limits.stop_acceleration and stop_jerk")
    a_stop = np.minimum(limits.stop_acceleration, limits.acceleration)
    j_stop = np.minimum(limits.stop_jerk, limits.jerk)
    return float(2.0 * np.max(limits.velocity / a_stop + limits.acceleration / j_stop) + 1.0)


def settle_index(positions: np.ndarray, quats: np.ndarray) -> int:
    """First index from which every later command equals the last one exactly (the stream
    has come to rest and holds); ``len`` - 1 when only the last one does."""
    p = np.asarray(positions, float)
    q = np.asarray(quats, float)
    k = len(p) - 1
    while k > 0 and np.array_equal(p[k - 1], p[-1]) and np.array_equal(q[k - 1], q[-1]):
        k -= 1
    return k
