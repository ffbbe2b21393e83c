"""The launcher's own ROS node: waits for the stack to be ready and runs episodes.

An episode starts from the reset pose without a command step. Simulated drivers teleport:
``/executor/suspend`` (nothing of the old episode is commanded after the teleport),
``/driver/reset_episode`` (its reply message is the scene's instruction), ``/executor/reset``
(the executor re-anchors on the teleported measured pose). Real hardware (no scene to reset)
moves: ``/executor/stop``, ``/executor/home`` (a jerk-limited move within the stop limits to
the executor's home pose), a wait until ``/diagnostics`` reports the executor ``holding``
(bounded by the planned duration + a margin), ``/executor/reset``. Then ``/instruction`` +
``/episode "start <n>"``, ``/executor/start``. The instruction is the scene's (the stand-in
draws each episode's task from its seed, ``driver.mujoco.tasks``, and scores that task) unless
``run.instruction`` replaces it (then a warning says so: the scene still scores its own
task). Then
until the task reports success on ``/task/status`` (``run.stop_on_success``) or the episode's
sim-time budget is spent: ``/executor/stop`` and ``/episode "end <n> success|failure
stages=<k>"``. Commanded ticks, seams and chunks are tallied per episode
(:class:`~hermite_vla_ros.stack.episode.EpisodeRecord`).
"""
from __future__ import annotations

import threading
import time
from collections import Counter

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from vla_contracts import topics as T
from hermite_vla_ros.config import StackConfig
from hermite_vla_ros.messages import from_stamp
from hermite_vla_ros.recorder.topic_table import stack_topics, wanted
from hermite_vla_ros.stack.episode import EpisodeRecord, parse_home_reply

HOME_MARGIN_S = 10.0
"""The home move may report holding this long after its planned end (s): a loaded machine
makes the executor's ticks late, and a gap over ``executor.max_tick_gap_s`` advances its
motion by one control period only; the wait ends as soon as ``holding`` is reported."""


class StackError(RuntimeError):
    """The stack did not come up, a node died, or a service call failed."""


