"""How the executor node takes its inputs at a 1 kHz tick: polled, and from raw bytes.

A driver publishes its measured pose and gripper state every driver tick (up to 1 kHz). As
callbacks, each message would wake the node's single-threaded executor, whose wake is a costly
run of Python (it rebuilds the wait set from every entity) on top of the message: at 1 kHz that
alone fills the tick's period (figures: docs/bench/executor_node.md). The executor node only
needs the newest pose at each tick, so these subscriptions belong to a callback group the
executor never waits on (:class:`PolledGroup`), and the tick takes what arrived since the last
one (:func:`take_latest`), the way rclpy's executor takes a message before a callback
(:class:`MeasuredInputs`; once anchored, every :data:`INPUTS_EVERY_S` unless the seams start
from the measured pose). DDS keeps the newest ``depth`` samples of the subscription's QoS
meanwhile.

Chunks, poses and gripper states arrive as serialized bytes (``raw=True``) and are read by
:mod:`hermite_vla_ros.messages_cdr` (rclpy's deserialization of one chunk is too slow for
a 1 kHz tick); :func:`chunk_from_bytes`, :func:`pose_from_bytes` and :func:`gripper_from_bytes` fall
back to rclpy's deserializer and the checks of :mod:`hermite_vla_ros.messages` for anything
else, so errors name the problem.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float64
from rclpy.callback_groups import CallbackGroup
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from trajectory_msgs.msg import JointTrajectory

from hermite_vla_ros.messages import ChunkFormatError, msg_to_chunk, msg_to_pose
from hermite_vla_ros.messages_cdr import chunk_positions, float64_of, pose_of
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose


class PolledGroup(CallbackGroup):
    """A callback group whose entities the executor never waits on nor runs: their owner
    reads them (:func:`take_latest`)."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        return None


INPUTS_EVERY_S = 0.01
"""Read period (s) of the measured poses and grippers when only the newest matters now and
then (every tick at 100 Hz and below; a read is a sizeable share of a 1 kHz tick, and a DDS
lock held by a receive thread sometimes stalls it: docs/bench/executor_node.md)."""


class MeasuredInputs:
    """The measured pose (``ee_pose``) and gripper state of every arm, from polled raw
    subscriptions of ``node`` in ``group``; a bad message is ignored with the reason (a
    warning of ``node``'s logger, throttled).

    Args:
        node: the subscribing node.
        arms: the arms.
        group: a :class:`PolledGroup`.
        on_input: called after each message taken.
        every: :meth:`read` takes messages every ``every``-th call unless told each time.
    """

    def __init__(self, node: Any, arms: tuple[str, ...], group: CallbackGroup,
                 on_input: Callable[[], None], every: int) -> None:
        from rclpy.qos import qos_profile_sensor_data
        from vla_contracts import topics as T

        self.poses: dict[str, tuple[Pose, float]] = {}  # arm -> (pose, stamp s)
        self.grippers: dict[str, float] = {}
        self.gripper_arms: set[str] = set()  # arms that ever published a gripper state
        self._log, self._on_input, self._every, self._calls = node.get_logger(), on_input, every, 0
        self._subs = []
        for arm in arms:
            for kind, topic, what, read, store in (
                    (PoseStamped, T.ee_pose(arm), "ee_pose", pose_from_bytes, self.poses),
                    (Float64, T.gripper_state(arm), "gripper_state", gripper_from_bytes,
                     self.grippers)):
                sub = node.create_subscription(kind, topic, lambda raw: None,
                                               qos_profile_sensor_data, raw=True,
                                               callback_group=group)
                self._subs.append((sub, arm, what, read, store))

    def read(self, every_call: bool) -> None:
        """Take the newest message of each subscription that arrived since the last read:
        now when ``every_call``, else on every ``every``-th call."""
        self._calls += 1
        if not every_call and self._calls % self._every:
            return
        for sub, arm, what, read, store in self._subs:
            raw = take_latest(sub)
            if raw is None:
                continue
            try:
                store[arm] = read(raw)
            except ValueError as exc:
                self._log.warning(f"{arm} {what} ignored: {exc}", throttle_duration_sec=5.0)
                continue
            if store is self.grippers:
                self.gripper_arms.add(arm)
            self._on_input()


