"""Timer lateness of the real ``chunk_executor_node`` at a high control rate (rclpy, no policy).

The node runs unchanged on its own ``SingleThreadedExecutor`` thread (as on the robot, where
it is a process of its own) with ``executor.control_rate_hz`` set; a harness node in a
process of its own (``--harness process``, the default: as on the robot) or on a second thread
of the node's process (``--harness thread``: sharing the node's GIL) plays driver and policy:
it publishes the measured pose and gripper state (``--pose-rate``, default the control
rate: a driver publishes them every driver tick) and answers every
chunk request at once with a :class:`~hermite_vla_ros.bench.synthetic.FlatPolicy` chunk
stamped with the request's stamp (so the chunks' seams jump, as in ``bench-executor``). The
node's tick callback is wrapped (a subclass, the node itself is not changed) to record, at
its start, ``Timer.time_until_next_call``: rcl has already moved the timer's next call one
period on, so the callback started ``period - time_until_next_call`` after its due time
(its *lateness*, modulo a period; periods skipped entirely are counted from the intervals).

Usage (a ROS 2 Jazzy environment; localhost discovery on a domain in 150..199)::

    python -m hermite_vla_ros.bench.executor_node_timer --rate 1000 --seconds 5 --blend ruckig
    python -m hermite_vla_ros.bench.executor_node_timer --blend centred --harness process thread
    python -m hermite_vla_ros.bench.executor_node_timer --blend centred --thread-priority 0 50
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

import numpy as np


def _quantiles(x: list[float]) -> dict[str, float]:
    a = np.asarray(x, float) * 1e6
    if a.size == 0:
        return {"n": 0, "p50_us": float("nan"), "p99_us": float("nan"), "max_us": float("nan")}
    return {"n": int(a.size), "p50_us": float(np.median(a)),
            "p99_us": float(np.percentile(a, 99)), "max_us": float(a.max())}


def _make_harness(ctx, spec, pose_rate_hz: float):
    """The harness node (driver and policy stand-in, see the module docstring)."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from std_msgs.msg import Float64, Header
    from trajectory_msgs.msg import JointTrajectory

    from hermite_vla_ros.bench.synthetic import HOME, FlatPolicy
    from hermite_vla_ros.messages import chunk_to_msg, from_stamp, pose_to_msg
    from vla_contracts import topics as T

    class Harness(Node):
        def __init__(self, context) -> None:
            super().__init__("executor_timer_harness", context=context)
            self.policy, self.k = FlatPolicy(), 0
            self.chunk_pub = self.create_publisher(JointTrajectory, T.ACTION_CHUNK, 10)
            self.pose_pub = self.create_publisher(PoseStamped, T.ee_pose("arm"), 10)
            self.grip_pub = self.create_publisher(Float64, T.gripper_state("arm"), 10)
            self.create_subscription(Header, T.CHUNK_REQUEST, self._request, 10)
            self.create_timer(1.0 / pose_rate_hz, self._pose)

        def _pose(self) -> None:
            now = self.get_clock().now().nanoseconds * 1e-9
            self.pose_pub.publish(pose_to_msg(HOME, now, "base"))
            self.grip_pub.publish(Float64(data=0.0))

        def _request(self, msg: Header) -> None:
            stamp = from_stamp(msg.stamp)
            self.chunk_pub.publish(chunk_to_msg(self.policy.chunk(self.k, stamp, spec), stamp,
                                                spec))
            self.k += 1

    return Harness(ctx)


def _harness_process(domain_id: int, log_dir: str, seconds: float, pose_rate_hz: float) -> None:
    """The harness spun in a process of its own for ``seconds`` (s), as on the robot where
    driver and policy are other processes (no shared GIL with the node)."""
    from hermite_vla_ros.ros_env import apply_ros_environment

    apply_ros_environment(domain_id, log_dir=log_dir)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from vla_contracts.chunk_spec import ChunkSpec

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    harness = _make_harness(ctx, ChunkSpec(T=50, W=20, rate_hz=30.0), pose_rate_hz)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(harness)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    harness.destroy_node()
    rclpy.shutdown(context=ctx)


