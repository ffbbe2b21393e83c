"""Who gets a connection slot: the robot's reserved slots and evicting idle clients.

Pure decisions over the server's sessions (no I/O), so the rules read in one place:

- a client presenting the reserved key (the robot) takes one of ``reserved_slots`` slots
  kept apart from ``max_clients``; when those are taken it competes for the others. It is
  never evicted;
- any other client takes a free ``max_clients`` slot; when none is free it takes the slot of
  the client idle longest, if that one has done no inference for more than
  ``evict_idle_after_s`` and is not in the middle of a request; otherwise it is refused.

"Idle" counts from the handshake and from each inference reply; control frames and
websocket pings do not count as activity.
"""
from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Slot", "SlotDecision", "admit"]


@dataclass
class Slot:
    """What the admission rules need to know of one connection.

    Attributes:
        robot: it presented the reserved key (never evicted).
        reserved: it holds one of the reserved slots.
        last_active: ``time.monotonic()`` of the handshake or its last inference reply, s.
        busy: a request of it is being answered.
    """

    robot: bool = False
    reserved: bool = False
    last_active: float = field(default_factory=time.monotonic)
    busy: bool = False

    def idle_s(self, now: float) -> float:
        """Seconds without activity (0 while a request is answered)."""
        return 0.0 if self.busy else max(now - self.last_active, 0.0)


@dataclass(frozen=True)
class SlotDecision:
    """``admit``'s answer: ``ok`` (admitted), into a reserved slot or not, the session to
    evict first (or None), and the refusal text when not ``ok``."""

    ok: bool
    reserved: bool = False
    evict: Any = None
    refusal: str = ""


def admit(sessions: Iterable[Any], robot: bool, max_clients: int, reserved_slots: int,
          evict_idle_after_s: float, now: float | None = None,
          pending: Iterable[Slot] = ()) -> SlotDecision:
    """Decide on a newcomer.

    Args:
        sessions: the connected sessions (each with a ``slot`` :class:`Slot` attribute).
        robot: the newcomer presented the reserved key.
        max_clients: slots for everyone (besides the reserved ones).
        reserved_slots: slots for the reserved key only (0: no reserved key configured).
        evict_idle_after_s: how long a client must have been idle to lose its slot, s.
        now: ``time.monotonic()`` (default: now).
        pending: slots of connections admitted but not registered as sessions yet (their
            websocket handshake is still under way); they count as taken and are never
            evicted.
    """
    now = time.monotonic() if now is None else now
    sessions = list(sessions)
    pending = list(pending)
    taken_reserved = (sum(s.slot.reserved for s in sessions)
                      + sum(p.reserved for p in pending))
    if robot and taken_reserved < reserved_slots:
        return SlotDecision(True, reserved=True)
    shared = [s for s in sessions if not s.slot.reserved]
    n_shared = len(shared) + sum(not p.reserved for p in pending)
    if n_shared < max_clients:
        return SlotDecision(True)
    candidates = [s for s in shared if not s.slot.robot
                  and s.slot.idle_s(now) > evict_idle_after_s]
    if candidates:
        return SlotDecision(True, evict=max(candidates, key=lambda s: s.slot.idle_s(now)))
    return SlotDecision(False, refusal=(
        f"server busy: {n_shared} clients connected (max_clients={max_clients}), none "
        f"idle for more than evict_idle_after_s={evict_idle_after_s:g} s; retry later"))
