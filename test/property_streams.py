"""Generated chunk streams for the executor property tests and the harness that runs them
(test/test_executor_properties.py): :func:`streams` (hypothesis), :func:`run_stream` (a
``ChunkExecutor`` ticked over a stream, the arm following its commands) and the checks of a
run (:func:`limit_violations`, :func:`stop_problems`, :func:`clock_problems`) on
test/motion_checks.py. Times in s, positions in m, rotations in rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.executor.seams import registry
from motion_checks import Limits, Violation, check_commands, stop_time_bound
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose
from vla_contracts.rotations import rel_rotvec

KINDS = ("random", "max", "zigzag", "reverse", "drift", "rotate", "zero")
BOX_MIN = np.array(ExecutorConfig.workspace_min)
BOX_MAX = np.array(ExecutorConfig.workspace_max)



@dataclass(frozen=True)
class ChunkEvent:
    """One chunk: arrives ``gap_s`` after the previous one (node clock), stamped ``latency_s``
    before its arrival; content ``kind`` (one of KINDS) drawn from ``seed``."""

    gap_s: float
    latency_s: float
    kind: str
    seed: int


@dataclass(frozen=True)
class Stream:
    """A generated scenario (printed by hypothesis as the falsifying example)."""

    blend: str
    T: int
    W: int
    rate_hz: float
    control_rate_hz: float
    blend_steps: int
    arms: tuple[str, ...]
    interpolation: str
    start: tuple[tuple[float, ...], ...]  # per arm x y z (m) and rotvec (rad)
    chunks: tuple[ChunkEvent, ...]
    stop_at_s: float | None = None
    switch: tuple[float, str, int] | None = None  # (time s, blend, blend_steps)
    faults: tuple[tuple[float, str, float], ...] = ()  # (time s, backward|forward|repeat, s)
    jitter: float = 0.0  # each tick period off by up to this share (+-), some ticks early
    late: tuple[tuple[float, float], ...] = ()  # (time s, gap in control periods) late ticks
    tick_seed: int = 0  # the jitter's draws


@dataclass
class Run:
    """What happened: tick times (node clock), commands, accepted submission times."""

    spec: ChunkSpec
    cfg: ExecutorConfig
    period: float
    start_poses: list[Pose]
    nows: list[float] = field(default_factory=list)
    real: list[float] = field(default_factory=list)  # time the arm lives in (no clock faults)
    cmds: list = field(default_factory=list)
    accepted_at: list[float] = field(default_factory=list)
    stopped_at: float | None = None
    seam_steps: int = 0  # longest blend_steps in force during the run (a switch may raise it)


def _start_pose(draw) -> tuple[float, ...]:
    near = draw(st.sampled_from(["inside", "near_edge"]))
    lo, hi = BOX_MIN + 0.05, BOX_MAX - 0.05
    p = [draw(st.floats(float(lo[i]), float(hi[i]))) for i in range(3)]
    if near == "near_edge":
        axis, side = draw(st.integers(0, 2)), draw(st.booleans())
        gap = draw(st.floats(0.0, 0.03))
        p[axis] = float(BOX_MAX[axis] - gap if side else BOX_MIN[axis] + gap)
    r = [draw(st.floats(-math.pi, math.pi)) for _ in range(3)]
    return tuple(p + r)


EARLY_SHARE = 0.03
"""With jitter, this share of the ticks comes early: after 2-50 % of a period (a timer catching
up)."""


@st.composite
def streams(draw, blend: str, faults: bool = False, control_rates: tuple[float, ...] | None = None,
            max_chunks: int = 6) -> Stream:
    """A chunk stream for strategy ``blend`` (see the module docstring); ``control_rates``:
    the control rates to draw from (Hz; default 0 = the chunk rate, 2x, 5x and 250 Hz)."""
    T = draw(st.integers(2, 24))
    W = draw(st.integers(1, T))
    rate = draw(st.sampled_from([10.0, 15.0, 30.0]))
    control = draw(st.sampled_from(control_rates or [0.0, 2 * rate, 5 * rate, 250.0]))
    arms = draw(st.sampled_from([("arm",), ("arm",), ("left", "right")]))
    dt = 1.0 / rate
    gap = st.one_of(st.floats(0.0, dt), st.floats(0.5 * W * dt, 1.5 * W * dt),
                    st.floats(dt, T * dt), st.floats(T * dt, T * dt + 1.0))
    latency = st.one_of(st.floats(0.0, 3 * dt), st.floats(0.0, 0.4), st.floats(0.9, 1.2))
    chunks = draw(st.lists(st.builds(ChunkEvent, gap, latency, st.sampled_from(KINDS),
                                     st.integers(0, 2**31)), min_size=1, max_size=max_chunks))
    span = sum(c.gap_s for c in chunks) + T * dt
    stop = draw(st.one_of(st.none(), st.floats(0.0, span)))
    switch = draw(st.one_of(st.none(), st.tuples(st.floats(0.0, span),
                                                st.sampled_from(registry.names()),
                                                st.integers(1, 8))))
    fault_list: tuple = ()
    if faults:
        kind = st.sampled_from(["backward", "forward", "repeat"])
        amount = {"backward": st.floats(0.001, 3.0), "forward": st.floats(1.0, 10.0),
                  "repeat": st.just(0.0)}
        times = draw(st.lists(st.floats(0.0, span), min_size=1, max_size=4))
        fault_list = tuple((at, kd, draw(amount[kd])) for at in sorted(times) for kd in [draw(kind)])
    jitter = draw(st.one_of(st.just(0.0), st.floats(0.0, 0.2)))
    factor = ExecutorConfig.late_tick_factor  # gaps on both sides of it (in control periods)
    late = draw(st.lists(st.tuples(st.floats(0.0, span), st.one_of(
        st.floats(1.05, factor - 0.01), st.floats(factor + 0.01, 12.0))), max_size=3))
    return Stream(blend, T, W, rate, control, draw(st.integers(1, 8)), arms,
                  draw(st.sampled_from(["cubic", "linear"])),
                  tuple(_start_pose(draw) for _ in arms), tuple(chunks), stop, switch, fault_list,
                  jitter, tuple(sorted(late)), draw(st.integers(0, 2**31)))


# ---------------------------------------------------------------------- chunk contents
def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / max(np.linalg.norm(v), 1e-12)


def _chunk(ev: ChunkEvent, spec: ChunkSpec, cfg: ExecutorConfig, start: list[np.ndarray],
           last_dir: dict[int, np.ndarray]) -> np.ndarray:
    """A (T, D) chunk of kind ``ev.kind`` whose every step is within the validation bounds."""
    rng = np.random.default_rng(ev.seed)
    dp_max, dr_max = 0.9999 * cfg.max_step_translation_m, 0.9999 * cfg.max_step_rotation_rad
    out = []
    for a in range(len(spec.arms)):
        dp = np.zeros((spec.T, 3))
        rv = np.zeros((spec.T, 3))
        d, r = _unit(rng), _unit(rng)
        if ev.kind == "random":
            dp = np.array([_unit(rng) for _ in range(spec.T)]) * rng.uniform(0, dp_max, (spec.T, 1))
            rv = np.array([_unit(rng) for _ in range(spec.T)]) * rng.uniform(0, dr_max, (spec.T, 1))
        elif ev.kind in ("max", "zigzag", "reverse"):
            if ev.kind == "reverse" and a in last_dir:
                d = -last_dir[a]
            sign = np.where(np.arange(spec.T) % 2 == 0, 1.0, -1.0)[:, None] \
                if ev.kind == "zigzag" else np.ones((spec.T, 1))
            dp, rv = sign * d * dp_max, sign * r * dr_max * rng.integers(0, 2)
        elif ev.kind == "drift":  # straight at the nearest box face
            pos = start[a]
            dist = np.concatenate([pos - BOX_MIN, BOX_MAX - pos])
            i = int(np.argmin(dist))
            d = np.zeros(3)
            d[i % 3] = -1.0 if i < 3 else 1.0
            dp = np.tile(d * dp_max, (spec.T, 1))
        elif ev.kind == "rotate":
            sign = np.where(np.arange(spec.T) % 2 == 0, 1.0, -1.0)[:, None] \
                if rng.integers(0, 2) else np.ones((spec.T, 1))
            rv = sign * r * dr_max
        last_dir[a] = d
        euler = Rotation.from_rotvec(rv).as_euler("xyz")
        grip = np.full(spec.T, rng.uniform(0, 1)) if rng.integers(0, 2) else rng.uniform(0, 1, spec.T)
        out.append(np.concatenate([dp, euler, grip[:, None]], axis=1))
    return np.concatenate(out, axis=1)


# ---------------------------------------------------------------------- running a stream
def executor_for(s: Stream, **overrides) -> tuple[ChunkExecutor, ChunkSpec, ExecutorConfig]:
    spec = ChunkSpec(T=s.T, W=s.W, K=1, rate_hz=s.rate_hz, arms=s.arms)
    cfg = ExecutorConfig(blend=s.blend, blend_steps=s.blend_steps,
                         control_rate_hz=s.control_rate_hz, interpolation=s.interpolation,
                         **overrides)
    return ChunkExecutor(spec, cfg), spec, cfg


def tick_steps(s: Stream, period: float, max_gap_s: float):
    """The real time between ticks (s), one after the other: the control period, off by up to
    ``s.jitter`` (and now and then early), and the late ticks' gaps when they are due (kept
    within ``max_gap_s``: a longer gap is a clock jump, :mod:`hermite_vla_ros.executor.clock`)."""
    rng = np.random.default_rng(s.tick_seed)
    late, real = list(s.late), 0.0
    while True:
        step = period
        if s.jitter:
            step = period * (rng.uniform(0.02, 0.5) if rng.uniform() < EARLY_SHARE
                             else 1.0 + rng.uniform(-s.jitter, s.jitter))
        if late and late[0][0] <= real + step:
            step = min(late.pop(0)[1] * period, 0.95 * max_gap_s)
        real += step
        yield step


def run_stream(s: Stream, tail_s: float, hold_s: float = 0.2, **overrides) -> Run:
    """Drive an executor through ``s`` on the node clock (ticks every control period, or as
    :func:`tick_steps` says), then up to ``tail_s`` more seconds, ending early once it has held
    for ``hold_s`` after every event of the stream."""
    ex, spec, cfg = executor_for(s, **overrides)
    period = 1.0 / ex.control_rate_hz
    poses = [Pose(np.array(x[:3]), Rotation.from_rotvec(x[3:]).as_quat()) for x in s.start]
    run = Run(spec, cfg, period, poses, seam_steps=cfg.blend_steps)
    ex.reset(dict(zip(s.arms, poses)), {a: 0.0 for a in s.arms}, 0.0)
    ex.start(0.0)
    arrivals = np.cumsum([c.gap_s for c in s.chunks])
    events_end = max([arrivals[-1], s.stop_at_s or 0.0, s.switch[0] if s.switch else 0.0]
                     + [f[0] for f in s.faults])
    end = events_end + tail_s + period
    faults = list(s.faults)
    offset, i, last_dir, switched, held_since = 0.0, 0, {}, False, None
    start = [np.array(x[:3]) for x in s.start]
    base, k = 0.0, 0
    for step in tick_steps(s, period, cfg.max_tick_gap_s):
        base, k = base + step, k + 1
        if base > end and run.cmds:
            break
        repeat = False
        while faults and faults[0][0] <= base:
            _, kind, amount = faults.pop(0)
            offset += {"backward": -amount, "forward": amount, "repeat": 0.0}[kind]
            repeat = repeat or (kind == "repeat" and k > 1)
        now = run.nows[-1] if repeat else base + offset
        while i < len(s.chunks) and arrivals[i] <= base:
            ev = s.chunks[i]
            at = now if s.faults else float(arrivals[i])
            res = ex.submit(_chunk(ev, spec, cfg, start, last_dir), at - ev.latency_s, at)
            if res.accepted:
                run.accepted_at.append(at)
            i += 1
        if s.stop_at_s is not None and run.stopped_at is None and base >= s.stop_at_s:
            ex.stop(now)
            run.stopped_at = now
        if s.switch is not None and not switched and base >= s.switch[0]:
            ex.reconfigure(blend=s.switch[1], blend_steps=s.switch[2])
            run.seam_steps = max(run.seam_steps, s.switch[2])
            switched = True
        run.nows.append(now)
        run.real.append(run.real[-1] if repeat else base)
        run.cmds.append(ex.tick(now))
        if base > events_end and run.cmds[-1].state == "holding":
            held_since = base if held_since is None else held_since
            if base - held_since >= hold_s:
                break
        else:
            held_since = None
    return run


def motion_times(run: Run) -> np.ndarray:
    return np.array([float(getattr(c, "motion_time", c.stamp)) for c in run.cmds])


def fault_ticks(run: Run) -> set[int]:
    """Ticks at which the executor can see a clock fault: the node clock went back, stood
    still while the arm's time went on, or leapt forward by more than
    ``executor.max_tick_gap_s``. (A jump back by less than a tick leaves a short forward tick,
    which no clock can tell from timer jitter: the executor takes it at face value, and so do
    these checks.) The reset (at 0 s on both clocks) precedes tick 0."""
    out, gap = set(), run.cfg.max_tick_gap_s
    nows, real = [0.0] + list(run.nows), [0.0] + list(run.real)
    for k in range(1, len(nows)):
        dn, dr = nows[k] - nows[k - 1], real[k] - real[k - 1]
        if dn < 0 or dn > gap or (dn == 0 and dr > 0):
            out.add(k - 1)
    return out


def arm_times(run: Run) -> np.ndarray:
    """The time the arm lives in, tick by tick: one control period across a clock fault the
    executor can see (:func:`fault_ticks`), the node clock's step otherwise (a repeated stamp
    is no time; first tick: from the reset at 0 s)."""
    faults, t = fault_ticks(run), []
    nows, real = [0.0] + list(run.nows), [0.0] + list(run.real)
    for k in range(1, len(nows)):
        step = run.period if (k - 1) in faults else (nows[k] - nows[k - 1])
        t.append((t[-1] if t else 0.0) + step)
    return np.array(t)


def limit_violations(run: Run, limits: Limits, real_time: bool = False) -> list[Violation]:
    """Violations of every command, starting from rest at the reset pose (prepended one
    first-tick interval before the first command). Differences are taken on the motion clock,
    or with ``real_time`` on the time the arm lives in (:func:`arm_times`: a clock fault is
    one control period there, a repeated stamp none), which is what a robot sees when the
    node clock jumps."""
    arms = run.spec.arms
    if real_time:
        t = np.concatenate([[0.0], arm_times(run)])  # the reset, at 0 s
    else:
        t = motion_times(run)
        t = np.concatenate([[t[0] - run.real[0]], t])
    pos = np.array([[p.position for p in run.start_poses]]
                   + [[c.targets[a].pose.position for a in arms] for c in run.cmds])
    quat = np.array([[p.quat_xyzw for p in run.start_poses]]
                    + [[c.targets[a].pose.quat_xyzw for a in arms] for c in run.cmds])
    grip = np.array([[0.0] * len(arms)] + [[c.targets[a].gripper for a in arms] for c in run.cmds])
    return check_commands(t, pos, quat, limits, grip, arms, from_rest=True, period=run.period,
                          late_tick_factor=run.cfg.late_tick_factor)


def _report(what: str, s: Stream, found: list) -> str:
    head = "\n  ".join(str(v) for v in found[:8])
    return f"{what} ({len(found)} in all) for {s}:\n  {head}"


def stop_problems(run: Run, limits: Limits) -> list[str]:
    """The stop contract: never ``running`` longer than the horizon (``T dt`` plus the one seam
    the executor may still be in, ``min(blend_steps, W) dt``) after the last accepted chunk;
    ``holding`` within ``horizon + stop_time_bound`` after it (``stop_time_bound`` after
    ``stop()``), and the command unchanged from then on."""
    horizon = (run.spec.T + min(run.seam_steps, run.spec.W)) * run.spec.dt
    slack = run.cfg.future_tolerance_s + 2 * run.period
    bound = stop_time_bound(limits)
    out, last_acc, acc = [], 0.0, list(run.accepted_at)
    deadline = (acc[-1] if acc else 0.0) + horizon + bound
    if run.stopped_at is not None:
        deadline = min(deadline, run.stopped_at + bound)
    held = None
    late_s = run.cfg.late_tick_factor * run.period * (1 + 1e-6)
    for k, (now, cmd) in enumerate(zip(run.nows, run.cmds)):
        while acc and acc[0] <= now:
            last_acc = acc.pop(0)
        if cmd.state == "running" and now > last_acc + horizon + slack:
            out.append(f"tick {k} t={now:.4f}: running {now - last_acc:.3f} s after the last "
                       f"accepted chunk (horizon (T + seam) * dt = {horizon:.3f} s)")
        if run.stopped_at is not None and now > run.stopped_at and cmd.state == "running":
            out.append(f"tick {k} t={now:.4f}: running after stop() at {run.stopped_at:.4f}")
        if now >= deadline and cmd.state != "holding":
            out.append(f"tick {k} t={now:.4f}: state {cmd.state!r}, not holding by "
                       f"{deadline:.3f} s (bound {bound:.2f} s)")
        late = now - (run.nows[k - 1] if k else 0.0) > late_s  # holds, then resumes (reset: 0)
        if not acc and held is None and cmd.state == "holding" and not late and now >= (
                run.accepted_at[-1] if run.accepted_at else 0.0):
            held = cmd
        elif held is not None:
            for a in run.spec.arms:
                if not _same(held.targets[a], cmd.targets[a]):
                    out.append(f"tick {k} t={now:.4f}: command of {a!r} changed while holding "
                               f"(state {cmd.state!r})")
        if len(out) >= 8:
            break
    return out


def _same(x, y, tol: float = 1e-12) -> bool:
    """Two EE targets equal up to round-off (m, rad)."""
    return bool(np.abs(x.pose.position - y.pose.position).max() <= tol and np.abs(
        rel_rotvec(x.pose.quat_xyzw, y.pose.quat_xyzw)).max() <= tol and x.gripper == y.gripper)


def clock_problems(run: Run) -> list[str]:
    """Motion clock: regular ticks advance it by the ``now`` increment, a clock fault by a
    positive step of at most one control period (any positive step at rest, where nothing can
    step: the command unchanged by the tick, or the executor holding still before it, which
    takes a long forward step as elapsed time even when a chunk starts on that tick; the
    limits on the arm's time, :func:`arm_times`, still judge that chunk's first step)."""
    t, out, faults = motion_times(run), [], fault_ticks(run)
    for k in range(1, len(t)):
        dm, dn = t[k] - t[k - 1], run.nows[k] - run.nows[k - 1]
        prev = run.cmds[k - 1]
        at_rest = all(_same(run.cmds[k].targets[a], prev.targets[a]) for a in run.spec.arms) or (
            prev.state == "holding" and (k < 2 or all(
                _same(prev.targets[a], run.cmds[k - 2].targets[a]) for a in run.spec.arms)))
        if k in faults:
            if not (0 < dm <= run.period * (1 + 1e-6) or (dm > 0 and at_rest)):
                out.append(f"tick {k}: clock fault (now {dn:+.4f} s) moved the motion clock by "
                           f"{dm:+.4f} s; allowed (0, {run.period:.4f}]")
        elif abs(dm - dn) > 1e-9 * max(1.0, abs(t[k])):
            out.append(f"tick {k}: regular tick of {dn:.6f} s moved the motion clock {dm:.6f} s")
    return out


def _tail(s: Stream, limits: Limits) -> float:
    return s.T / s.rate_hz + stop_time_bound(limits) + 0.5