def node_timer_lateness(blend: str = "ruckig", rate_hz: float = 1000.0, seconds: float = 5.0,
                        warmup_s: float = 2.0, domain_id: int | None = None,
                        harness: str = "process", pose_rate_hz: float | None = None,
                        thread_priority: int = 0) -> dict[str, Any]:
    """Spin the executor node at ``rate_hz`` for ``warmup_s + seconds`` (s) against the
    harness (``process``: a process of its own; ``thread``: a second thread of this one,
    sharing the GIL with the node) publishing the measured pose and gripper at
    ``pose_rate_hz`` (default ``rate_hz``), with ``executor.thread_priority`` set to
    ``thread_priority`` (0 = normal scheduler, 1..99 = SCHED_FIFO; this process's main thread
    then keeps it); return the tick callbacks' lateness and compute
    time (us) over the last ``seconds``, all ticks and seam ticks, and the periods skipped.
    The node is spun the way :func:`hermite_vla_ros.nodes.node_main.run_node` spins it.

    Raises:
        RuntimeError: the node never started running chunks (no seam in the window).
    """
    from hermite_vla_ros.ros_env import apply_ros_environment

    if harness not in ("process", "thread"):
        raise ValueError(f"harness {harness!r}; allowed: 'process', 'thread'")
    domain = domain_id if domain_id is not None else random.randint(150, 199)
    log_dir = os.environ.get("ROS_LOG_DIR") or tempfile.mkdtemp(prefix="hvr_node_timer_")
    apply_ros_environment(domain, log_dir=log_dir)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from hermite_vla_ros.nodes.chunk_executor_node import ChunkExecutorNode
    from hermite_vla_ros.nodes.node_main import SIGNAL_POLL_S, freeze_startup_objects
    from vla_contracts.chunk_spec import ChunkSpec

    spec = ChunkSpec(T=50, W=20, rate_hz=30.0)
    period = 1.0 / rate_hz
    records: list[tuple[float, float, float, bool, float]] = []
    # (start, lateness, compute up to the published command, seam, after_tick)

    class TimedNode(ChunkExecutorNode):
        def _on_tick(self) -> None:
            t0 = time.perf_counter()
            left = self._timer.time_until_next_call()
            seams = self.core.stats.seams
            self._t_out = None
            super()._on_tick()
            t2 = time.perf_counter()
            late = period - (left or 0) * 1e-9
            t1 = self._t_out if self._t_out is not None else t2
            records.append((t0, late, t1 - t0, self.core.stats.seams != seams, t2 - t1))

        def _after_tick(self) -> None:
            self._t_out = time.perf_counter()
            super()._after_tick()

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    params = [Parameter("chunk.T", value=spec.T), Parameter("chunk.W", value=spec.W),
              Parameter("chunk.rate_hz", value=spec.rate_hz),
              Parameter("executor.control_rate_hz", value=float(rate_hz)),
              Parameter("executor.blend", value=blend),
              Parameter("executor.autostart", value=True),
              Parameter("executor.thread_priority", value=int(thread_priority)),
              Parameter("driver.mujoco.control_hz", value=float(rate_hz)),  # the config checks
              Parameter("driver.mujoco.physics_hz", value=float(rate_hz))]  # these agree
    node = TimedNode(context=ctx, parameter_overrides=params)
    pose_rate = float(pose_rate_hz or rate_hz)
    proc, harness_node, harness_ex, harness_thread = None, None, None, None
    if harness == "thread":
        harness_node = _make_harness(ctx, spec, pose_rate)
        harness_ex = SingleThreadedExecutor(context=ctx)
        harness_ex.add_node(harness_node)
        harness_thread = threading.Thread(target=harness_ex.spin, daemon=True)
        harness_thread.start()
    else:
        proc = multiprocessing.get_context("spawn").Process(
            target=_harness_process, args=(domain, log_dir, warmup_s + seconds + 2.0, pose_rate),
            daemon=True)
        proc.start()
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    freeze_startup_objects()
    try:  # the node's loop of run_node, on this (the main) thread
        end_at = time.monotonic() + warmup_s + seconds
        while time.monotonic() < end_at:
            ex.spin_once(timeout_sec=SIGNAL_POLL_S)
    finally:
        ex.shutdown(timeout_sec=5.0)
        if harness_ex is not None:
            harness_ex.shutdown(timeout_sec=5.0)
            harness_thread.join(timeout=5.0)
            harness_node.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        if proc is not None:
            proc.join(timeout=10.0)
            if proc.is_alive():
                proc.kill()
    end = records[-1][0] if records else 0.0
    window = [r for r in records if r[0] >= end - seconds]
    if not any(r[3] for r in window):
        raise RuntimeError(f"no seam in the last {seconds:g} s: the node did not run chunks "
                           f"({len(records)} ticks; stats {node.core.stats})")
    starts = np.array([r[0] for r in window])
    skipped = int(np.sum(np.maximum(np.round(np.diff(starts) / period) - 1, 0)))
    return {"blend": blend, "harness": harness, "rate_hz": rate_hz, "pose_rate_hz": pose_rate,
            "thread_priority": thread_priority,
            "seconds": seconds,
            "ticks": len(window),
            "expected_ticks": int(round(seconds * rate_hz)), "skipped_periods": skipped,
            "late_ticks": node.core.stats.late_ticks,  # (whole run) resumed from rest
            "lateness": _quantiles([r[1] for r in window]),
            "seam_lateness": _quantiles([r[1] for r in window if r[3]]),
            "compute": _quantiles([r[2] for r in window]),
            "seam_compute": _quantiles([r[2] for r in window if r[3]]),
            "after_tick": _quantiles([r[4] for r in window]),
            "load_average": [round(x, 2) for x in os.getloadavg()]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rate", type=float, default=1000.0, help="control rate (Hz)")
    p.add_argument("--seconds", type=float, default=5.0, help="measured seconds")
    p.add_argument("--blend", nargs="+", default=["ruckig"], help="seam strategies, one run each")
    p.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID (default 150..199)")
    p.add_argument("--harness", choices=("process", "thread"), nargs="+", default=["process"],
                   help="where the driver/policy harness runs: a process of its own (as on "
                        "the robot) or a thread of the node's process (sharing its GIL)")
    p.add_argument("--pose-rate", type=float, default=None,
                   help="measured pose + gripper rate of the harness (Hz; default: --rate, as a "
                        "driver publishing every driver tick)")
    p.add_argument("--thread-priority", type=int, nargs="+", default=[0],
                   help="executor.thread_priority, one run each (0 = normal scheduler, "
                        "1..99 = SCHED_FIFO; each run is a process of its own)")
    args = p.parse_args(argv)
    runs = [(w, b, pr) for w in args.harness for b in args.blend for pr in args.thread_priority]
    if len(runs) == 1:
        print(json.dumps(node_timer_lateness(runs[0][1], args.rate, args.seconds,
                                             domain_id=args.domain, harness=runs[0][0],
                                             pose_rate_hz=args.pose_rate,
                                             thread_priority=runs[0][2])))
        return 0
    for where, blend, priority in runs:  # a fresh process each: the scheduling stays with it
        cmd = [sys.executable, "-m", "hermite_vla_ros.bench.executor_node_timer", "--rate", str(args.rate), "--seconds",
               str(args.seconds), "--blend", blend, "--harness", where,
               "--thread-priority", str(priority)]
        cmd += ["--domain", str(args.domain)] if args.domain is not None else []
        cmd += ["--pose-rate", str(args.pose_rate)] if args.pose_rate is not None else []
        out = subprocess.run(cmd, capture_output=True, text=True, check=False)
        lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
        if out.returncode or not lines:
            raise RuntimeError(f"{' '.join(cmd)} failed ({out.returncode}): {out.stderr[-2000:]}")
        print(lines[-1], flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
