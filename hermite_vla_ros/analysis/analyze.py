"""Seam and smoothness analysis of one bag (docs/method.md section 6), pure numpy/scipy.

:func:`analyze` turns a :class:`BagData` into a JSON-ready dict (``result["metrics"]``) plus
per-episode arrays for plots (``result["arrays"]``). Commanded motion is ``/<arm>/ee_command``,
handovers ``/executor/seam``, measured motion ``/<arm>/ee_pose``.

Each episode's analysis window starts two ticks before its first handover: until its first
chunk the executor holds still, and those zero-motion ticks would otherwise pull the interior
median (and jerk statistics) towards zero (``leading_hold_ticks`` says how many were left
out). Seams of the measured stream are taken at the same stamps as the commanded ones; an arm
that lags its command spreads a seam over the following steps, so measured ``rho`` is a
lower bound of the seam's effect.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hermite_vla_ros.analysis import metrics as M
from hermite_vla_ros.analysis import seam_window as SW
from vla_contracts.bags.reader import BagData, PoseSeries, read_bag
from vla_contracts.bags.episodes import Episode, leading_hold_ticks, match_seams, parse_episodes

PSD_NPERSEG = 64
UNITS = {
    "seam": "m/step (||a_t - a_(t-1)|| of commanded translation deltas)",
    "interior": "m/step", "jerk": "m/step^3", "jerk_si": "m/s^3",
    "acc_rms": "m/step^2", "acc_rms_si": "m/s^2", "sparc": "dimensionless (<= 0)",
    "t_s": "s since the first command stamp", "psd": "(m/s^2)^2/Hz vs Hz",
}


@dataclass
class EpisodeArrays:
    """Arrays of one episode and stream for plotting."""

    index: int
    t_s: np.ndarray
    pos: np.ndarray
    jerk_si: np.ndarray  # aligned with t_s[3:]
    seam_t_s: np.ndarray
    seam_values: np.ndarray
    jerk_rms_si: float
    psd_f: np.ndarray = field(default_factory=lambda: np.zeros(0))
    psd: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _nan_none(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def _clean(obj):
    """Replace NaN/inf by None recursively so ``json.dumps`` output is strict JSON."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return _nan_none(float(obj))
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _block(pos: np.ndarray, seam_idx: np.ndarray, dt: float, k: int) -> tuple[dict, dict]:
    """Metrics of one contiguous stream (``k``: seam window, ticks); returns (JSON part, raw
    arrays for pooling)."""
    seam_v, int_v = M.seam_steps(pos, seam_idx)
    win = SW.windowed_seams(pos, seam_idx, k)
    jerk = M.jerk_per_step(pos)
    acc = M.accel_per_step(pos)
    sp = M.sparc(M.speed(pos, dt), 1.0 / dt) if len(pos) >= 3 else float("nan")
    js = M.summary(jerk)
    out = {
        "seam": {k: M.summary(seam_v)[k] for k in ("median", "iqr", "q25", "q75", "mean", "max")},
        "interior": {k: M.summary(int_v)[k] for k in ("median", "iqr", "q25", "q75", "mean")},
        "rho": M.rho(seam_v, int_v),
        "jerk": {k: js[k] for k in ("mean", "median", "rms", "max")},
        "jerk_si": {k: js[k] / dt ** 3 for k in ("mean", "median", "rms", "max")},
        "acc_rms": M.summary(acc)["rms"], "acc_rms_si": M.summary(acc)["rms"] / dt ** 2,
        "sparc": sp, "n_seams": int(len(seam_v)), "n_steps": int(len(pos)),
        "window": SW.summarise(win, dt),
    }
    return out, {"seam": seam_v, "interior": int_v, "jerk": jerk, "acc": acc, "window": win}


