"""Configuration of the hardware backends (sections ``driver.franka``, ``driver.arx``,
``driver.ros2_control``; each backend's entry in :mod:`robot_drivers.registry` names its
class here as ``config_class``). The workspace box is shared by all backends:
``driver.workspace_min`` / ``driver.workspace_max`` (see robot_drivers/workspace.py)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from robot_drivers.franka_streaming import NO_FILTER_HZ, STREAM_FORMS
from vla_contracts.param_schema import check_params, param


@dataclass(frozen=True)
class FrankaConfig:
    """franky-control backend (libfranka underneath).

    Attributes:
        host: FCI hostname / IP of the robot (franky-sim: its loopback address).
        realtime: libfranka realtime policy: ``enforce`` (real robot with an RT kernel),
            or ``ignore`` (franky-sim, desktops without an RT kernel).
        relative_dynamics_factor: fraction (0, 1] of the robot's velocity/acceleration/jerk
            limits franky's planner may use.
        gripper: whether a Franka Hand is attached (franky.Gripper on the same host).
        gripper_speed: finger speed for gripper moves (m/s).
        gripper_force: grasp force when closing (N).
        gripper_deadband: a gripper command (0..1) must change by more than this before a new
            gripper motion is sent (the hand takes one command at a time).
        stream_form: how each tick's target becomes a franky motion (robot_drivers/
            franka_streaming.py: ``replace``, ``feedforward``, ``timed``, ``lookahead``,
            ``predict``, ``velocity``; measured by ``scripts/franka_track_circle.py``).
        velocity_gain: position-error gain of the ``velocity`` stream form (1/s).
        cutoff_frequency: libfranka's first-order low-pass filter on the command (Hz, franky's
            default 100; 1000 = off); the timed stream forms plan ahead by its lag.
    """

    host: str = "127.0.0.1"
    realtime: Literal["enforce", "ignore"] = "ignore"
    relative_dynamics_factor: float = param(0.3, gt=0, le=1)
    gripper: bool = True
    gripper_speed: float = param(0.05, gt=0)
    gripper_force: float = param(20.0, gt=0)
    gripper_deadband: float = param(0.05, ge=0, lt=1)
    stream_form: Literal["replace", "feedforward", "timed", "lookahead", "predict",
                         "velocity"] = "lookahead"
    velocity_gain: float = param(10.0, gt=0)
    cutoff_frequency: float = param(100.0, gt=0, le=NO_FILTER_HZ, allowed=(
        f"a finite number in (0, {NO_FILTER_HZ:g}] Hz ({NO_FILTER_HZ:g} = no filter)"))

    def __post_init__(self) -> None:
        check_params(self, "franka")  # ranges, and the stream_form Literal
        if self.stream_form not in STREAM_FORMS:  # (the Literal and the streaming forms agree)
            raise ValueError(f"franka.stream_form = {self.stream_form!r}: must be one of "
                             f"{list(STREAM_FORMS)}")


@dataclass(frozen=True)
class ArxConfig:
    """ARX arms on the vendor SDK (``arx5-interface``, Arx5CartesianController).

    Attributes:
        model: SDK robot model name (``X5``, ``L5``, ...; the SDK's RobotConfigFactory knows them).
        interfaces: CAN interface per arm, in the order of ``chunk.arms`` (``can0`` for a single
            arm, ``can0``/``can1`` for the dual-arm platform).
        preview_time_s: how far ahead of the controller clock each EE command is stamped (s);
            the SDK interpolates from the present to it.
    """

    model: str = "X5"
    interfaces: tuple[str, ...] = ("can0",)
    preview_time_s: float = param(0.05, gt=0)

    def __post_init__(self) -> None:
        check_params(self, "arx")
        if not self.interfaces:
            raise ValueError("arx.interfaces: needs one CAN interface per arm, e.g. ['can0']")


@dataclass(frozen=True)
class Ros2ControlConfig:
    """Bridge to arms that already run ros2_control (Cybopal, or any arm under it).

    Attributes:
        controller_topic: JointTrajectory command topic of the arm's trajectory controller;
            ``{arm}`` is replaced by the arm prefix (``/{arm}/joint_trajectory_controller/...``).
        joint_states_topic: where the arm's joint_state_broadcaster publishes.
        urdf_path: URDF of the arm for pinocchio IK (empty: the stand-in's ``z1`` preset, a
            labelled 6-DoF kinematic stand-in for Cybopal).
        ee_frame: URDF frame whose pose is the EE pose (required with ``urdf_path``; empty
            with the preset: its TCP).
        joint_prefix: per-arm joint-name prefix in /joint_states (``{arm}`` is replaced; empty
            for a single arm whose joints are unprefixed).
        gripper_topic: std_msgs/Float64 gripper command topic (``{arm}`` replaced; empty: no
            gripper).
        point_time_s: ``time_from_start`` of the single point of the ``positions`` form (s).
        point_fields: what each tick's trajectory carries (hermite_vla_ros/driver/
            joint_stream.py): ``positions`` (one point, positions only: the controller
            interpolates linearly and the joint velocity steps every tick), ``velocities``
            (cubic) or ``accelerations`` (quintic; the target when due plus a look-ahead).
        lookahead_points: points after the target along the stream, the last at rest
            (``velocities`` / ``accelerations``; 0 needs the controller's
            ``allow_nonzero_velocity_at_trajectory_end: true``).
        stamp_trajectories: stamp each trajectory's header with its send time (the
            controller then places the points at the bridge's times however late the
            message arrives; a message later than the look-ahead lead makes it jump) instead
            of zero (start on receipt: a late message only shifts the points later).
        state_timeout_s: no /joint_states for this long is a fault (s).
        connect_timeout_s: connect() waits this long for the first /joint_states (s).
    """

    controller_topic: str = "/joint_trajectory_controller/joint_trajectory"
    joint_states_topic: str = "/joint_states"
    urdf_path: str = ""
    ee_frame: str = ""
    joint_prefix: str = ""
    gripper_topic: str = ""
    point_time_s: float = param(0.1, gt=0)
    point_fields: Literal["positions", "velocities", "accelerations"] = "accelerations"
    lookahead_points: int = param(2, ge=0, le=10)
    stamp_trajectories: bool = False
    state_timeout_s: float = param(0.5, gt=0)
    connect_timeout_s: float = param(5.0, gt=0)

    def __post_init__(self) -> None:
        check_params(self, "ros2_control")  # ranges, and the point_fields Literal
        if self.urdf_path and not self.ee_frame:
            raise ValueError("ros2_control.ee_frame: required when urdf_path is set (the URDF "
                             "link whose pose is the EE pose)")
