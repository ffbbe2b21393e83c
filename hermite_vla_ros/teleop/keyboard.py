"""The keyboard fallback: a terminal on stdin, no device library. Pure Python (termios).

Keys (a held key auto-repeats; it counts as held for ``teleop.key_hold_s`` after its last
press, since terminals report no release; motion keys imply the deadman):

====================  ======================================
``w`` / ``s``         +x / -x (forward / back)
``a`` / ``d``         +y / -y (left / right)
``r`` / ``f``         +z / -z (up / down)
``u`` / ``o``         +roll / -roll
``i`` / ``k``         +pitch / -pitch
``j`` / ``l``         +yaw / -yaw
space                 stop now (forget held keys)
``g``                 gripper toggle
``n``                 start an episode
``y``                 success (end the episode, keep it)
``x``                 discard (end the episode, drop it from training)
``q`` or Ctrl-C       quit
====================  ======================================

The terminal is put in non-canonical mode without echo and without signal keys (Ctrl-C
arrives as a key: quit) and restored by :meth:`KeyboardDevice.close`.
"""
from __future__ import annotations

import os
import select
import sys
import time

from hermite_vla_ros.teleop.config import DeviceState
from hermite_vla_ros.teleop.fake import DeviceError

MOTION_KEYS = {"w": (0, 1.0), "s": (0, -1.0), "a": (1, 1.0), "d": (1, -1.0),
               "r": (2, 1.0), "f": (2, -1.0), "u": (3, 1.0), "o": (3, -1.0),
               "i": (4, 1.0), "k": (4, -1.0), "j": (5, 1.0), "l": (5, -1.0)}
ROLE_KEYS = {"g": "gripper", "n": "start", "y": "success", "x": "discard", "q": "quit",
             "\x03": "quit"}
STOP_KEY = " "


class KeyState:
    """Key presses (with their wall time) -> device states; the pure part of the keyboard."""

    def __init__(self, hold_s: float) -> None:
        self.hold_s = hold_s
        self._last: dict[str, float] = {}  # motion key -> last press (s)
        self._pulses: set[str] = set()  # roles pressed since the last state

    def press(self, key: str, t: float) -> None:
        """One key press (or auto-repeat) at wall time ``t`` (s); unknown keys are ignored."""
        key = key.lower() if key != "\x03" else key
        if key == STOP_KEY:
            self._last.clear()
        elif key in MOTION_KEYS:
            self._last[key] = t
        elif key in ROLE_KEYS:
            self._pulses.add(ROLE_KEYS[key])

    def state(self, t: float) -> DeviceState:
        """Axes of the keys held at ``t``; each role pressed since the last call is held in
        this state only (one press = one rising edge)."""
        axes = [0.0] * 6
        for key, when in list(self._last.items()):
            if t - when > self.hold_s:
                del self._last[key]
                continue
            i, sign = MOTION_KEYS[key]
            axes[i] += sign
        buttons = set(self._pulses) | ({"deadman"} if self._last else set())
        self._pulses.clear()
        return DeviceState(tuple(max(-1.0, min(1.0, a)) for a in axes), frozenset(buttons))


class KeyboardDevice:
    """Reads the terminal on stdin without blocking."""

    def __init__(self, hold_s: float, stream=None) -> None:
        import termios

        self._stream = stream or sys.stdin
        if not self._stream.isatty():
            raise DeviceError("teleop.device keyboard needs a terminal on stdin (run "
                              "record-demos in a terminal), or use spacemouse, gamepad or "
                              "fake:FILE")
        self._fd = self._stream.fileno()
        self._saved = termios.tcgetattr(self._fd)
        mode = termios.tcgetattr(self._fd)
        mode[3] &= ~(termios.ICANON | termios.ECHO | termios.ISIG)
        mode[6][termios.VMIN], mode[6][termios.VTIME] = 0, 0
        termios.tcsetattr(self._fd, termios.TCSANOW, mode)
        self.keys = KeyState(hold_s)

    def read(self, now_s: float) -> DeviceState:
        """Drain pending key presses and return the state (``now_s`` is unused: key holds are
        timed on the wall clock, like the keyboard's auto-repeat)."""
        t = time.monotonic()
        while select.select([self._fd], [], [], 0.0)[0]:
            data = os.read(self._fd, 64)
            if not data:
                break
            for ch in data.decode(errors="ignore"):
                self.keys.press(ch, t)
        return self.keys.state(t)

    def close(self) -> None:
        """Restore the terminal."""
        import termios

        termios.tcsetattr(self._fd, termios.TCSANOW, self._saved)