class StackRunner(Node):
    """Drives episodes through the stack's topics and services."""

    SERVICES = (T.EXECUTOR_START, T.EXECUTOR_STOP, T.EXECUTOR_RESET)
    SIM_SERVICES = (T.DRIVER_RESET, T.EXECUTOR_SUSPEND)  # a simulated scene is teleported
    REAL_SERVICES = (T.EXECUTOR_HOME,)  # a real arm moves to its reset pose

    def __init__(self, cfg: StackConfig, use_sim_time: bool, context=None) -> None:
        super().__init__("stack_runner", context=context,
                         parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)])
        self.cfg = cfg
        self.use_sim_time = use_sim_time
        self._lock = threading.Lock()
        self.episode: EpisodeRecord | None = None
        self.published: Counter[str] = Counter()  # what this node published, per topic
        self.last_status = ""
        self.executor_state: tuple[float, str] | None = None  # newest (stamp s, state) seen
        self.policy_problem = ""  # policy_node's newest warning / error on /diagnostics
        self._instruction = self.create_publisher(String, T.INSTRUCTION, 10)
        self._episode = self.create_publisher(String, T.EPISODE, 10)
        self.create_subscription(String, T.TASK_STATUS, self._on_status, 10)
        self.create_subscription(Header, T.SEAM, self._on_seam, 50)
        self.create_subscription(JointTrajectory, T.ACTION_CHUNK, self._on_chunk, 10)
        self.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self._on_diagnostics, 50)
        for arm in cfg.chunk.arms:
            self.create_subscription(PoseStamped, T.ee_command(arm), self._tick_cb(arm), 100)
        self._triggers = {name: self.create_client(Trigger, name) for name in
                          self.SERVICES + self.SIM_SERVICES + self.REAL_SERVICES}
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self)
        self._spin = threading.Thread(target=self._executor.spin, name="stack-runner", daemon=True)
        self._spin.start()

    # -- callbacks ---------------------------------------------------------------------------
    def _on_status(self, msg: String) -> None:
        with self._lock:
            self.last_status = msg.data
            if self.episode is not None:
                self.episode.add_status(msg.data)

    def _on_seam(self, msg: Header) -> None:
        with self._lock:
            if self.episode is not None:
                self.episode.seam_stamps.append(from_stamp(msg.stamp))

    def _on_chunk(self, msg: JointTrajectory) -> None:
        with self._lock:
            if self.episode is not None:
                self.episode.chunks += 1

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == "policy_node" and status.level not in (b"\x00", 0):
                with self._lock:  # why no chunk came, if none comes
                    self.policy_problem = status.message
            if status.name == "chunk_executor":
                state = {kv.key: kv.value for kv in status.values}.get("state", status.message)
                with self._lock:
                    self.executor_state = (from_stamp(msg.header.stamp), state)

    def _tick_cb(self, arm: str):
        def cb(msg: PoseStamped) -> None:
            p = msg.pose.position
            with self._lock:
                if self.episode is not None:
                    self.episode.add_tick(arm, from_stamp(msg.header.stamp), (p.x, p.y, p.z))
        return cb

    # -- helpers -----------------------------------------------------------------------------
    def now(self) -> float:
        """Stack clock (sim time under use_sim_time), seconds."""
        return self.get_clock().now().nanoseconds * 1e-9

    def readiness(self, nodes: list[str], recorder: bool) -> list[str]:
        """What is still missing before episodes can start (empty = ready)."""
        missing = []
        present = set(self.get_node_names())
        missing += [f"node {n}" for n in nodes if n not in present]
        services = self.SERVICES + (self.SIM_SERVICES if self.use_sim_time
                                    else self.REAL_SERVICES)
        missing += [f"service {s}" for s in services if not self._triggers[s].service_is_ready()]
        chunk_pubs = {p.node_name for p in self.get_publishers_info_by_topic(T.ACTION_CHUNK)}
        if "policy_node" in nodes and "policy_node" not in chunk_pubs:
            missing.append("policy_node's /action_chunk publisher (policy still loading)")
        if self.use_sim_time and self.now() <= 0.0:
            missing.append("/clock (no sim time yet)")
        if recorder:
            rc = self.cfg.recorder
            for topic in stack_topics(self.cfg.chunk.arms):
                if not wanted(topic, rc.topics, self.cfg.chunk.arms, rc.all_topics):
                    continue
                if not self.get_publishers_info_by_topic(topic):
                    continue
                subs = {s.node_name for s in self.get_subscriptions_info_by_topic(topic)}
                if "recorder_node" not in subs:
                    missing.append(f"recorder subscription to {topic}")
        return missing

    def call(self, service: str, timeout_s: float = 10.0) -> Trigger.Response:
        """Call a Trigger service; raises StackError on timeout or ``success=False``."""
        client = self._triggers[service]
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise StackError(f"service {service} is not available")
        future = client.call_async(Trigger.Request())
        end = time.monotonic() + timeout_s
        while not future.done():
            if time.monotonic() > end:
                raise StackError(f"service {service} did not answer within {timeout_s} s")
            time.sleep(0.005)
        res = future.result()
        if not res.success:
            raise StackError(f"service {service} refused: {res.message}")
        return res

    def publish(self, topic: str, text: str, confirm: bool = False) -> None:
        """Publish an event; with ``confirm`` wait (up to 4 s) until every reliable subscriber
        acknowledged it, so the last event is not lost when the launcher shuts down right
        after. FastDDS learns of acknowledgements only at its writer heartbeats (measured here:
        a 2 s wait timed out for a message the subscriber already had), so only the event
        before a shutdown waits."""
        pub = {T.INSTRUCTION: self._instruction, T.EPISODE: self._episode}[topic]
        pub.publish(String(data=text))
        self.published[topic] += 1
        if confirm and not pub.wait_for_all_acked(Duration(seconds=4.0)):
            self.get_logger().warning(f"{topic} {text!r}: not acknowledged by every subscriber in 4 s")

    # -- episodes ----------------------------------------------------------------------------
    def move_home(self, margin_s: float = HOME_MARGIN_S) -> float:
        """Real hardware between episodes: ``/executor/stop``, ``/executor/home``, then wait
        until ``/diagnostics`` reports the executor ``holding`` at a stamp at or after the
        planned end of the move. Returns the planned duration (s).

        Raises:
            StackError: a service failed, the reply carried no duration, or the executor did
                not report holding within duration + 2 diagnostics periods + ``margin_s``.
        """
        self.call(T.EXECUTOR_STOP)
        t0 = self.now()
        reply = self.call(T.EXECUTOR_HOME).message
        try:
            duration = parse_home_reply(reply)
        except ValueError as exc:
            raise StackError(str(exc)) from None
        limit = duration + 2.0 * self.cfg.executor.diagnostics_period_s + margin_s
        end = time.monotonic() + limit
        while True:
            with self._lock:
                seen = self.executor_state
            if seen is not None and seen[0] >= t0 + duration and seen[1] == "holding":
                return duration
            if time.monotonic() > end:
                raise StackError(
                    f"{T.EXECUTOR_HOME}: the executor did not report holding within {limit:.1f} "
                    f"s (planned move {duration:.3f} s); last /diagnostics state: "
                    f"{'none' if seen is None else repr(seen[1]) + f' at {seen[0]:.3f} s'}")
            time.sleep(0.01)

    def reset_scene(self) -> str:
        """Bring the arm to the episode's start pose without a command step and re-anchor the
        executor there (see the module docstring). Returns the scene's instruction ("" on real
        hardware)."""
        if not self.use_sim_time:  # no simulated scene to reset: move, never jump
            self.move_home()
            self.call(T.EXECUTOR_RESET)
            return ""
        self.call(T.EXECUTOR_SUSPEND)
        scene = self.call(T.DRIVER_RESET).message
        self.call(T.EXECUTOR_RESET)
        return scene

    def run_episode(self, index: int, duration_s: float, stop_on_success: bool,
                    should_stop, stall_timeout_s: float = 20.0) -> EpisodeRecord:
        """Run one episode; ``should_stop()`` (e.g. Ctrl-C seen) ends it early."""
        if not (self.use_sim_time or self.cfg.run.instruction):
            raise StackError("no instruction: run.instruction is empty and real hardware has no "
                             "scene to give one (real hardware needs run.instruction)")
        scene = self.reset_scene()
        instruction = self.cfg.run.instruction or scene
        if not instruction:
            raise StackError("no instruction: run.instruction is empty and the driver gave none")
        if scene and instruction != scene:
            self.get_logger().warning(
                f"run.instruction {instruction!r} replaces the scene's {scene!r}; the scene "
                "still scores its own task")
        self.publish(T.INSTRUCTION, instruction)
        with self._lock:
            self.episode = rec = EpisodeRecord(index, instruction, self.now())
            self.policy_problem = ""
        self.publish(T.EPISODE, f"start {index}")
        self.call(T.EXECUTOR_START)
        last_t, last_wall = self.now(), time.monotonic()
        try:
            while True:
                time.sleep(0.02)
                t = self.now()
                if t != last_t:
                    last_t, last_wall = t, time.monotonic()
                elif time.monotonic() - last_wall > stall_timeout_s:
                    rec.reason = f"stack clock stalled for {stall_timeout_s:.0f} s"
                    break
                if should_stop():
                    rec.reason = "interrupted"
                    break
                if stop_on_success and rec.success:
                    rec.reason = "task success"
                    break
                if t - rec.start_s >= duration_s:
                    rec.reason = f"time limit {duration_s:g} s"
                    break
        finally:
            self.call(T.EXECUTOR_STOP)
            with self._lock:
                rec.end_s = self.now()
                self.episode = None
            result = "success" if rec.success else "failure"
            self.publish(T.EPISODE, f"end {index} {result} stages={rec.stages}", confirm=True)
        return rec

    def close(self) -> None:
        self._executor.shutdown()
        self._spin.join(5)
        self.destroy_node()
