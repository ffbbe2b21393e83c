"""The real stack for the fault-injection suite (test_fault_suite_*.py), with its fault injectors.

:class:`FaultStack` runs driver_node (MuJoCo stand-in, lock-step ``/clock``), policy_node
(``remote`` backend), chunk_executor_node and recorder_node as separate processes on a ROS
domain probed free, exactly as ``hermite-vla stack`` starts them (same argv, same overrides),
and the policy server in this process (:class:`policy_server.server.server.ServerThread`)
serving the real policy of an untrained checkpoint. One node of ours, the :class:`Observer`,
records what a tester needs and injects the faults:

- records every ``/arm/ee_command`` (stamp s, position m, quaternion xyzw), every
  ``/diagnostics`` status by name and counts ``/action_chunk``;
- relays the driver's camera images to the topics the policy node reads
  (``policy.camera_map`` = ``<cam>=fault_<cam>``), so a test can stop the camera stream
  (``relay_cameras = False``) without stopping the driver;
- publishes on ``/action_chunk`` (malformed and wild chunks), ``/clock`` (a clock jump) and
  ``/arm/ee_command`` (a target outside the driver box: a driver fault).

The fault-injecting policy :class:`FaultPolicy` wraps the real policy: ``delay_s`` makes each
inference that much slower, ``scale`` multiplies the actions the network produced (wild
chunks). It is the fault, not a stand-in for one of our parts.

Times: ``stamp`` = stack clock (sim s); waits are wall-clock liveness bounds (s).
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fault_policy import FaultPolicy
from ros_fixtures import RosSession, call_service, free_domain_context, values_of, wait_for
from vla_contracts import topics as T

ROOT = Path(__file__).resolve().parent.parent
BASE_CONFIG = ROOT / "config" / "franka_sim.yaml"
ARM = "arm"
WAIT_S = 60.0  # liveness bound of every wait (a loaded 2-core machine)


@dataclass
class Command:
    """One ``/arm/ee_command`` as received."""

    stamp: float  # header stamp, stack clock (s)
    position: np.ndarray  # (3,) m
    quat: np.ndarray  # (4,) xyzw
    wall: float  # time.monotonic() at receipt (s)


@dataclass
class Diagnostics:
    """Every ``/diagnostics`` status received, by status name (key/value dicts, in order)."""

    by_name: dict[str, list[dict[str, str]]] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, str]]] = field(default_factory=dict)  # (level, text)

    def latest(self, name: str) -> dict[str, str]:
        seen = self.by_name.get(name)
        return dict(seen[-1]) if seen else {}

    def count(self, name: str, key: str) -> int:
        """Newest integer value of ``key`` in status ``name`` (0 when never seen)."""
        return int(self.latest(name).get(key, "0") or 0)


class Observer:
    """The test's node on the stack's domain: records and injects (see the module docstring)."""

    def __init__(self, ros: RosSession, cameras: tuple[str, ...]) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import QoSProfile, qos_profile_sensor_data
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Image
        from std_msgs.msg import Header
        from std_srvs.srv import Trigger
        from trajectory_msgs.msg import JointTrajectory

        self.lock = threading.Lock()
        self.node = node = ros.node("fault_observer")
        self.commands: list[Command] = []
        self.poses: list[Command] = []
        self.diag = Diagnostics()
        self.chunks = 0
        self.policy_chunks: list[tuple[float, float]] = []  # (clock at receipt, stamp) s
        self._injected_chunks: set[tuple[int, int]] = set()  # (sec, nanosec) of ours
        self.seams: list[float] = []  # /executor/seam stamps (s)
        self.relay_cameras = True
        self.clock = 0.0  # newest /clock of the driver seen (s)
        self._injected_clock: set[float] = set()
        deep = QoSProfile(depth=500)
        node.create_subscription(PoseStamped, T.ee_command(ARM), self._pose_cb(self.commands), deep)
        node.create_subscription(PoseStamped, T.ee_pose(ARM), self._pose_cb(self.poses),
                                 qos_profile_sensor_data)
        node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self._diag_cb, deep)
        node.create_subscription(JointTrajectory, T.ACTION_CHUNK, self._chunk_cb, deep)
        node.create_subscription(Clock, T.CLOCK, self._clock_cb, qos_profile_sensor_data)
        node.create_subscription(Header, T.SEAM, self._seam_cb, deep)
        self.chunk_pub = node.create_publisher(JointTrajectory, T.ACTION_CHUNK, 10)
        self.clock_pub = node.create_publisher(Clock, T.CLOCK, 10)
        self.cmd_pub = node.create_publisher(PoseStamped, T.ee_command(ARM), 10)
        for cam in cameras:
            out = node.create_publisher(Image, T.camera_image(f"fault_{cam}"), T.IMAGE_PUBLISH_DEPTH)
            node.create_subscription(Image, T.camera_image(cam), self._relay(out),
                                     qos_profile_sensor_data)
        self.services = {s: node.create_client(Trigger, s) for s in
                         (T.DRIVER_RECOVER, T.EXECUTOR_START, T.EXECUTOR_STOP, T.EXECUTOR_RESET)}

    # -- callbacks ----------------------------------------------------------------------------
    def _pose_cb(self, into: list[Command]):
        from hermite_vla_ros.messages import msg_to_pose

        def cb(msg) -> None:
            try:
                pose, stamp = msg_to_pose(msg)
            except ValueError:  # an injected bad target: not the executor's
                return
            with self.lock:
                into.append(Command(stamp, np.array(pose.position, float),
                                    np.array(pose.quat_xyzw, float), time.monotonic()))
        return cb

    def _diag_cb(self, msg) -> None:
        with self.lock:
            for st in msg.status:
                self.diag.by_name.setdefault(st.name, []).append(values_of(st))
                self.diag.messages.setdefault(st.name, []).append((int.from_bytes(st.level, "little")
                                                                   if isinstance(st.level, bytes)
                                                                   else int(st.level), st.message))

    def _chunk_cb(self, msg) -> None:
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        with self.lock:
            self.chunks += 1
            if stamp not in self._injected_chunks:  # the policy's
                self.policy_chunks.append((self.clock, stamp[0] + stamp[1] * 1e-9))

    def inject_chunk(self, msg) -> None:
        """Publish ``msg`` on ``/action_chunk``; it is not counted in :attr:`policy_chunks`."""
        with self.lock:
            self._injected_chunks.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
        self.chunk_pub.publish(msg)

    def policy_late(self, since_clock: float, horizon_s: float, max_age_s: float) -> str:
        """Why the policy alone could have let the executor run out after ``since_clock`` (s):
        a policy chunk older than ``max_age_s`` on arrival (refused as stale), or one that
        came more than ``horizon_s`` after the previous usable one's stamp, or none has come
        for more than ``horizon_s`` since the newest one's stamp (the executor had nothing left
        to run). "" when every chunk came in time."""
        with self.lock:
            chunks = [c for c in self.policy_chunks if c[0] >= since_clock - horizon_s]
        if not chunks:
            return f"no policy chunk received since {since_clock - horizon_s:.3f} s"
        prev = None
        for recv, stamp in chunks:
            if recv - stamp > max_age_s:
                return f"the policy's chunk stamped {stamp:.3f} s came {recv - stamp:.3f} s old"
            if prev is not None and recv - prev > horizon_s:
                return (f"the policy's chunk stamped {stamp:.3f} s came at {recv:.3f} s, "
                        f"{recv - prev:.3f} s after the previous one's stamp (> {horizon_s:.3f} s)")
            prev = stamp
        if prev is not None and self.clock - prev > horizon_s:
            return (f"no usable policy chunk since the one stamped {prev:.3f} s "
                    f"({self.clock - prev:.3f} s ago, > {horizon_s:.3f} s)")
        return ""

    def _seam_cb(self, msg) -> None:
        with self.lock:
            self.seams.append(msg.stamp.sec + msg.stamp.nanosec * 1e-9)

    def _clock_cb(self, msg) -> None:
        t = msg.clock.sec + msg.clock.nanosec * 1e-9
        if t not in self._injected_clock:  # the driver's clock only
            self.clock = max(self.clock, t)

    # -- injectors ------------------------------------------------------------------------------
    def jump_clock(self, t: float) -> None:
        """Publish one ``/clock`` of ``t`` s (the driver's next one follows as usual)."""
        from rosgraph_msgs.msg import Clock

        from hermite_vla_ros.messages import to_stamp

        stamp = to_stamp(t)
        self._injected_clock.add(stamp.sec + stamp.nanosec * 1e-9)
        self.clock_pub.publish(Clock(clock=stamp))

    def bad_target(self, position: np.ndarray) -> None:
        """Publish one ``/arm/ee_command`` at ``position`` (m), stamped now."""
        from hermite_vla_ros.messages import pose_to_msg
        from vla_contracts.poses import Pose

        pose = Pose(np.asarray(position, float), np.array([1.0, 0.0, 0.0, 0.0]))
        self.cmd_pub.publish(pose_to_msg(pose, self.clock, "base"))

    def _relay(self, out):
        def cb(msg) -> None:
            if self.relay_cameras:
                out.publish(msg)
        return cb

    # -- views --------------------------------------------------------------------------------
    def mark(self) -> int:
        """Index of the next command to arrive (the start of a case's window)."""
        with self.lock:
            return len(self.commands)

    def since(self, index: int) -> list[Command]:
        with self.lock:
            return list(self.commands[index:])

    def executor(self) -> dict[str, str]:
        with self.lock:
            return self.diag.latest("chunk_executor")

    def status(self, name: str) -> dict[str, str]:
        with self.lock:
            return self.diag.latest(name)

    def messages(self, name: str) -> list[tuple[int, str]]:
        with self.lock:
            return list(self.diag.messages.get(name, []))

    def call(self, service: str):
        return call_service(self.services[service])


def write_params(path: Path, server_url: str, **executor: Any) -> Path:
    """The platform YAML of the fault stack: ``franka_sim.yaml`` with the remote policy at
    ``server_url``, cameras read from the observer's relay, autostart on (the executor starts
    on the first measured pose and resumes when chunks come back after a stop), a short
    client back-off (a restarted server is found within a second), and ``executor`` overrides."""
    doc = yaml.safe_load(BASE_CONFIG.read_text())
    p = doc["/**"]["ros__parameters"]
    p["executor"].update({"autostart": True, **executor})
    cams = p["model"]["cameras"]
    p["policy"].update({"backend": "remote", "url": server_url,
                        "default_instruction": "pick up the cube",
                        "camera_map": [f"{c}=fault_{c}" for c in cams]})
    p["server"]["client"].update({"connect_retries": 3, "backoff_s": 0.1, "backoff_max_s": 0.5,
                                  "request_timeout_s": 3.0, "connect_timeout_s": 2.0})
    p["server"]["api_key_env"] = ""
    path.write_text(yaml.safe_dump(doc))
    return path


class FaultStack:
    """The four nodes as processes, the server in-process, the observer (module docstring).

    Use :meth:`start` / :meth:`close` (the module fixture does); :meth:`kill` and
    :meth:`restart` one node; :meth:`stop_server` / :meth:`start_server` the policy server."""

    NODES = ("recorder_node", "driver_node", "policy_node", "chunk_executor_node")

    def __init__(self, workdir: Path) -> None:
        from hermite_vla_ros.config import load_config
        from hermite_vla_ros.policy.backend import untrained_checkpoint

        self.workdir = workdir
        self.cfg = load_config(BASE_CONFIG)
        self.checkpoint = untrained_checkpoint(self.cfg, workdir / "ckpt")
        self.policy: FaultPolicy | None = None
        self.server = None
        self.port = 0
        self.group = None
        self.ros: RosSession | None = None
        self.observer: Observer | None = None
        self.bags: list[Path] = []
        self.params = workdir / "fault_stack.yaml"

    # -- server ---------------------------------------------------------------------------------
    def start_server(self, **config: Any) -> None:
        """(Re)start the policy server on the stack's port, serving :attr:`policy`."""
        from policy_server.server.config import ServerConfig
        from policy_server.server.server import ServerThread

        config.setdefault("max_clients", self.cfg.server.max_clients)
        self.server = ServerThread(self.policy, ServerConfig(port=self.port, api_key_env="", **config),
                                   api_key=None).start(timeout_s=30.0)
        self.port = self.server.port

    def stop_server(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None

    # -- nodes ----------------------------------------------------------------------------------
    def start(self) -> FaultStack:
        from hermite_vla_ros.ros_env import ros_environment
        from hermite_vla_ros.stack.processes import ProcessGroup
        from policy_server.local_policy import LocalPolicy

        self.policy = FaultPolicy(LocalPolicy.from_checkpoint(str(self.checkpoint), seed=0))
        self.start_server()
        write_params(self.params, f"ws://127.0.0.1:{self.port}")
        ctx, domain = free_domain_context()
        self.ros = RosSession(ctx, domain)
        self.observer = Observer(self.ros, tuple(self.cfg.model.cameras))
        self.ros.spin()
        env = ros_environment(domain_id=domain, log_dir=self.workdir / "ros_logs")
        self.group = ProcessGroup(env, self.workdir / "logs", cwd=ROOT)
        for name in self.NODES:
            self._launch(name)
        self.wait_running("the stack's first chunks")
        return self

    def _launch(self, name: str) -> None:
        from hermite_vla_ros.stack.processes import node_command, node_overrides

        bag = self.workdir / f"bag{len(self.bags)}"
        if name == "recorder_node":
            self.bags.append(bag)
        old = self.group.children.pop(name, None)
        if old is not None and old.log_path.exists():  # keep the killed process's log
            old.log_path.rename(old.log_path.with_suffix(f".{time.monotonic_ns()}.log"))
        argv = node_command(name, self.params, node_overrides(name, sim=True, bag=str(bag)))
        self.group.start(name, argv)

    def kill(self, name: str, sig: int = 9) -> None:
        """Send ``sig`` (default SIGKILL) to one node and wait until it is gone."""
        import os

        child = self.group.children[name]
        os.kill(child.proc.pid, sig)
        child.proc.wait(timeout=30)

    def restart(self, name: str) -> None:
        """Start a fresh process of a node that was killed."""
        self._launch(name)

    def log_tail(self, name: str) -> str:
        return self.group.log_tail(name, 15)

    # -- waits ----------------------------------------------------------------------------------
    def wait_running(self, what: str, timeout: float = WAIT_S) -> None:
        """Until the executor reports ``running`` with chunks executed after this call."""
        obs = self.observer
        before = obs.executor().get("chunks_executed", "0")
        wait_for(lambda: (obs.executor().get("state") == "running"
                          and obs.executor().get("chunks_executed", "0") != before),
                 timeout, what=f"the executor running again ({what})",
                 detail=lambda: (f"executor {obs.executor()}; policy_node "
                                 f"{obs.messages('policy_node')[-2:]}; exited {self.group.exited()}"))

    def fresh(self, what: str) -> None:
        """The start of a case: the executor running. A case before that left it stuck (a
        failed stop) is not allowed to fail this one too: faults it injected are removed
        (server up, no delay, no scaling, cameras relayed), a node it left dead is restarted,
        and after 20 s not running the executor is reset (re-anchored on the measured pose)
        and started."""
        self.policy.delay_s, self.policy.scale = 0.0, 1.0
        self.observer.relay_cameras = True
        if self.server is None:
            self.start_server()
        for name in self.group.exited():
            self.restart(name)
        try:
            self.wait_running(f"before {what}", timeout=20.0)
        except AssertionError:
            self.observer.call(T.EXECUTOR_RESET)
            self.observer.call(T.EXECUTOR_START)
            self.wait_running(f"before {what}, after /executor/reset and start")

    def wait_state(self, state: str, what: str, timeout: float = WAIT_S) -> None:
        obs = self.observer
        wait_for(lambda: obs.executor().get("state") == state, timeout,
                 what=f"executor state {state!r} ({what})", detail=obs.executor)

    def close(self) -> None:
        from hermite_vla_ros.stack.processes import STOP_ORDER

        try:
            if self.group is not None:
                self.group.stop_all(STOP_ORDER, 10.0)
        finally:
            if self.ros is not None:
                self.ros.stop()
            self.stop_server()


def stack_fixture(tmp_path_factory) -> Any:
    """Body of the module-scoped ``stack`` fixture of each fault-suite module."""
    stack = FaultStack(tmp_path_factory.mktemp("fault_stack"))
    try:
        yield stack.start()
    finally:
        stack.close()
