"""Write synthetic bags with the stack's real message types (rosbags typestore, MCAP storage).

Used by tests (signals with known answers) and by ``hermite-vla bench-analysis``. The bags
have the same topics, types and stamp conventions as a recorded run (docs/design.md contracts), so
everything that reads them also reads a real recording.
"""
from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from vla_contracts import topics as T
from vla_contracts.chunk_spec import DEFAULT_CHANNELS

_TS = get_typestore(Stores.ROS2_JAZZY)
_t = _TS.types


@dataclass
class Recording:
    """Tick-level content of a synthetic run (one arm); times are integer nanoseconds.

    Attributes:
        tick_ns: (N,) command stamps (executor clock).
        cmd_pos: (N, 3) commanded EE positions, m; ``cmd_quat`` (N, 4) xyzw (identity if None).
        seam_ns: stamps of the first tick taken from each new chunk.
        meas_ns / meas_pos: measured EE pose stream (optional).
        chunks: ``(stamp_ns, log_ns, actions T x 7)`` per ``/action_chunk``.
        episodes: ``(log_ns, text)`` ``/episode`` events.
        strategy: seam strategy label published in ``/diagnostics`` (key ``blend``), or None.
        log_offset_ns: recorder clock minus executor clock.
        image_hz: rate of a small ``/camera/wrist/image_raw`` stream (0 = none); it lets tests
            and the benchmark check that analysis skips topics it does not need.
        dt_ns: chunk step period for ``time_from_start``.
    """

    arm: str
    tick_ns: np.ndarray
    cmd_pos: np.ndarray
    cmd_quat: np.ndarray | None = None
    seam_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    meas_ns: np.ndarray | None = None
    meas_pos: np.ndarray | None = None
    chunks: list[tuple[int, int, np.ndarray]] = field(default_factory=list)
    episodes: list[tuple[int, str]] = field(default_factory=list)
    strategy: str | None = None
    log_offset_ns: int = 0
    image_hz: float = 0.0
    dt_ns: int = 33_333_333


def _time(ns: int):
    return _t["builtin_interfaces/msg/Time"](sec=int(ns) // 1_000_000_000,
                                              nanosec=int(ns) % 1_000_000_000)


def _header(ns: int, frame: str = "base"):
    return _t["std_msgs/msg/Header"](stamp=_time(ns), frame_id=frame)


