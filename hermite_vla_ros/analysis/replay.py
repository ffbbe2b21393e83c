"""Counterfactual replay: re-run a bag's recorded ``/action_chunk`` stream through the executor
core (:class:`hermite_vla_ros.executor.core.ChunkExecutor`) with another seam strategy.

What is replayed, per episode:

- the executor is reset onto the first recorded command pose of the episode (the pose it held
  before its first chunk) and started;
- ticks happen at the recorded ``/<arm>/ee_command`` stamps, with the latest recorded
  ``/<arm>/ee_pose`` at or before each tick as the measured pose;
- every chunk is submitted with its recorded observation stamp, at its arrival time mapped
  from the recorder's clock into the executor's (piecewise-linear through the command
  stream's (receive time, stamp) pairs, which also absorbs sim-time drift). A chunk whose
  estimated arrival is on the wrong side of a tick for a recorded handover is moved to the
  side the handover implies (:func:`pin_arrivals`), then the stream is replayed with the
  recorded strategy (the ``blend`` label in ``/diagnostics``) and chunks whose handover lands
  on another tick than recorded are moved until the handovers agree (:func:`calibrate`,
  ``report["arrival_calibration"]``): the recorder's receive times must not move a takeover
  that really happened.

The result holds the replayed stream's metrics (the same as ``analyze``), the recorded ones,
and the per-tick deviation of the replayed path from the recorded one.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from hermite_vla_ros.analysis.analyze import analyze
from hermite_vla_ros.analysis.arrivals import calibrate, exec_time, pin_arrivals
from hermite_vla_ros.analysis.seam_window import window_ticks
from vla_contracts.bags.reader import BagData, PoseSeries, read_bag
from vla_contracts.bags.episodes import parse_episodes
from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.seams import registry
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.executor.validate import check_chunk
from vla_contracts.chunk_spec import DEFAULT_CHANNELS, ChunkSpec
from vla_contracts.poses import Pose


class ReplayError(ValueError):
    """The bag cannot be replayed as asked (message says why and what is needed)."""


@dataclass
class ReplayResult:
    """Replayed stream (``data``: a BagData whose command/seams are the replay's) and report."""

    data: BagData
    report: dict
    replayed: np.ndarray | None = None
    """(N,) bool: command ticks the executor produced (the others are the recorded ones)."""
    unblended: np.ndarray | None = None
    """(N, 3) position of the newest chunk in use at each tick, without seam treatment or
    limits (m; NaN where none is): of a ``none`` replay, plain concatenation itself."""


def infer_spec(data: BagData, W: int | None = None) -> ChunkSpec:
    """Chunk layout from the recorded chunks: T (points), arms (joint-name prefixes), step rate
    (``time_from_start`` of point 0), W (median recorded handover spacing, unless given).

    Raises:
        ReplayError: no chunks, inconsistent chunk shapes, or unknown channel names.
    """
    if not data.chunks:
        raise ReplayError(f"{data.path}: no /action_chunk messages to replay")
    first = data.chunks[0]
    shapes = {c.actions.shape for c in data.chunks}
    if len(shapes) != 1:
        raise ReplayError(f"{data.path}: chunks have different shapes {sorted(shapes)}")
    names = first.joint_names
    n = len(DEFAULT_CHANNELS)
    arms = tuple(dict.fromkeys(nm.rsplit("_", 1)[0] if "_" in nm else nm for nm in names))
    expected = tuple(f"{a}_{c}" for a in arms for c in DEFAULT_CHANNELS)
    if names != expected or len(names) != n * len(arms):
        raise ReplayError(f"{data.path}: chunk joint_names {list(names)} are not "
                          f"<arm>_<channel> for channels {list(DEFAULT_CHANNELS)}")
    if first.step_ns <= 0:
        raise ReplayError(f"{data.path}: chunk time_from_start of step 0 is {first.step_ns} ns; "
                          "need (i+1)*dt > 0 to know the step rate")
    # time_from_start is integer ns: 30 Hz arrives as 33333333 ns. Take the simplest rate
    # that rounds to the same step (30.0, not 30.0000003: the executor's dt must be the run's)
    raw_rate = 1e9 / first.step_ns
    rate = next((r for r in (round(raw_rate, k) for k in range(7))
                 if r > 0 and round(1e9 / r) == first.step_ns), raw_rate)
    T = first.actions.shape[0]
    if W is None:
        seams = data.seam_stamp_ns
        gaps = np.round(np.diff(seams) / first.step_ns).astype(int) if len(seams) >= 2 \
            else np.zeros(0, int)
        gaps = gaps[gaps >= 1]
        if gaps.size:
            # late chunks only lengthen a gap: W is the shortest common one (>= 10 % of gaps)
            values, counts = np.unique(gaps, return_counts=True)
            common = values[counts >= max(1, int(np.ceil(0.1 * gaps.size)))]
            W = int(common.min())
        else:
            W = T
    return ChunkSpec(T=T, W=min(max(W, 1), T), K=min(2, T - 1), rate_hz=rate, arms=arms,
                     frame_id=first.frame_id or "base")


def executor_config(base: ExecutorConfig | None, blend: str, overrides: dict[str, str],
                    tick_rate_hz: float, chunk_rate_hz: float) -> ExecutorConfig:
    """``base`` with ``blend`` and ``key=value`` overrides (typed by the field's default);
    control rate set to the recorded tick rate when it differs from the chunk rate.

    Raises:
        ReplayError: an override names no executor field (lists the valid ones) or has a bad
            value.
    """
    cfg = base or ExecutorConfig()
    known = {f.name: f for f in fields(ExecutorConfig)}
    values: dict[str, object] = {"blend": blend}
    if abs(tick_rate_hz - chunk_rate_hz) > 0.01 * chunk_rate_hz and cfg.control_rate_hz == 0:
        values["control_rate_hz"] = float(round(tick_rate_hz, 3))
    for key, text in overrides.items():
        if key not in known:
            raise ReplayError(f"unknown executor parameter {key!r}; valid: {sorted(known)}")
        default = getattr(cfg, key)
        try:
            if isinstance(default, bool):
                val: object = text.lower() in ("1", "true", "yes")
            elif isinstance(default, tuple):
                val = tuple(float(x) for x in text.strip("()[] ").split(","))
            else:
                val = type(default)(text)
        except ValueError:
            raise ReplayError(f"executor.{key}={text!r} is not a valid "
                              f"{type(default).__name__}") from None
        values[key] = val
    try:
        return replace(cfg, **values)
    except (ValueError, TypeError) as exc:
        raise ReplayError(f"invalid executor configuration: {exc}") from None


def _reset_pose(d: BagData, k: int) -> Pose:
    """The pose the executor was reset onto before command ``k``: the node resets onto a
    measured pose and then holds it, so the measured message whose position equals the held
    command bit for bit is used (its raw quaternion; the core normalises it itself);
    otherwise the held command pose."""
    p = d.command.pos[k]
    if d.measured is not None and len(d.measured):
        hit = np.nonzero(np.all(d.measured.pos == p, axis=1))[0]
        if hit.size:
            j = int(hit[-1] if d.measured.stamp_ns[hit[-1]] <= d.command.stamp_ns[k] else hit[0])
            return Pose(d.measured.pos[j].copy(), d.measured.quat[j].copy())
    return Pose(p.copy(), d.command.quat[k].copy())


def _latest(series: PoseSeries | None, t_ns: int) -> int | None:
    if series is None or len(series) == 0:
        return None
    k = int(np.searchsorted(series.stamp_ns, t_ns, side="right")) - 1
    return k if k >= 0 else None


def _run(main: BagData, per_arm: dict[str, BagData], spec: ChunkSpec, cfg: ExecutorConfig,
         episodes: list, arrival: np.ndarray, period_ns: int):
    """One pass of the executor core over every episode.

    Returns:
        ``(positions, quats, replayed mask, [(seam tick ns, chunk index)], submit counts,
        unblended positions)`` (the last: the newest chunk's own position at each tick, NaN
        where none is in use).
    """
    cmd = main.command
    blend = cfg.blend
    chunk_log = np.array([c.log_ns for c in main.chunks])
    out_pos = np.array(cmd.pos, copy=True)
    out_quat = np.array(cmd.quat, copy=True)
    replayed = np.zeros(len(cmd), dtype=bool)
    raw = np.full((len(cmd), 3), np.nan)  # the newest chunk's own position (no seam, no limits)
    out_seams: list[tuple[int, int]] = []
    results: dict[str, int] = {}
    for ep in episodes:
        # a command stamped after the episode's end but logged with it is the stop's (the
        # runner stops the executor at the end, racing the next tick): not part of the run
        ticks = np.nonzero((cmd.log_ns >= ep.start_ns) & (cmd.log_ns <= ep.end_ns)
                           & (cmd.stamp_ns <= ep.end_ns))[0]
        if len(ticks) < 2:
            continue
        t0 = int(cmd.stamp_ns[ticks[0]])
        ex = ChunkExecutor(spec, cfg)
        poses, grips = {}, {}
        for a, d in per_arm.items():
            k = max(_latest(d.command, t0) or 0, 0)
            poses[a] = _reset_pose(d, k)
            g = d.gripper_state
            grips[a] = float(g[1][max(int(np.searchsorted(g[0], d.command.log_ns[k])) - 1, 0)]) \
                if g is not None else 0.0
        ex.reset(poses, grips, (t0 - period_ns) * 1e-9)
        ex.start((t0 - period_ns) * 1e-9)
        todo = [i for i in range(len(main.chunks))
                if ep.start_ns <= chunk_log[i] <= ep.end_ns]
        j = 0
        seq_index: dict[int, int] = {}
        for ti in ticks:
            t_ns = int(cmd.stamp_ns[ti])
            while j < len(todo) and arrival[todo[j]] <= t_ns:
                c = main.chunks[todo[j]]
                # the node converts header stamps as sec + nanosec * 1e-9: do the same, the
                # limiter's boundary checks can tell the last bit apart
                stamp_s = c.stamp_ns // 1_000_000_000 + (c.stamp_ns % 1_000_000_000) * 1e-9
                res = ex.submit(c.actions, stamp_s, arrival[todo[j]] * 1e-9)
                if res.accepted:
                    seq_index[res.seq] = todo[j]
                key = "accepted" if res.accepted else res.reason
                results[key] = results.get(key, 0) + 1
                j += 1
            measured = {}
            for a, d in per_arm.items():
                k = _latest(d.measured, t_ns)
                if k is not None:
                    measured[a] = Pose(d.measured.pos[k], d.measured.quat[k])
            try:
                tc = ex.tick(t_ns * 1e-9, measured if len(measured) == len(per_arm) else None)
            except (ValueError, RuntimeError) as exc:  # executor core failure: stop, say where
                raise ReplayError(f"executor core failed at tick {t_ns * 1e-9:.3f} s (episode "
                                  f"{ep.index}) with blend={blend!r}: {type(exc).__name__}: "
                                  f"{exc}") from exc
            if tc.targets is None:
                continue
            target = tc.targets[main.arm].pose
            out_pos[ti], out_quat[ti] = target.position, target.quat_xyzw
            replayed[ti] = True
            own = ex.unblended(tc.motion_time)
            if own is not None:
                raw[ti] = own.position[ex.arms.index(main.arm)]
            if tc.is_seam:
                out_seams.append((t_ns, seq_index.get(tc.chunk_seq, -1)))
    return out_pos, out_quat, replayed, out_seams, results, raw


def replay(path: str | Path, blend: str, *, arm: str | None = None,
           config: ExecutorConfig | None = None, overrides: dict[str, str] | None = None,
           W: int | None = None) -> ReplayResult:
    """Replay ``path``'s chunks with seam strategy ``blend`` (see module docstring).

    Args:
        path: bag with ``/action_chunk``, ``/<arm>/ee_command`` (and ideally ``/executor/seam``,
            ``/<arm>/ee_pose``).
        blend: seam strategy (``executor.blend`` values).
        arm: arm the report and metrics are about (default: first); all arms are replayed.
        config: executor parameters of the recorded run (defaults otherwise).
        overrides: ``executor`` field -> value text, applied after ``config``.
        W: execution window; default inferred from the recorded handover spacing.

    Raises:
        ReplayError, BagError: the bag lacks what replay needs.
    """
    main = read_bag(path, arm, chunks=True, measured=True)
    spec = infer_spec(main, W)
    per_arm = {a: (main if a == main.arm else read_bag(path, a, chunks=False, measured=True))
               for a in spec.arms}
    missing = [a for a in spec.arms if a not in main.arms]
    if missing:
        raise ReplayError(f"{path}: chunks command arms {list(spec.arms)} but the bag has no "
                          f"ee_command for {missing}")
    cmd = main.command
    tick_rate = 1e9 / float(np.median(np.diff(cmd.stamp_ns)))
    cfg = executor_config(config, blend, overrides or {}, tick_rate, spec.rate_hz)
    notes: list[str] = list(main.notes.messages)  # what reading the bag skipped
    episodes = parse_episodes(main.episodes, int(cmd.log_ns.min()), int(cmd.log_ns.max()), notes)
    period_ns = int(round(1e9 / tick_rate))
    arrival = exec_time(cmd, np.array([c.log_ns for c in main.chunks]))
    # a chunk cannot arrive before its observation; on a tie (a sim-time recorder stamps what
    # it receives between two ticks with the earlier tick's time) the tick at the observation
    # stamp ran first, so the chunk is anchored on that tick's command
    arrival = np.maximum(arrival, np.array([c.stamp_ns for c in main.chunks]) + 1000)
    seams = main.seam_stamp_ns
    valid = np.array([check_chunk(c.actions, spec, cfg)[0] == "" for c in main.chunks])
    arrival = pin_arrivals(arrival, seams, period_ns, valid)

    recorded_blend = Counter(lab for _, lab in main.strategy_events).most_common(1)
    recorded_blend = recorded_blend[0][0] if recorded_blend else ""
    cal = {"strategy": recorded_blend or None, "iterations": 0, "moved_chunks": 0}
    if recorded_blend in registry.names() and len(seams):
        cal_cfg = replace(cfg, blend=recorded_blend)
        for _ in range(5):
            rs = _run(main, per_arm, spec, cal_cfg, episodes, arrival, period_ns)[3]
            cal["iterations"] += 1
            n = calibrate(arrival, rs, seams, period_ns)
            cal["moved_chunks"] += n
            if n == 0:
                break
        cal["seams_match"] = sorted(t for t, _ in rs) == sorted(int(x) for x in seams)
    out_pos, out_quat, replayed, seam_rows, results, raw = _run(main, per_arm, spec, cfg,
                                                                episodes, arrival, period_ns)
    out_seams = [t for t, _ in seam_rows]
    replay_cmd = PoseSeries(cmd.stamp_ns, cmd.log_ns, out_pos, out_quat, cmd.frame_id)
    rep_data = BagData(path=f"{main.path} (replay --blend {blend})", arm=main.arm, arms=main.arms,
                       topics=main.topics, command=replay_cmd, measured=main.measured,
                       seam_stamp_ns=np.asarray(out_seams, dtype=np.int64),
                       seam_log_ns=np.asarray(out_seams, dtype=np.int64),
                       episodes=main.episodes, chunks=main.chunks,
                       gripper_state=main.gripper_state,
                       strategy_events=[(int(cmd.log_ns[0]), blend)], notes=main.notes)
    err = np.linalg.norm(out_pos[replayed] - cmd.pos[replayed], axis=1)
    qa, qb = out_quat[replayed], cmd.quat[replayed]
    chord = np.minimum(np.linalg.norm(qa - qb, axis=1), np.linalg.norm(qa + qb, axis=1))
    ang = 4 * np.arcsin(np.clip(chord / 2, 0.0, 1.0))  # rotation angle, exact for small ones
    over = np.nonzero(replayed & (np.linalg.norm(out_pos - cmd.pos, axis=1) > 1e-6))[0]
    first_dev = float((cmd.stamp_ns[over[0]] - cmd.stamp_ns[0]) * 1e-9) if over.size else None
    k = window_ticks(cfg.blend_steps, cfg.control_rate(spec.rate_hz) / spec.rate_hz)
    rec_m = analyze(main, k).metrics
    rep_m = analyze(rep_data, k).metrics
    rep_m["strategy"] = blend
    report = {key: rep_m[key] for key in ("seam", "interior", "rho", "window", "jerk", "jerk_si",
                                          "acc_rms_si", "sparc", "n_seams", "n_steps")}
    report.update({
        "bag": main.path, "arm": main.arm, "blend": blend,
        "spec": {"T": spec.T, "W": spec.W, "rate_hz": spec.rate_hz, "arms": list(spec.arms)},
        "executor": {k: getattr(cfg, k) for k in ("blend", "blend_steps", "blend_from",
                                                  "control_rate_hz", "ensemble_decay")},
        "chunks": results, "n_chunks": len(main.chunks), "arrival_calibration": cal, "ticks_replayed": int(replayed.sum()),
        "n_seams_recorded": int(len(seams)), "n_seams_replayed": len(out_seams),
        "deviation": {"max_m": float(err.max()) if err.size else None,
                      "median_m": float(np.median(err)) if err.size else None,
                      "rms_m": float(np.sqrt(np.mean(err ** 2))) if err.size else None,
                      "max_rot_rad": float(ang.max()) if ang.size else None,
                      "first_tick_over_1um_s": first_dev},
        "recorded": {key: rec_m[key] for key in ("seam", "interior", "rho", "window", "jerk",
                                                 "jerk_si", "sparc", "n_seams", "n_steps",
                                                 "strategy")},
        "replayed": rep_m, "notes": notes,
    })
    return ReplayResult(rep_data, report, replayed, raw)


def write_replay_bag(result: ReplayResult, out: str | Path) -> Path:
    """Write the replayed commands, seams, the recorded measured poses, chunks and episode
    events of the reported arm as a new bag (rosbag2 directory, or ``.mcap`` file when
    ``out`` ends in ``.mcap``)."""
    from hermite_vla_ros.analysis.bag_synth import Recording, write_bag

    d = result.data
    cmd = d.command
    offset = int(np.median(cmd.log_ns - cmd.stamp_ns))
    rec = Recording(
        arm=d.arm, tick_ns=cmd.stamp_ns, cmd_pos=cmd.pos, cmd_quat=cmd.quat,
        seam_ns=d.seam_stamp_ns,
        meas_ns=d.measured.stamp_ns if d.measured is not None else None,
        meas_pos=d.measured.pos if d.measured is not None else None,
        chunks=[(c.stamp_ns, c.log_ns - offset, c.actions) for c in d.chunks],
        episodes=[(log - offset, text) for log, text in d.episodes],
        strategy=result.report["blend"], log_offset_ns=offset,
        dt_ns=d.chunks[0].step_ns if d.chunks else 33_333_333)
    out = Path(out)
    return write_bag(out, rec, bare_mcap=out.suffix == ".mcap")
