"""A scripted input device for tests and dry runs: ``--device fake:FILE``. Pure Python.

FILE is JSON Lines (or one JSON list) of states, each held from its time until the next:
``{"t": 1.0, "axes": [1, 0, 0, 0, 0, 0], "buttons": ["deadman"]}`` with ``t`` in seconds
since the device's first read on the node clock (sim time on the stand-in, so a script
drives the simulated arm the same way however fast the machine is), ``axes`` = x y z roll
pitch yaw in [-1, 1] (missing = zeros) and ``buttons`` = held roles (``deadman``,
``gripper``, ``start``, ``success``, ``discard``, ``quit``; missing = none). Times must
increase. Before the first state and after the last one's own time the device reads as the
state in force (nothing held before the first). The script's clock pauses from a ``start``
press until the episode has opened (see :meth:`FakeDevice.pause`).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from hermite_vla_ros.teleop.config import ROLES, DeviceState


MAX_PAUSE_S = 30.0  # a pause (s of node clock) longer than this ends by itself


class DeviceError(RuntimeError):
    """An input device cannot be opened or read; the message says what to install or plug."""


def parse_script(text: str, source: str = "<script>") -> list[tuple[float, DeviceState]]:
    """``(t, state)`` pairs from the text of a fake-device file.

    Raises:
        DeviceError: bad JSON, a bad entry (names the line, the key and what is allowed), or
            times that do not increase.
    """
    stripped = text.strip()
    try:
        items = json.loads(stripped) if stripped.startswith("[") else [
            json.loads(line) for line in stripped.splitlines() if line.strip()]
    except json.JSONDecodeError as exc:
        raise DeviceError(f"{source}: not JSON Lines / a JSON list of states: {exc}") from None
    out: list[tuple[float, DeviceState]] = []
    for i, item in enumerate(items, 1):
        where = f"{source}: state {i}"
        if not isinstance(item, dict) or "t" not in item:
            raise DeviceError(f"{where}: expected an object with 't' (s), 'axes' (6 numbers), "
                              f"'buttons' (roles), got {item!r}")
        extra = set(item) - {"t", "axes", "buttons"}
        if extra:
            raise DeviceError(f"{where}: unknown key(s) {sorted(extra)}; allowed: t, axes, buttons")
        t = item["t"]
        axes = item.get("axes", [0.0] * 6)
        buttons = item.get("buttons", [])
        if not isinstance(t, (int, float)) or not math.isfinite(t):
            raise DeviceError(f"{where}: 't' must be a finite number of seconds, got {t!r}")
        if (not isinstance(axes, list) or len(axes) != 6
                or not all(isinstance(a, (int, float)) and -1.0 <= a <= 1.0 for a in axes)):
            raise DeviceError(f"{where}: 'axes' must be 6 numbers in [-1, 1] (x y z roll pitch "
                              f"yaw), got {axes!r}")
        if not isinstance(buttons, list) or not set(buttons) <= set(ROLES):
            raise DeviceError(f"{where}: 'buttons' must be a list of roles {list(ROLES)}, got {buttons!r}")
        if out and t <= out[-1][0]:
            raise DeviceError(f"{where}: t={t} does not increase (previous t={out[-1][0]})")
        out.append((float(t), DeviceState(tuple(float(a) for a in axes), frozenset(buttons))))
    if not out:
        raise DeviceError(f"{source}: no states")
    return out


class FakeDevice:
    """Plays a script (see the module docstring) against the node clock."""

    def __init__(self, path: str | Path) -> None:
        p = Path(path)
        if not p.is_file():
            raise DeviceError(f"fake device script {str(p)!r} does not exist")
        self.script = parse_script(p.read_text(), str(p))
        self._t0: float | None = None
        self._paused_at: float | None = None

    def pause(self, now_s: float) -> None:
        """Hold the script's clock at ``now_s`` (node clock, s): a demonstrator who pressed
        ``start`` waits for the episode to open (teleop_node pauses on the press and resumes
        on ``/episode "start <n>"``), however long the scene reset takes."""
        if self._paused_at is None and self._t0 is not None:
            self._paused_at = now_s

    def resume(self, now_s: float) -> None:
        """Let the script's clock run again from where :meth:`pause` held it."""
        if self._paused_at is not None:
            self._t0 += max(0.0, now_s - self._paused_at)
            self._paused_at = None

    def read(self, now_s: float) -> DeviceState:
        """The state in force ``now_s - (time of the first read)`` seconds into the script
        (not counting paused time)."""
        if self._t0 is None:
            self._t0 = now_s
        if self._paused_at is not None and now_s - self._paused_at > MAX_PAUSE_S:
            self.resume(now_s)  # no episode opened (e.g. one was open already): play on
        t = (now_s if self._paused_at is None else self._paused_at) - self._t0
        state = DeviceState()
        for ts, s in self.script:
            if ts > t:
                break
            state = s
        return state

    def close(self) -> None:
        """Nothing to release."""
