"""Teleop settings (``teleop.*`` ROS parameters of ``teleop_node``) and the device state every
backend produces. Pure Python.

A device state is six axes in [-1, 1] in the order ``x y z roll pitch yaw`` (base frame of the
arm: +x forward, +y left, +z up; rotations about those axes) and the set of *roles* whose
button is held: ``deadman`` (motion only while held), ``gripper`` (each press toggles open /
closed), ``start`` / ``success`` / ``discard`` (episode keys) and ``quit``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from hermite_vla_ros.config_schema import ConfigError, build
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.param_schema import ParamError, check_params, param

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
ROLES = ("deadman", "gripper", "start", "success", "discard", "quit")
EVENT_ROLES = ("start", "success", "discard", "quit")  # a press of these is an event
DEVICE_KINDS = ("keyboard", "spacemouse", "gamepad", "fake:FILE")


@dataclass(frozen=True)
class DeviceState:
    """One reading of an input device.

    Attributes:
        axes: x y z roll pitch yaw, each in [-1, 1] (full deflection = 1).
        buttons: roles whose button is held (subset of :data:`ROLES`).
    """

    axes: tuple[float, float, float, float, float, float] = (0.0,) * 6
    buttons: frozenset[str] = frozenset()


class TeleopConfigError(ValueError):
    """A bad ``teleop.*`` value; the message names it and what is allowed."""


@dataclass(frozen=True)
class TeleopConfig:
    """``teleop.*`` parameters.

    Attributes:
        device: ``keyboard``, ``spacemouse``, ``gamepad`` or ``fake:<file>`` (a scripted
            device, :mod:`hermite_vla_ros.teleop.fake`).
        device_path: gamepad event device (``/dev/input/eventN``; "" = the first joystick).
        arm: the arm the device drives ("" = the first of ``chunk.arms``); others hold.
        max_speed_m_s: EE speed at full deflection (m/s, norm of the translation).
        max_rot_speed_rad_s: rotation speed at full deflection (rad/s per axis).
        deadband: deflection below this fraction of full scale is zero; above it the
            axis is rescaled so that motion starts from 0 continuously.
        motion_horizon_s: each chunk moves for this long, then holds (s): if teleop stops
            answering, the arm moves at most this much further before the executor holds.
        poll_hz: device read rate (Hz).
        key_hold_s: keyboard only: a key counts as held this long after its last press or
            auto-repeat (terminals report no key release).
        buttons: role -> device button (spacemouse: index into ``state.buttons``; gamepad:
            an evdev key name such as ``BTN_TR``); roles left out keep the backend's default.
        wait_subscribers: read the device only once ``/teleop/event`` has this many
            subscribers (record-demos sets 1: its session), so no event is lost.
    """

    device: str = "keyboard"
    device_path: str = ""
    arm: str = ""
    max_speed_m_s: float = param(0.1, gt=0)
    max_rot_speed_rad_s: float = param(0.5, gt=0)
    deadband: float = param(0.1, ge=0, lt=1)
    motion_horizon_s: float = param(0.5, gt=0)
    poll_hz: float = param(60.0, gt=0)
    key_hold_s: float = param(0.5, gt=0)
    buttons: dict[str, str] = field(default_factory=dict)
    wait_subscribers: int = param(0, ge=0)

    def check(self, spec: ChunkSpec, max_step_translation_m: float,
              max_step_rotation_rad: float) -> None:
        """Raise :class:`TeleopConfigError` naming the first bad value."""
        kind = self.device.split(":", 1)[0]
        if kind not in ("keyboard", "spacemouse", "gamepad", "fake") or (
                kind == "fake" and not self.device[5:]) or (kind != "fake" and ":" in self.device):
            raise TeleopConfigError(f"teleop.device {self.device!r}: allowed {list(DEVICE_KINDS)}")
        if self.arm and self.arm not in spec.arms:
            raise TeleopConfigError(f"teleop.arm {self.arm!r} is not one of chunk.arms {list(spec.arms)}")
        try:
            check_params(self, "teleop")
        except ParamError as exc:
            raise TeleopConfigError(str(exc)) from None
        if self.max_speed_m_s * spec.dt > max_step_translation_m:
            raise TeleopConfigError(
                f"teleop.max_speed_m_s {self.max_speed_m_s} m/s is {self.max_speed_m_s * spec.dt:.4g} "
                f"m per chunk step; the executor refuses more than executor.max_step_translation_m "
                f"= {max_step_translation_m} m (allowed: <= {max_step_translation_m / spec.dt:.4g} m/s)")
        if self.max_rot_speed_rad_s * spec.dt > max_step_rotation_rad:
            raise TeleopConfigError(
                f"teleop.max_rot_speed_rad_s {self.max_rot_speed_rad_s} rad/s exceeds "
                f"executor.max_step_rotation_rad = {max_step_rotation_rad} rad per step "
                f"(allowed: <= {max_step_rotation_rad / spec.dt:.4g} rad/s)")
        bad = sorted(set(self.buttons) - set(ROLES))
        if bad:
            raise TeleopConfigError(f"teleop.buttons: unknown role(s) {bad}; roles: {list(ROLES)}")

    @property
    def kind(self) -> str:
        return self.device.split(":", 1)[0]


def parse_buttons(text: str) -> dict[str, str]:
    """``"deadman=0,gripper=1"`` -> ``{"deadman": "0", "gripper": "1"}`` ("" = none).

    Raises:
        TeleopConfigError: an item is not ``role=button`` or names an unknown role.
    """
    out: dict[str, str] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        role, sep, button = item.partition("=")
        if not sep or not button.strip() or role.strip() not in ROLES:
            raise TeleopConfigError(f"teleop.buttons item {item!r}: expected role=button with "
                                    f"role one of {list(ROLES)}")
        out[role.strip()] = button.strip()
    return out


def teleop_from_parameters(flat: dict[str, object]) -> TeleopConfig:
    """TeleopConfig from flat ROS parameters (``teleop.<name>``; others are ignored), typed and
    range-checked by the schema (``teleop.buttons`` is ``role=button,...`` text).

    Raises:
        TeleopConfigError: an unknown ``teleop.*`` key (the known ones are listed), a value of
            the wrong type or out of range, naming the key.
    """
    values = {k.removeprefix("teleop."): v for k, v in flat.items() if k.startswith("teleop.")}
    if "buttons" in values:
        if not isinstance(values["buttons"], str):
            raise TeleopConfigError(f"teleop.buttons = {values['buttons']!r}: must be "
                                    "role=button text, e.g. 'deadman=0,gripper=1'")
        values["buttons"] = parse_buttons(values["buttons"])
    try:
        return build(TeleopConfig, values, "teleop")
    except ConfigError as exc:
        raise TeleopConfigError(str(exc)) from None
