"""Helpers shared by the ROS node tests (the fixtures built on them live in conftest.py).

- :func:`wait_for`: the one event wait. Polls a predicate until it holds or a generous
  deadline passes, then raises an AssertionError naming what it waited for. Tests wait on the
  message or state they need, never a fixed sleep followed by an assertion.
- :func:`free_domain_context`: an rclpy Context on a ROS domain that a short discovery probe
  showed empty (several test runs and stacks share the host; a foreign ``/clock`` or
  ``/arm/ee_pose`` on the same domain corrupts a test).
- :class:`RosSession`: the nodes of one test in one private context, each spun by its own
  executor thread (as each runs in its own process on the robot), all joined before the
  context shuts down.
- :func:`node_parameters`: the ``parameter_overrides`` list for a node from a StackConfig.
- :func:`call_service`, :func:`publish_until`: a service call / a message resent until it
  lands, both bounded like :func:`wait_for`.
- :class:`TargetStreamer` and :func:`driver_received_after`: a 30 Hz EE-target client for
  driver_node and the wait for "the driver holds a command sent after this stamp".
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:  # rclpy is imported where it is used: wait_for serves ROS-free tests too
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter

N = TypeVar("N", bound="Node")

# Domains the per-test contexts draw from: above the 1..100 that the session environment and
# the stack launcher use, still well inside FastDDS's port limit
# (7400 + 250 * 200 + a few dozen participants < 65535).
DOMAIN_RANGE = (150, 200)
DEFAULT_TIMEOUT_S = 60.0  # liveness only: in-process round trips are slow on a loaded 2-core CI


def wait_for(predicate: Callable[[], Any], timeout: float = DEFAULT_TIMEOUT_S, *, what: str,
             lock: Any = None, poll_s: float = 0.01, detail: Callable[[], Any] | None = None):
    """Poll ``predicate`` (under ``lock`` when given) every ``poll_s`` s until it is truthy.

    Returns the predicate's truthy value. Raises AssertionError after ``timeout`` s with a
    message naming ``what`` it waited for, plus ``detail()`` (the state seen) when given.
    """
    deadline = time.monotonic() + timeout
    while True:
        if lock is None:
            value = predicate()
        else:
            with lock:
                value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            seen = "" if detail is None else f"; last seen: {detail()}"
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}{seen}")
        time.sleep(poll_s)


def free_domain_context(attempts: int = 10, settle_s: float = 0.5,
                        domains: tuple[int, int] = DOMAIN_RANGE) -> tuple[rclpy.Context, int]:
    """Return ``(context, domain_id)``: an initialised rclpy Context whose domain (drawn from
    ``domains``, inclusive) showed no other node during ``settle_s`` s of discovery
    (:func:`hermite_vla_ros.stack.domain.claim_free_domain`); the domain is taken from the
    moment it is found. Raises RuntimeError after ``attempts`` busy domains."""
    from hermite_vla_ros.stack.domain import claim_free_domain

    return claim_free_domain(range(domains[0], domains[1] + 1), tries=attempts, wait_s=settle_s,
                             seed=os.getpid() * 1_000_003 + time.monotonic_ns())


def node_parameters(cfg=None, **overrides: Any) -> list[Parameter]:
    """``parameter_overrides`` for a node: every flat parameter of the StackConfig ``cfg``
    (tuples as lists) plus ``overrides`` (dotted names passed as ``{"policy.x": v}`` via
    ``**{...}``), the overrides winning."""
    from rclpy.parameter import Parameter

    from hermite_vla_ros.config import flat_parameters

    values: dict[str, Any] = {} if cfg is None else dict(flat_parameters(cfg))
    values.update(overrides)
    return [Parameter(k, value=list(v) if isinstance(v, tuple) else v) for k, v in values.items()]


class RosSession:
    """The nodes of one test: a private context, one SingleThreadedExecutor and spin thread
    per node, as each node runs in its own process on the robot (``node_main``).

    One executor per node is also what keeps in-process tests at separate-process speed:
    rclpy 7.1's ``MultiThreadedExecutor`` re-yields queued tasks and its spin loop holds the
    GIL (ros2/rclpy#1452), 43-98 lock-step ticks/s against 196-229 with an executor per node
    (``hermite-vla bench --sections lockstep``).

    ``add`` registers a node with optional hooks: ``before_stop`` runs while the executors
    still spin (e.g. ``DriverNode.close``, which stops the node's own tick thread),
    ``after_spin`` once every spin thread has ended (e.g. ``RecorderNode.close``, which closes
    the bag). ``spin`` starts the threads (a node added later starts at once); ``stop``
    (idempotent, also run by the fixture) calls the ``before_stop`` hooks, shuts the executors
    down, joins the spin threads, calls the ``after_spin`` hooks, destroys the nodes and only
    then shuts the context down.
    """

    def __init__(self, context: rclpy.Context, domain_id: int) -> None:
        self.context, self.domain_id = context, domain_id
        self._nodes: list[Node] = []
        self._hooks: list[Callable[[], Any]] = []
        self._after: list[Callable[[], Any]] = []
        self._spinning = False
        self._executors: list[Any] = []
        self._threads: list[threading.Thread] = []
        self._stopped = False

    def add(self, node: N, before_stop: Callable[[], Any] | None = None,
            after_spin: Callable[[], Any] | None = None) -> N:
        """Register ``node`` (spun once :meth:`spin` runs, or at once if it already does)."""
        self._nodes.append(node)
        if before_stop is not None:
            self._hooks.append(before_stop)
        if after_spin is not None:
            self._after.append(after_spin)
        if self._spinning:
            self._spin_node(node)
        return node

    def node(self, name: str, **kwargs: Any) -> Node:
        """A plain rclpy node in the ``RosSession``'s context (test probes and clients)."""
        import rclpy

        return self.add(rclpy.create_node(name, context=self.context, **kwargs))

    def make(self, node_cls: type[N], cfg=None, *, params: dict[str, Any] | None = None,
             before_stop: str | None = None, after_spin: str | None = None,
             **kwargs: Any) -> N:
        """Construct a project node ``node_cls(context=..., parameter_overrides=...)`` from the
        StackConfig ``cfg`` plus ``params``; ``before_stop`` / ``after_spin`` name methods of
        the node run at :meth:`stop` (see the class docstring)."""
        node = node_cls(context=self.context,
                        parameter_overrides=node_parameters(cfg, **(params or {})), **kwargs)
        return self.add(node, before_stop=None if before_stop is None else getattr(node, before_stop),
                        after_spin=None if after_spin is None else getattr(node, after_spin))

    def spin(self) -> None:
        """Start spinning every registered node, each on its own executor thread."""
        if self._spinning:
            raise RuntimeError("RosSession.spin: already spinning")
        self._spinning = True
        for node in self._nodes:
            self._spin_node(node)

    def _spin_node(self, node: Node) -> None:
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(node)
        thread = threading.Thread(target=executor.spin, daemon=True,
                                  name=f"ros_spin_{node.get_name()}_domain_{self.domain_id}")
        self._executors.append(executor)
        self._threads.append(thread)
        thread.start()

    def stop(self) -> None:
        """Tear down in order (see the class docstring); raises the first hook error after."""
        import rclpy

        if self._stopped:
            return
        self._stopped = True
        errors: list[BaseException] = []
        for hook in self._hooks:
            try:
                hook()
            except Exception as exc:  # keep tearing down; report after
                errors.append(exc)
        for executor in self._executors:
            executor.shutdown(timeout_sec=10.0)
        for thread in self._threads:  # every spin thread ends before the context does
            thread.join(timeout=10.0)
            if thread.is_alive():
                raise RuntimeError(f"{thread.name} still running 10 s after executor shutdown")
        for hook in self._after:
            try:
                hook()
            except Exception as exc:
                errors.append(exc)
        for node in reversed(self._nodes):
            node.destroy_node()
        rclpy.shutdown(context=self.context)
        if errors:
            raise errors[0]


def publish_until(publish: Callable[[], Any], predicate: Callable[[], Any], *, what: str,
                  timeout: float = DEFAULT_TIMEOUT_S, every_s: float = 0.2) -> None:
    """Call ``publish`` every ``every_s`` s until ``predicate`` holds (for a message that is
    lost while discovery is still under way); raises like :func:`wait_for`."""
    deadline = time.monotonic() + timeout
    while True:
        publish()
        resend = min(deadline, time.monotonic() + every_s)
        while time.monotonic() < resend:
            if predicate():
                return
            time.sleep(0.01)
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def values_of(status) -> dict[str, str]:
    """A DiagnosticStatus's key/value pairs as a dict."""
    return {kv.key: kv.value for kv in status.values}


def call_service(client, request=None, timeout: float = DEFAULT_TIMEOUT_S):
    """Call an rclpy service ``client`` (a std_srvs/Trigger request when ``request`` is None)
    from a test thread while the ``ros`` fixture spins; returns the response."""
    if request is None:
        from std_srvs.srv import Trigger

        request = Trigger.Request()
    name = client.srv_name
    wait_for(lambda: client.wait_for_service(timeout_sec=0.1), timeout, what=f"service {name}")
    fut = client.call_async(request)
    wait_for(fut.done, timeout, what=f"the answer of {name}")
    return fut.result()


class TargetStreamer:
    """A test client for driver_node: streams ``target`` (a Pose, or None for nothing) on
    ``/<arm>/ee_command`` at ``rate_hz`` (wall clock), records ``/<arm>/ee_pose`` and
    ``/diagnostics``. ``node`` is registered with the ``ros`` fixture."""

    def __init__(self, ros: RosSession, name: str, arm: str = "arm", rate_hz: float = 30.0) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped

        from hermite_vla_ros.messages import pose_to_msg
        from vla_contracts import topics as T

        self.node = ros.node(name)
        self.lock = threading.Lock()
        self.target = None
        self.poses: list = []
        self.diags: list = []
        self.node.create_subscription(PoseStamped, T.ee_pose(arm), self.poses.append, 10)
        self.node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self.diags.append, 10)
        pub = self.node.create_publisher(PoseStamped, T.ee_command(arm), 10)

        def send() -> None:
            with self.lock:
                target, now = self.target, self._now()
            if target is not None:
                pub.publish(pose_to_msg(target, now, "base"))

        self.node.create_timer(1.0 / rate_hz, send)

    def _now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def aim(self, target) -> float:
        """Stream ``target`` from now on; returns the stamp (s) after which every command
        carries it (see :func:`driver_received_after`)."""
        with self.lock:
            self.target = target
            return self._now()

    def pose(self):
        """The newest measured EE pose (a vla_contracts Pose)."""
        from hermite_vla_ros.messages import msg_to_pose

        return msg_to_pose(self.poses[-1])[0]

    def level(self) -> int | None:
        """The newest /diagnostics status level (None before the first)."""
        return self.diags[-1].status[0].level if self.diags else None

    def message(self) -> str:
        """The newest /diagnostics status message ('' before the first)."""
        return self.diags[-1].status[0].message if self.diags else ""


def driver_received_after(node, stamp: float, what: str) -> None:
    """Wait until driver_node ``node`` holds a command stamped after ``stamp``: commands from
    one publisher arrive in order, so none sent before it can still come (e.g. a bad target
    re-faulting the driver right after /driver/recover)."""
    wait_for(lambda: node.core.buffer.newest_stamp() > stamp, what=what,
             detail=lambda: f"newest command stamp {node.core.buffer.newest_stamp():.3f} s, "
                            f"waiting for > {stamp:.3f} s")