def _pool(raws: list[dict], sparcs: list[float], dt: float, n_steps: int) -> dict:
    seam_v = np.concatenate([r["seam"] for r in raws]) if raws else np.zeros(0)
    int_v = np.concatenate([r["interior"] for r in raws]) if raws else np.zeros(0)
    jerk = np.concatenate([r["jerk"] for r in raws]) if raws else np.zeros(0)
    acc = np.concatenate([r["acc"] for r in raws]) if raws else np.zeros(0)
    s, i, j = M.summary(seam_v), M.summary(int_v), M.summary(jerk)
    finite = [x for x in sparcs if np.isfinite(x)]
    return {
        "seam": {k: s[k] for k in ("median", "iqr", "q25", "q75", "mean", "max")},
        "interior": {k: i[k] for k in ("median", "iqr", "q25", "q75", "mean")},
        "rho": M.rho(seam_v, int_v),
        "jerk": {k: j[k] for k in ("mean", "median", "rms", "max")},
        "jerk_si": {k: j[k] / dt ** 3 for k in ("mean", "median", "rms", "max")},
        "acc_rms": M.summary(acc)["rms"], "acc_rms_si": M.summary(acc)["rms"] / dt ** 2,
        "sparc": float(np.mean(finite)) if finite else float("nan"),
        "n_seams": int(len(seam_v)), "n_steps": int(n_steps),
        "window": SW.summarise(SW.pool([r["window"] for r in raws]), dt),
    }


def _period(series: PoseSeries) -> float:
    if len(series) < 2:
        raise ValueError("need at least 2 samples to estimate the control period")
    return float(np.median(np.diff(series.stamp_ns))) * 1e-9


def stream_analysis(series: PoseSeries, seam_ns: np.ndarray, episodes: list[Episode],
                    t0_ns: int, notes: list[str], label: str, window_ticks: int = 5
                    ) -> tuple[dict, list[EpisodeArrays], list[tuple]]:
    """Per-episode and pooled metrics of one pose stream (``window_ticks``: the windowed
    seam metrics' window, :mod:`~hermite_vla_ros.analysis.seam_window`).

    Returns:
        ``(metrics, arrays, seams)`` where ``seams`` lists ``(episode, tick_index, t_s,
        value, log_ns)`` per matched seam.
    """
    dt = _period(series)
    ep_metrics, raws, sparcs, arrays, seam_rows, psds = [], [], [], [], [], []
    n_total = 0
    for ep in episodes:
        sel = series.select((series.log_ns >= ep.start_ns) & (series.log_ns <= ep.end_ns))
        if len(sel) < 4:
            notes.append(f"{label}: episode {ep.index} has {len(sel)} samples (< 4); skipped")
            continue
        half = int(0.5 * dt * 1e9)
        in_ep = seam_ns[(seam_ns >= sel.stamp_ns[0] - half) & (seam_ns <= sel.stamp_ns[-1] + half)]
        idx = match_seams(sel.stamp_ns, in_ep, notes, label)
        lead = leading_hold_ticks(idx, len(sel))
        if lead:  # the executor holds still until its first chunk: those ticks are not motion
            sel = sel.select(np.arange(len(sel)) >= lead)
            idx = idx - lead
        block, raw = _block(sel.pos, idx, dt, window_ticks)
        block.update({"index": ep.index, "outcome": ep.outcome, "stages": ep.stages,
                      "leading_hold_ticks": lead,
                      "t_start_s": (sel.stamp_ns[0] - t0_ns) * 1e-9,
                      "t_end_s": (sel.stamp_ns[-1] - t0_ns) * 1e-9})
        ep_metrics.append(block)
        raws.append(raw)
        sparcs.append(block["sparc"])
        n_total += len(sel)
        t_s = (sel.stamp_ns - t0_ns) * 1e-9
        seam_idx = idx[idx >= 2]
        f, p = M.welch_psd(sel.pos, dt, nperseg=PSD_NPERSEG)
        if len(p) and len(sel) - 2 >= PSD_NPERSEG:
            psds.append((f, p, len(sel)))
        arrays.append(EpisodeArrays(ep.index, t_s, sel.pos, raw["jerk"] / dt ** 3,
                                    t_s[seam_idx], raw["seam"], block["jerk_si"]["rms"], f, p))
        for i, v in zip(seam_idx, raw["seam"]):
            seam_rows.append((ep.index, int(i), float(t_s[i]), float(v), int(sel.log_ns[i])))
    overall = _pool(raws, sparcs, dt, n_total)
    if psds:
        w = np.array([n for _, _, n in psds], dtype=float)
        overall_psd = (psds[0][0], np.average(np.stack([p for _, p, _ in psds]), axis=0,
                                              weights=w))
    else:
        overall_psd = (np.zeros(0), np.zeros(0))
    overall["psd"] = {"f_hz": overall_psd[0].tolist(), "power": overall_psd[1].tolist(),
                      "nperseg": PSD_NPERSEG}
    overall["dt_s"] = dt
    overall["rate_hz"] = 1.0 / dt
    overall["episodes"] = ep_metrics
    return overall, arrays, seam_rows