def take_one(sub: Subscription) -> Any | None:
    """The oldest message waiting on ``sub`` (bytes for a raw subscription); None when none."""
    with sub.handle:
        got = sub.handle.take_message(sub.msg_type, sub.raw)
    return None if got is None else got[0]


def take_latest(sub: Subscription) -> Any | None:
    """The newest message waiting on ``sub`` (bytes for a raw subscription), dropping the
    older ones; None when nothing arrived since the last call."""
    latest = None
    with sub.handle:
        while True:
            got = sub.handle.take_message(sub.msg_type, sub.raw)
            if got is None:
                return latest
            latest = got[0]


def chunk_from_bytes(raw: bytes, spec: ChunkSpec) -> tuple[np.ndarray, float]:
    """A serialized ``/action_chunk`` -> (T x D chunk, stamp s).

    Raises:
        ChunkFormatError: what does not match ``spec`` (names, counts, widths, non-finite
            values), or bytes rclpy cannot deserialize either.
    """
    return _read(raw, lambda b: chunk_positions(b, spec), JointTrajectory,
                 lambda m: msg_to_chunk(m, spec), ChunkFormatError)


def pose_from_bytes(raw: bytes) -> tuple[Pose, float]:
    """A serialized ``PoseStamped`` -> (Pose, stamp s).

    Raises:
        ValueError: non-finite values, a zero quaternion, or bytes rclpy cannot deserialize.
    """
    return _read(raw, pose_of, PoseStamped, msg_to_pose, ValueError)


def gripper_from_bytes(raw: bytes) -> float:
    """A serialized ``Float64`` gripper state -> its value (0 = open, 1 = closed).

    Raises:
        ValueError: a non-finite value, or bytes rclpy cannot deserialize.
    """
    return _read(raw, float64_of, Float64, _finite_gripper, ValueError)


def _finite_gripper(msg: Float64) -> float:
    value = float(msg.data)
    if not math.isfinite(value):
        raise ValueError(f"gripper state {value} is not finite; allowed: a finite value "
                         "(0 = open, 1 = closed)")
    return value


def driver_fault_codes(raw: bytes) -> list[str]:
    """The ``fault_code`` values of the ``driver_node`` statuses in a serialized
    ``/diagnostics`` array, in order ("" = no fault). Arrays without such a status (the
    executor node's own, ~40 key-values every ``diagnostics_period_s``) are not deserialized.

    Raises:
        ValueError: bytes that name ``driver_node`` but rclpy cannot deserialize.
    """
    if b"driver_node" not in raw:
        return []
    try:
        msg = deserialize_message(raw, DiagnosticArray)
    except Exception as exc:  # noqa: BLE001 (whatever rclpy raises on bad bytes)
        raise ValueError(f"unreadable DiagnosticArray bytes ({len(raw)} B): {exc}") from None
    codes = []
    for status in msg.status:
        if status.name == "driver_node":
            code = next((kv.value for kv in status.values if kv.key == "fault_code"), None)
            if code is not None:
                codes.append(code)
    return codes


def _read(raw: bytes, fast, msg_type, check, error: type[Exception]):
    """``fast(raw)``, or where it returns None: rclpy's deserializer then ``check`` (which
    raises ``error`` naming the problem); bytes rclpy cannot read raise ``error`` too."""
    got = fast(raw)
    if got is not None:
        return got
    try:
        msg = deserialize_message(raw, msg_type)
    except Exception as exc:  # noqa: BLE001 (whatever rclpy raises on bad bytes)
        raise error(f"unreadable {msg_type.__name__} bytes ({len(raw)} B): {exc}") from None
    return check(msg)