def _pose_stamped(ns: int, p: np.ndarray, q: np.ndarray):
    g = "geometry_msgs/msg/"
    pose = _t[g + "Pose"](position=_t[g + "Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
                          orientation=_t[g + "Quaternion"](x=float(q[0]), y=float(q[1]),
                                                           z=float(q[2]), w=float(q[3])))
    return _t[g + "PoseStamped"](header=_header(ns), pose=pose)


def _trajectory(ns: int, actions: np.ndarray, names: list[str], dt_ns: int):
    pts = []
    for i, row in enumerate(actions):
        tfs = (i + 1) * dt_ns
        pts.append(_t["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=np.asarray(row, dtype=np.float64), velocities=np.zeros(0),
            accelerations=np.zeros(0), effort=np.zeros(0),
            time_from_start=_t["builtin_interfaces/msg/Duration"](
                sec=tfs // 1_000_000_000, nanosec=tfs % 1_000_000_000)))
    return _t["trajectory_msgs/msg/JointTrajectory"](header=_header(ns), joint_names=names,
                                                     points=pts)


def _diag(label: str):
    d = "diagnostic_msgs/msg/"
    status = _t[d + "DiagnosticStatus"](level=b"\x00"[0], name="chunk_executor", message="ok",
                                        hardware_id="", values=[_t[d + "KeyValue"](key="blend",
                                                                                  value=label)])
    return _t[d + "DiagnosticArray"](header=_header(0), status=[status])


def write_bag(path: str | Path, rec: Recording, *, bare_mcap: bool = False,
              more_arms: tuple[Recording, ...] = ()) -> Path:
    """Write ``rec`` as a rosbag2 directory (or, with ``bare_mcap``, a single ``.mcap`` file).

    ``more_arms`` adds other arms' ``ee_command`` / ``ee_pose`` streams (their seams, chunks,
    episodes and diagnostics are not written: a run has one executor).

    Returns:
        The path written (directory, or the ``.mcap`` file).
    """
    path = Path(path)
    target_dir = Path(tempfile.mkdtemp(prefix="synth_bag_")) / "bag" if bare_mcap else path
    ser = _TS.serialize_cdr
    off = rec.log_offset_ns
    quat = rec.cmd_quat if rec.cmd_quat is not None else np.tile([0.0, 0.0, 0.0, 1.0],
                                                                 (len(rec.tick_ns), 1))
    with Writer(target_dir, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        pose_t, head_t = "geometry_msgs/msg/PoseStamped", "std_msgs/msg/Header"
        c_cmd = w.add_connection(T.ee_command(rec.arm), pose_t, typestore=_TS)
        c_seam = w.add_connection(T.SEAM, head_t, typestore=_TS)
        out: list[tuple[int, object, bytes]] = []
        for ns, p, q in zip(rec.tick_ns, rec.cmd_pos, quat):
            out.append((int(ns) + off, c_cmd, ser(_pose_stamped(int(ns), p, q), pose_t)))
        for ns in rec.seam_ns:
            out.append((int(ns) + off, c_seam, ser(_header(int(ns)), head_t)))
        if rec.meas_ns is not None:
            c_meas = w.add_connection(T.ee_pose(rec.arm), pose_t, typestore=_TS)
            ident = np.array([0.0, 0.0, 0.0, 1.0])
            for ns, p in zip(rec.meas_ns, rec.meas_pos):
                out.append((int(ns) + off, c_meas, ser(_pose_stamped(int(ns), p, ident), pose_t)))
        for other in more_arms:
            c_o = w.add_connection(T.ee_command(other.arm), pose_t, typestore=_TS)
            q_o = other.cmd_quat if other.cmd_quat is not None else np.tile(
                [0.0, 0.0, 0.0, 1.0], (len(other.tick_ns), 1))
            for ns, p, q in zip(other.tick_ns, other.cmd_pos, q_o):
                out.append((int(ns) + off, c_o, ser(_pose_stamped(int(ns), p, q), pose_t)))
            if other.meas_ns is not None:
                c_om = w.add_connection(T.ee_pose(other.arm), pose_t, typestore=_TS)
                ident = np.array([0.0, 0.0, 0.0, 1.0])
                for ns, p in zip(other.meas_ns, other.meas_pos):
                    out.append((int(ns) + off, c_om,
                                ser(_pose_stamped(int(ns), p, ident), pose_t)))
        if rec.chunks:
            jt = "trajectory_msgs/msg/JointTrajectory"
            c_chunk = w.add_connection(T.ACTION_CHUNK, jt, typestore=_TS)
            names = [f"{rec.arm}_{c}" for c in DEFAULT_CHANNELS]
            for stamp, log, actions in rec.chunks:
                out.append((int(log) + off, c_chunk,
                            ser(_trajectory(int(stamp), actions, names, rec.dt_ns), jt)))
        if rec.episodes:
            c_ep = w.add_connection(T.EPISODE, "std_msgs/msg/String", typestore=_TS)
            for log, text in rec.episodes:
                out.append((int(log) + off, c_ep,
                            ser(_t["std_msgs/msg/String"](data=text), "std_msgs/msg/String")))
        t0, t1 = int(rec.tick_ns[0]), int(rec.tick_ns[-1])
        if rec.strategy is not None:
            dt = "diagnostic_msgs/msg/DiagnosticArray"
            c_diag = w.add_connection(T.DIAGNOSTICS, dt, typestore=_TS)
            payload = ser(_diag(rec.strategy), dt)
            for ns in range(t0, t1 + 1, 1_000_000_000):
                out.append((ns + off, c_diag, payload))
        if rec.image_hz > 0:
            it = "sensor_msgs/msg/Image"
            c_img = w.add_connection(T.camera_image("wrist"), it, typestore=_TS)
            pix = np.zeros(64 * 64 * 3, dtype=np.uint8)
            for ns in range(t0, t1 + 1, int(1e9 / rec.image_hz)):
                img = _t[it](header=_header(ns, "wrist"), height=64, width=64, encoding="rgb8",
                             is_bigendian=0, step=192, data=pix)
                out.append((ns + off, c_img, ser(img, it)))
        out.sort(key=lambda e: e[0])
        for log, conn, data in out:
            w.write(conn, log, data)
    if not bare_mcap:
        return path
    mcap = next(target_dir.glob("*.mcap"))
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(mcap), str(path))
    shutil.rmtree(target_dir.parent, ignore_errors=True)
    return path


def seam_stream(n_chunks: int, W: int, c: float, ratio: float, *, dt: float = 1 / 30,
                T_steps: int | None = None, arm: str = "arm", n_episodes: int = 0,
                start_ns: int = 1_000_000_000_000, measured_lag: int = 0,
                strategy: str | None = "none", image_hz: float = 0.0) -> Recording:
    """A chunk stream with known seam discontinuity.

    Every interior step changes the commanded translation delta by exactly ``c`` (m/step)
    and every handover step by exactly ``ratio * c``, so ``rho == ratio`` by construction.
    Chunk k ramps its x-delta up (k even) or down (k odd); handovers jump along y with
    alternating sign, which keeps the path bounded for any length.

    Args:
        n_chunks: chunks executed; ``n_chunks * W`` ticks.
        W: steps executed per chunk.
        c: interior step change of the delta, m/step.
        ratio: seam step change over interior step change.
        dt: control period, s.
        T_steps: chunk length written to ``/action_chunk`` (default ``2 * W``).
        n_episodes: split the run into this many ``/episode`` start/end pairs (0 = none).
        measured_lag: measured pose = commanded pose this many ticks earlier (0 = no stream).
        strategy: label in ``/diagnostics``.
        image_hz: camera stream rate (0 = none).
    """
    T_steps = T_steps or 2 * W
    deltas = np.zeros((n_chunks * W, 3))
    chunks = []
    dt_ns = int(round(dt * 1e9))
    b = np.array([0.002, 0.0, 0.0])
    tick_ns = start_ns + dt_ns * np.arange(n_chunks * W, dtype=np.int64)
    for k in range(n_chunks):
        u = np.array([1.0 if k % 2 == 0 else -1.0, 0.0, 0.0])
        if k > 0:
            s = np.array([0.0, 1.0 if k % 2 else -1.0, 0.0])
            b = deltas[k * W - 1] + ratio * c * s
        steps = b + c * np.arange(T_steps)[:, None] * u
        deltas[k * W:(k + 1) * W] = steps[:W]
        actions = np.zeros((T_steps, 7))
        actions[:, :3] = steps
        stamp = int(tick_ns[k * W]) - 3 * dt_ns
        chunks.append((stamp, int(tick_ns[k * W]) - dt_ns // 2, actions))
    pos = np.array([0.4, 0.0, 0.4]) + np.cumsum(deltas, axis=0)
    # like the executor, the first chunk's takeover (tick 0) is a seam too
    rec = Recording(arm=arm, tick_ns=tick_ns, cmd_pos=pos, seam_ns=tick_ns[::W].copy(),
                    chunks=chunks, strategy=strategy, image_hz=image_hz, dt_ns=dt_ns,
                    log_offset_ns=2_000_000)
    if measured_lag > 0:
        rec.meas_ns = tick_ns.copy()
        rec.meas_pos = np.concatenate([np.repeat(pos[:1], measured_lag, axis=0),
                                       pos[:-measured_lag]])
    if n_episodes > 0:
        bounds = np.linspace(0, len(tick_ns), n_episodes + 1).astype(int)
        for e in range(n_episodes):
            first, last = int(tick_ns[bounds[e]]), int(tick_ns[bounds[e + 1] - 1])
            rec.episodes.append((first - dt_ns // 4, f"start {e}"))
            rec.episodes.append((last + dt_ns // 4, f"end {e} success stages=1"))
    return rec


def path_recording(pos: np.ndarray, *, dt: float = 1 / 30, arm: str = "arm",
                   seam_every: int = 0, start_ns: int = 1_000_000_000_000) -> Recording:
    """A recording of an arbitrary commanded path ``pos`` (N x 3), optional seams every
    ``seam_every`` ticks."""
    dt_ns = int(round(dt * 1e9))
    tick_ns = start_ns + dt_ns * np.arange(len(pos), dtype=np.int64)
    seams = tick_ns[seam_every::seam_every].copy() if seam_every else np.zeros(0, np.int64)
    return Recording(arm=arm, tick_ns=tick_ns, cmd_pos=np.asarray(pos, float), seam_ns=seams,
                     dt_ns=dt_ns)
