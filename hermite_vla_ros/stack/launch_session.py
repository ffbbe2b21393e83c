"""The launching process's side of a run of nodes (``hermite-vla stack``, ``record-demos``).

:class:`LaunchSession` sets up what both launchers need before the first node starts: the ROS
environment every child gets (localhost discovery, the private domain id, ``ROS_LOG_DIR``),
the child :class:`~hermite_vla_ros.stack.processes.ProcessGroup`, the launcher's own rclpy
context, and SIGINT / SIGTERM turned into a stop flag (:attr:`LaunchSession.stopped`) so that
the running episode ends and the children are stopped in order. :meth:`LaunchSession.close`
takes it all down again, whatever happened (a ROS shell: rclpy is imported on use).
"""
from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

from hermite_vla_ros.ros_env import ros_environment
from hermite_vla_ros.stack.processes import ProcessGroup


def recorder_summary(log: Path) -> dict | None:
    """The recorder's final per-topic counts (its ``RECORDER_SUMMARY`` log line), if any."""
    if not log.exists():
        return None
    for line in reversed(log.read_text(errors="replace").splitlines()):
        if line.startswith("RECORDER_SUMMARY "):
            return json.loads(line.removeprefix("RECORDER_SUMMARY "))
    return None


class LaunchSession:
    """Environment, children, rclpy context and signal handling of one launch.

    Args:
        domain_id: ROS_DOMAIN_ID for the children (None: the environment's / a free one).
        log_dir: where ``<node>.log`` files and ``ros/`` logs go.
        tag: prefix of the log lines (``stack``, ``record-demos``).
        log: line printer.
        on_stop: what the signal message says happens next.
    """

    def __init__(self, domain_id: int | None, log_dir: Path, tag: str, log=print,
                 on_stop: str = "stopping") -> None:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        self.log_dir = Path(log_dir)
        self.env = ros_environment(domain_id=domain_id, log_dir=self.log_dir / "ros")
        self.group = ProcessGroup(self.env, self.log_dir)
        self.stopped = False

        def on_signal(signum, _frame) -> None:
            self.stopped = True
            log(f"[{tag}] {signal.Signals(signum).name} received: {on_stop}")

        self._old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        keys = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION", "ROS_LOG_DIR")
        self._old_env = {k: os.environ.get(k) for k in keys}  # restored by close()
        os.environ.update({k: self.env[k] for k in keys})
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=int(self.env["ROS_DOMAIN_ID"]),
                   signal_handler_options=SignalHandlerOptions.NO)

    @property
    def domain_id(self) -> str:
        return self.env["ROS_DOMAIN_ID"]

    def close(self, node, result, stop_order: list[str] | tuple[str, ...], timeout_s: float,
              recorder: bool) -> None:
        """Close the launcher's node and context, then stop every child in ``stop_order``
        (exit codes, escalations and the recorder's summary into ``result``), and restore
        the signal handlers; the children are stopped whatever happens first."""
        import rclpy

        try:
            node.close()
            rclpy.try_shutdown(context=self.ctx)
        finally:
            if result.episodes:
                time.sleep(1.0)  # let the recorder take in the last episode's messages
            result.exit_codes = self.group.stop_all(stop_order, timeout_s, pause_s=0.5)
            result.escalated = {n: c.escalated for n, c in self.group.children.items()
                                if c.escalated}
            if recorder:
                result.recorder = recorder_summary(self.log_dir / "recorder_node.log")
            for s, h in self._old.items():
                signal.signal(s, h)
            for k, v in self._old_env.items():  # the host process's environment as it was
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
