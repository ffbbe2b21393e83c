"""Input device backends: SpaceMouse (``pyspacemouse`` over HID), gamepad (``evdev``), the
keyboard (:mod:`~hermite_vla_ros.teleop.keyboard`) and the scripted fake
(:mod:`~hermite_vla_ros.teleop.fake`). Every backend has ``read(now_s) -> DeviceState`` and
``close()``; the vendor libraries are imported only when their device is opened.

Installing: SpaceMouse ``pip install pyspacemouse`` plus the system HID library
(``apt install libhidapi-hidraw0``, and a udev rule giving your user access to the
``/dev/hidraw*`` node); gamepad ``pip install evdev`` (Linux; membership of the ``input``
group to read ``/dev/input/event*``). The keyboard needs nothing.
"""
from __future__ import annotations

from hermite_vla_ros.teleop.config import ROLES, DeviceState, TeleopConfig
from hermite_vla_ros.teleop.fake import DeviceError, FakeDevice
from hermite_vla_ros.teleop.keyboard import KeyboardDevice

# SpaceMouse: index into state.buttons. Two-button models (Compact, Wireless) have 0 and 1
# only: bind the episode keys with teleop.buttons on a model with more, or use the keyboard.
SPACEMOUSE_BUTTONS = {"deadman": "0", "gripper": "1", "start": "2", "success": "3",
                      "discard": "4", "quit": "5"}
# Gamepad (Xbox / PlayStation layout as the Linux kernel names it).
GAMEPAD_BUTTONS = {"deadman": "BTN_TR", "gripper": "BTN_SOUTH", "start": "BTN_START",
                   "success": "BTN_NORTH", "discard": "BTN_WEST", "quit": "BTN_SELECT"}


def _bindings(defaults: dict[str, str], overrides: dict[str, str]) -> dict[str, str]:
    return {r: b for r, b in {**defaults, **overrides}.items() if r in ROLES}


class SpaceMouseDevice:
    """3Dconnexion SpaceMouse through ``pyspacemouse.open()``; each ``read()`` is the
    library's state (``x y z roll pitch yaw`` in [-1, 1], ``buttons`` a list of 0/1)."""

    def __init__(self, cfg: TeleopConfig) -> None:
        try:
            import pyspacemouse
        except ImportError as exc:
            raise DeviceError(f"teleop.device spacemouse needs pyspacemouse ({exc}): pip install "
                              "pyspacemouse, and the system HID library (apt install "
                              "libhidapi-hidraw0)") from None
        try:
            self._dev = pyspacemouse.open()
        except (RuntimeError, OSError, ValueError, AttributeError) as exc:
            raise DeviceError(f"no SpaceMouse could be opened: {exc} (is it plugged in, and "
                              "may your user read /dev/hidraw*?)") from None
        if not self._dev:  # pyspacemouse 1.x returns None when no device is found
            raise DeviceError("no SpaceMouse found (pyspacemouse.open() found no supported "
                              "device; is it plugged in, and may your user read /dev/hidraw*?)")
        self.bindings = {r: int(b) for r, b in _bindings(SPACEMOUSE_BUTTONS, cfg.buttons).items()}

    def read(self, now_s: float) -> DeviceState:
        s = self._dev.read()
        return spacemouse_state(s, self.bindings)

    def close(self) -> None:
        close = getattr(self._dev, "close", None)
        if close is not None:
            close()


def spacemouse_state(s, bindings: dict[str, int]) -> DeviceState:
    """A pyspacemouse state -> DeviceState (buttons by index; absent indices are released)."""
    pressed = list(s.buttons)
    held = {r for r, i in bindings.items() if 0 <= i < len(pressed) and pressed[i]}
    return DeviceState((s.x, s.y, s.z, s.roll, s.pitch, s.yaw), frozenset(held))


def normalize_abs(value: int, lo: int, hi: int, flat: int = 0) -> float:
    """An evdev absolute axis value -> [-1, 1] about the middle of ``[lo, hi]`` (absinfo
    ``min``/``max``); within ``flat`` of the middle it is 0."""
    mid = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    if half <= 0 or abs(value - mid) <= flat:
        return 0.0
    return max(-1.0, min(1.0, (value - mid) / half))


def normalize_trigger(value: int, lo: int, hi: int) -> float:
    """An evdev trigger (rest at ``lo``) -> [0, 1]."""
    return 0.0 if hi <= lo else max(0.0, min(1.0, (value - lo) / (hi - lo)))


