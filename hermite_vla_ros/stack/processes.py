"""Start the stack's nodes as child processes and stop them cleanly. Pure Python (no rclpy).

Each child runs in its own session (so a terminal Ctrl-C reaches only the launcher, which
then stops the children in order), with the ROS environment from
:func:`hermite_vla_ros.ros_env.ros_environment` and its stdout/stderr in
``<log_dir>/<name>.log``. Stopping sends SIGINT, waits, then escalates to SIGTERM and SIGKILL.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child before exec (Linux): SIGTERM it when the launching process dies, however
    it dies (a SIGKILLed launcher or test must not leave nodes running on the machine)."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)

NODE_MODULES = {
    "driver_node": "hermite_vla_ros.nodes.driver_node",
    "policy_node": "hermite_vla_ros.nodes.policy_node",
    "chunk_executor_node": "hermite_vla_ros.nodes.chunk_executor_node",
    "recorder_node": "hermite_vla_ros.nodes.recorder_node",
    "foxglove_bridge_node": "hermite_vla_ros.nodes.foxglove_bridge_node",  # only with --foxglove
    "teleop_node": "hermite_vla_ros.nodes.teleop_node",  # hermite-vla record-demos only
}
# recorder first (subscribed before anything publishes); recorder last on the way down
START_ORDER = ["recorder_node", "driver_node", "policy_node", "chunk_executor_node"]
STOP_ORDER = ["chunk_executor_node", "policy_node", "driver_node", "recorder_node"]


def node_overrides(name: str, *, sim: bool, bag: str, checkpoint: str = "") -> dict[str, object]:
    """The ``-p key:=value`` parameters one node gets on top of the platform YAML, the same
    for ``hermite-vla stack`` and ``launch/stack.launch.py``.

    Args:
        name: node name (``recorder_node``, ``driver_node``, ``policy_node``,
            ``chunk_executor_node``).
        sim: the driver backend is simulated (MuJoCo): every node but the driver then runs
            with ``use_sim_time`` on the driver's ``/clock``.
        bag: the recorder's bag directory (``bag_path``).
        checkpoint: ``policy.checkpoint`` for policy_node ("" = keep the YAML's).

    Raises:
        ValueError: unknown node name (lists the known ones).
    """
    if name not in NODE_MODULES:
        raise ValueError(f"unknown node {name!r}; known nodes: {list(NODE_MODULES)}")
    overrides: dict[str, object] = {}
    if sim and name != "driver_node":
        overrides["use_sim_time"] = True
    if name == "recorder_node":
        overrides["bag_path"] = bag
    if name == "policy_node" and checkpoint:
        overrides["policy.checkpoint"] = checkpoint
    return overrides


def node_command(name: str, params_file: str | Path, overrides: dict[str, object] | None = None,
                 python: str | None = None) -> list[str]:
    """argv that runs one node's ``main()`` (what its console script does) with the params
    file and ``-p key:=value`` overrides.

    Raises:
        ValueError: unknown node name (lists the known ones).
    """
    if name not in NODE_MODULES:
        raise ValueError(f"unknown node {name!r}; known nodes: {list(NODE_MODULES)}")
    # a stop (SIGINT) that arrives while the node's modules are still imported is a clean stop
    code = (f"import sys\ntry:\n    from {NODE_MODULES[name]} import main\n"
            "except KeyboardInterrupt:\n    sys.exit(0)\nsys.exit(main())")
    argv = [python or sys.executable, "-c", code, "--ros-args", "--params-file", str(params_file)]
    for key, value in (overrides or {}).items():
        text = ("true" if value else "false") if isinstance(value, bool) else str(value)
        argv += ["-p", f"{key}:={text}"]
    return argv


@dataclass
class Child:
    """One started node process."""

    name: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen
    returncode: int | None = None
    escalated: list[str] = field(default_factory=list)  # signals beyond SIGINT it needed


class ProcessGroup:
    """The stack's child processes, started in order and stopped in a given order."""

    def __init__(self, env: dict[str, str], log_dir: str | Path, cwd: str | Path | None = None) -> None:
        self.env = env
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.cwd = cwd
        self.children: dict[str, Child] = {}

    def start(self, name: str, argv: list[str], new_session: bool = True) -> Child:
        """Start one child (own session, output to ``<log_dir>/<name>.log``). With
        ``new_session=False`` it stays in the terminal's session and reads its stdin (the
        keyboard teleop device)."""
        if name in self.children:
            raise ValueError(f"{name} was started already")
        log_path = self.log_dir / f"{name}.log"
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(argv, env=self.env, cwd=self.cwd, stdout=log,
                                    stderr=subprocess.STDOUT, start_new_session=new_session,
                                    preexec_fn=_die_with_parent)
        child = Child(name, argv, log_path, proc)
        self.children[name] = child
        return child

    def exited(self) -> dict[str, int]:
        """Children that have exited on their own so far: name -> return code."""
        return {n: c.proc.returncode for n, c in self.children.items() if c.proc.poll() is not None}

    def log_tail(self, name: str, lines: int = 20) -> str:
        """Last lines of a child's log (for error messages)."""
        path = self.children[name].log_path
        text = path.read_text(errors="replace") if path.exists() else ""
        return "\n".join(text.splitlines()[-lines:])

    def last_line(self, name: str) -> str:
        """A child's last non-empty log line: a node's one-line start-up error (or, for a
        bug, the exception line of its traceback)."""
        lines = [line for line in self.log_tail(name, 50).splitlines() if line.strip()]
        return lines[-1].strip() if lines else "(no output)"

    def stop(self, name: str, timeout_s: float) -> int:
        """SIGINT, wait ``timeout_s``; then SIGTERM, wait; then SIGKILL. Returns the exit code."""
        child = self.children[name]
        proc = child.proc
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if proc.poll() is not None:
                break
            if sig != signal.SIGINT:
                child.escalated.append(sig.name)
            try:
                os.kill(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                continue
        child.returncode = proc.wait()
        return child.returncode

    def stop_all(self, order: list[str], timeout_s: float, pause_s: float = 0.0) -> dict[str, int]:
        """Stop children in ``order`` (others afterwards); ``pause_s`` between them lets the
        last messages of a stopped node reach the ones still running."""
        names = [n for n in order if n in self.children] + [n for n in self.children if n not in order]
        codes = {}
        for i, name in enumerate(names):
            if i and pause_s:
                time.sleep(pause_s)
            codes[name] = self.stop(name, timeout_s)
        return codes