def _strategy_at(events: list[tuple[int, str]], log_ns: int) -> str:
    if not events:
        return "unknown"
    label = events[0][1]
    for t, lab in events:
        if t > log_ns:
            break
        label = lab
    return label


@dataclass
class Analysis:
    """Result of :func:`analyze`: ``metrics`` (JSON-ready) and plot arrays per stream."""

    metrics: dict
    command_arrays: list[EpisodeArrays]
    measured_arrays: list[EpisodeArrays]
    data: BagData


def default_window(data: BagData, blend_steps: int | None = None) -> int:
    """Seam window (ticks) for ``data``: ``blend_steps`` (default: the executor default)
    chunk steps at the recorded ticks per chunk step (1 when the bag has no chunks)."""
    from hermite_vla_ros.executor.config import ExecutorConfig

    steps = ExecutorConfig.blend_steps if blend_steps is None else blend_steps
    per_step = 1.0
    if data.chunks and len(data.command) >= 2 and data.chunks[0].step_ns > 0:
        per_step = data.chunks[0].step_ns / float(np.median(np.diff(data.command.stamp_ns)))
    return SW.window_ticks(steps, per_step)


def analyze(data: BagData, window_ticks: int | None = None) -> Analysis:
    """Analyse one arm of a decoded bag (``window_ticks``: window of the windowed seam
    metrics, default :func:`default_window`).

    Returns:
        :class:`Analysis`; ``metrics`` holds the commanded-translation metrics at top level
        (``seam``, ``interior``, ``rho``, ``jerk``, ``sparc``, ``n_seams``, ``n_steps``, ...),
        ``episodes`` (per episode), ``seams`` (per-seam table), ``measured`` (the same on
        ``/<arm>/ee_pose``, or None), ``units`` and ``notes``.
    """
    notes = list(data.notes.messages)
    cmd = data.command
    t0 = int(cmd.stamp_ns[0])
    episodes = parse_episodes(data.episodes, int(cmd.log_ns.min()), int(cmd.log_ns.max()), notes)
    k = default_window(data) if window_ticks is None else int(window_ticks)
    overall, cmd_arrays, seam_rows = stream_analysis(cmd, data.seam_stamp_ns, episodes, t0, notes,
                                                     "command", k)
    interior_med = overall["interior"]["median"]
    seams = [{"t_s": t, "episode": e, "tick": i, "magnitude": v,
              "magnitude_si": v / overall["dt_s"] ** 2,
              "ratio_to_interior": v / interior_med if interior_med else float("nan"),
              "strategy": _strategy_at(data.strategy_events, log)}
             for e, i, t, v, log in seam_rows]
    labels = Counter(s["strategy"] for s in seams) or Counter(
        e[1] for e in data.strategy_events)
    measured = None
    meas_arrays: list[EpisodeArrays] = []
    if data.measured is not None and len(data.measured) >= 4:
        measured, meas_arrays, _ = stream_analysis(data.measured, data.seam_stamp_ns, episodes,
                                                   t0, notes, "measured", k)
    metrics = dict(overall)
    metrics.update({
        "bag": data.path, "arm": data.arm, "arms": data.arms,
        "strategy": labels.most_common(1)[0][0] if labels else "unknown",
        "n_episodes": len(overall["episodes"]), "seams": seams, "measured": measured,
        "units": UNITS, "truncated": data.notes.truncated, "notes": notes,
        "duration_s": (int(cmd.stamp_ns[-1]) - t0) * 1e-9,
    })
    return Analysis(_clean(metrics), cmd_arrays, meas_arrays, data)


def analyze_bag(path: str | Path, arm: str | None = None,
                window_ticks: int | None = None) -> Analysis:
    """Read and analyse a bag (see :func:`vla_contracts.bags.reader.read_bag`; chunks are not
    decoded, so the default seam window assumes one control tick per chunk step: pass
    ``window_ticks`` for a faster control loop)."""
    return analyze(read_bag(path, arm, chunks=False, measured=True), window_ticks)