class GamepadDevice:
    """A gamepad through ``evdev.InputDevice``: left stick x/y, triggers z (right up, left
    down), right stick yaw (x) / pitch (y), D-pad roll; axes scaled by each axis' absinfo.

    Events are drained with ``InputDevice.read()`` (it raises BlockingIOError when none is
    pending), so reading never blocks the node."""

    STICKS = {"ABS_X": (1, -1.0), "ABS_Y": (0, -1.0), "ABS_RX": (5, -1.0), "ABS_RY": (4, 1.0),
              "ABS_HAT0X": (3, 1.0)}  # code -> (axis index, sign)
    TRIGGERS = {"ABS_RZ": 1.0, "ABS_Z": -1.0}  # code -> sign on z

    def __init__(self, cfg: TeleopConfig) -> None:
        try:
            import evdev
        except ImportError as exc:
            raise DeviceError(f"teleop.device gamepad needs evdev ({exc}): pip install evdev "
                              "(Linux only)") from None
        self._ecodes = evdev.ecodes
        path = cfg.device_path or self._find(evdev)
        try:
            self._dev = evdev.InputDevice(path)
        except OSError as exc:
            raise DeviceError(f"cannot open gamepad {path}: {exc} (is your user in the 'input' "
                              "group?)") from None
        ec = evdev.ecodes
        self.bindings = {}
        for role, name in _bindings(GAMEPAD_BUTTONS, cfg.buttons).items():
            if name not in ec.ecodes:
                raise DeviceError(f"teleop.buttons {role}={name}: not an evdev key name (e.g. "
                                  "BTN_SOUTH, BTN_TR, BTN_START)")
            self.bindings[ec.ecodes[name]] = role
        self._abs = {}
        for name in list(self.STICKS) + list(self.TRIGGERS):
            code = ec.ecodes[name]
            try:
                info = self._dev.absinfo(code)
            except OSError:  # the pad lacks this axis
                continue
            self._abs[code] = (name, info.min, info.max, info.flat, info.value)
        self._held: set[str] = set()

    @staticmethod
    def _find(evdev) -> str:
        for path in evdev.list_devices():
            caps = evdev.InputDevice(path).capabilities()
            keys = caps.get(evdev.ecodes.EV_KEY, [])
            if evdev.ecodes.EV_ABS in caps and evdev.ecodes.BTN_SOUTH in keys:
                return path
        raise DeviceError("no gamepad found among /dev/input/event* (set teleop.device_path, "
                          "and check that your user may read them)")

    def read(self, now_s: float) -> DeviceState:
        ec = self._ecodes
        try:
            for ev in self._dev.read():
                if ev.type == ec.EV_ABS and ev.code in self._abs:
                    name, lo, hi, flat, _ = self._abs[ev.code]
                    self._abs[ev.code] = (name, lo, hi, flat, ev.value)
                elif ev.type == ec.EV_KEY and ev.code in self.bindings:
                    (self._held.add if ev.value else self._held.discard)(self.bindings[ev.code])
        except BlockingIOError:
            pass
        except OSError as exc:
            raise DeviceError(f"gamepad read failed (unplugged?): {exc}") from None
        axes = [0.0] * 6
        for name, lo, hi, flat, value in self._abs.values():
            if name in self.STICKS:
                i, sign = self.STICKS[name]
                axes[i] += sign * normalize_abs(value, lo, hi, flat)
            else:
                axes[2] += self.TRIGGERS[name] * normalize_trigger(value, lo, hi)
        return DeviceState(tuple(max(-1.0, min(1.0, a)) for a in axes), frozenset(self._held))

    def close(self) -> None:
        self._dev.close()


def open_device(cfg: TeleopConfig):
    """The backend ``cfg.device`` names, opened.

    Raises:
        DeviceError: the library is missing, no device is connected, or the fake script is bad.
    """
    if cfg.kind == "fake":
        return FakeDevice(cfg.device.split(":", 1)[1])
    if cfg.kind == "keyboard":
        return KeyboardDevice(cfg.key_hold_s)
    if cfg.kind == "spacemouse":
        return SpaceMouseDevice(cfg)
    if cfg.kind == "gamepad":
        return GamepadDevice(cfg)
    raise DeviceError(f"teleop.device {cfg.device!r}: allowed keyboard, spacemouse, gamepad, fake:FILE")
