"""Log a bag to a Rerun recording: EE paths, every chunk's planned path at its arrival time,
seams and jerk (timeline ``time``, seconds since the first command stamp).

Entities: ``world/<arm>/commanded`` and ``world/<arm>/measured`` (whole path, static, and the
current point over time), ``world/<arm>/chunk`` (planned path of the latest chunk: its
translation deltas summed from the commanded position at arrival), ``world/<arm>/seams``
(points where handovers happened), ``plots/<arm>/jerk`` (m/s^3), ``plots/<arm>/seam_step``
(m/step) and ``log/seams`` (text events).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from hermite_vla_ros.analysis import metrics as M
from vla_contracts.bags.reader import BagData, read_bag
from vla_contracts.bags.episodes import match_seams
from vla_contracts.chunk_spec import SMOOTH_CHANNELS

TIMELINE = "time"


def chunk_paths(data: BagData, clock_offset_ns: int) -> list[tuple[float, np.ndarray]]:
    """Planned EE path (T+1 x 3, m) of every chunk for ``data.arm`` with its arrival time.

    The path starts at the commanded position of the latest tick at or before the chunk's
    arrival (recorder time minus ``clock_offset_ns``) and adds the chunk's dx, dy, dz.

    Returns:
        ``(t_s, path)`` per chunk; ``t_s`` seconds since the first command stamp.
    """
    cmd = data.command
    t0 = int(cmd.stamp_ns[0])
    cols = [f"{data.arm}_{c}" for c in SMOOTH_CHANNELS[:3]]
    out = []
    for ch in data.chunks:
        try:
            idx = [ch.joint_names.index(c) for c in cols]
        except ValueError:
            continue
        arrival = ch.log_ns - clock_offset_ns
        k = int(np.searchsorted(cmd.stamp_ns, arrival, side="right")) - 1
        start = cmd.pos[max(k, 0)]
        path = start + np.vstack([np.zeros(3), np.cumsum(ch.actions[:, idx], axis=0)])
        out.append(((arrival - t0) * 1e-9, path))
    return out


def clock_offset(data: BagData) -> int:
    """Median recorder-minus-executor clock offset of the command stream, ns."""
    return int(np.median(data.command.log_ns - data.command.stamp_ns))


def log_bag(data: BagData, rec: rr.RecordingStream) -> dict[str, int]:
    """Log one arm of a decoded bag into ``rec``; returns counts of what was logged."""
    arm = data.arm
    cmd = data.command
    t0 = int(cmd.stamp_ns[0])
    t = (cmd.stamp_ns - t0) * 1e-9
    dt = float(np.median(np.diff(cmd.stamp_ns))) * 1e-9
    base = f"world/{arm}"
    rec.log(f"{base}/commanded/path", rr.LineStrips3D([cmd.pos], colors=[[80, 160, 255]]),
            static=True)
    rec.send_columns(f"{base}/commanded/now", indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=rr.Points3D.columns(positions=cmd.pos))
    counts = {"ticks": len(cmd), "chunks": 0, "seams": 0, "measured": 0}
    if data.measured is not None and len(data.measured):
        meas = data.measured
        rec.log(f"{base}/measured/path", rr.LineStrips3D([meas.pos], colors=[[255, 160, 60]]),
                static=True)
        rec.send_columns(f"{base}/measured/now",
                         indexes=[rr.TimeColumn(TIMELINE, duration=(meas.stamp_ns - t0) * 1e-9)],
                         columns=rr.Points3D.columns(positions=meas.pos))
        counts["measured"] = len(meas)
    jerk = M.jerk_per_step(cmd.pos) / dt ** 3
    if jerk.size:
        rec.send_columns(f"plots/{arm}/jerk", indexes=[rr.TimeColumn(TIMELINE, duration=t[3:])],
                         columns=rr.Scalars.columns(scalars=jerk))
    notes: list[str] = []
    idx = match_seams(cmd.stamp_ns, data.seam_stamp_ns, notes)
    seam_v, _ = M.seam_steps(cmd.pos, idx)
    idx = idx[idx >= 2]
    if idx.size:
        rec.log(f"{base}/seams", rr.Points3D(cmd.pos[idx], colors=[[230, 40, 40]], radii=0.004),
                static=True)
        rec.send_columns(f"plots/{arm}/seam_step",
                         indexes=[rr.TimeColumn(TIMELINE, duration=t[idx])],
                         columns=rr.Scalars.columns(scalars=seam_v))
        for i, v in zip(idx, seam_v):
            rec.set_time(TIMELINE, duration=float(t[i]))
            rec.log("log/seams", rr.TextLog(f"seam at {t[i]:.3f} s: |a_t - a_(t-1)| = {v:.3e} m/step"))
        counts["seams"] = int(idx.size)
    for t_arr, path in chunk_paths(data, clock_offset(data)):
        rec.set_time(TIMELINE, duration=float(t_arr))
        rec.log(f"{base}/chunk", rr.LineStrips3D([path], colors=[[60, 200, 90]]))
        counts["chunks"] += 1
    return counts


def write_rrd(bag: str | Path, out: str | Path | None = None, arm: str | None = None,
              spawn: bool = False) -> tuple[Path | None, dict[str, dict[str, int]]]:
    """Log every arm (or ``arm``) of ``bag`` to ``out`` (``.rrd``) or a spawned viewer.

    Returns:
        ``(rrd path or None when spawned, counts per arm)``.
    """
    first = read_bag(bag, arm, chunks=False, measured=False)
    arms = [arm] if arm else first.arms
    rec = rr.RecordingStream("hermite_vla_ros", recording_id=Path(bag).name)
    path = None
    if spawn:
        rec.spawn()
    else:
        path = Path(out) if out else Path(Path(bag).name.removesuffix(".mcap") + ".rrd")
        path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(path)
    counts = {}
    has_chunks = "/action_chunk" in first.topics
    for a in arms:
        counts[a] = log_bag(read_bag(bag, a, chunks=has_chunks, measured=True), rec)
    rec.flush()
    rec.disconnect()
    return path, counts
