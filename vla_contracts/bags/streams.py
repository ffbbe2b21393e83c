"""Per-topic time series of decoded contract messages, sampled by receive time (no rclpy).

Training cuts a bag into fixed-period samples ("the latest value of every stream at t"), so it
reads each topic as a :class:`TopicStream` on the recorder's clock (``log_ns``, one clock
domain for every topic). Values by contract type: ``PoseStamped`` -> float64 (7,) position m +
quaternion xyzw, ``Float64`` -> float, ``String`` -> str, ``Header`` -> stamp ns (int),
``Image`` -> uint8 (H, W, 3) RGB. Files, splits and truncated files are handled by
:func:`vla_contracts.bags.source.iter_raw`; what it recovered is in the returned notes.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vla_contracts.bags.reader import (FLOAT_TYPE, HEADER_TYPE, IMAGE_TYPE, POSE_TYPE,
                                       STRING_TYPE, check_types, decode_pose, decode_stamp)
from vla_contracts.bags.source import (DamagedMessageError, ReadNotes, SkippedMessages,
                                       UnknownTypeError, iter_raw)
from vla_contracts.images import image_to_rgb


def _pose(data: bytes, decode: Callable[[bytes], Any]) -> np.ndarray:
    return np.array(decode_pose(data, decode)[2], dtype=np.float64)


VALUE_DECODERS: dict[str, Callable[[bytes, Callable[[bytes], Any]], Any]] = {
    POSE_TYPE: _pose,
    FLOAT_TYPE: lambda data, decode: float(decode(data).data),
    STRING_TYPE: lambda data, decode: str(decode(data).data),
    HEADER_TYPE: lambda data, decode: decode_stamp(data, decode)[0],
    IMAGE_TYPE: lambda data, decode: image_to_rgb(decode(data)),
}


@dataclass
class TopicStream:
    """One topic's decoded values sorted by receive time (``log_ns``, int ns)."""

    log_ns: list[int] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.log_ns)

    def indices_at(self, t_ns: np.ndarray | list[int]) -> np.ndarray:
        """int64 index of the latest value received at or before each time of ``t_ns`` (int
        ns), -1 for times before the first one."""
        log = np.asarray(self.log_ns, dtype=np.int64)
        return np.searchsorted(log, np.asarray(t_ns, dtype=np.int64), side="right") - 1

    def at(self, t_ns: int) -> Any:
        """Latest value received at or before ``t_ns`` (``None`` before the first one)."""
        i = int(self.indices_at([t_ns])[0])
        return self.values[i] if i >= 0 else None


def read_streams(path: str | Path, expect: Mapping[str, str], purpose: str,
                 notes: ReadNotes | None = None) -> dict[str, TopicStream]:
    """Decode the expected topics of a bag into receive-time sorted streams.

    Args:
        path: rosbag2 directory or bare ``.mcap`` file.
        expect: topic -> contract type (one of :data:`VALUE_DECODERS`); a topic the bag does
            not hold gets an empty stream.
        purpose: who reads (e.g. ``training``), named in type errors.
        notes: collects file names and truncation / recovery notes.

    Raises:
        UnknownTypeError: a topic has another type than expected, an expected type has no
            decoder (the supported ones are listed), or an image has an unsupported encoding.
        BagError: the path is not a readable bag.
    """
    bad = sorted({ty for ty in expect.values() if ty not in VALUE_DECODERS})
    if bad:
        raise UnknownTypeError(f"no value decoder for {bad}; supported: {sorted(VALUE_DECODERS)}")
    streams = {t: TopicStream() for t in expect}
    checked: set[str] = set()
    notes = notes if notes is not None else ReadNotes()
    skipped = SkippedMessages()
    for raw in iter_raw(path, set(expect), notes):  # one pass: types checked on the way
        if raw.topic not in checked:
            check_types({raw.topic: raw.msgtype}, {raw.topic: expect[raw.topic]}, purpose)
            checked.add(raw.topic)
        try:
            value = VALUE_DECODERS[expect[raw.topic]](raw.data, raw.decode)
        except DamagedMessageError as exc:  # damaged bytes: skip the message, say where
            skipped.add(raw, exc)
            continue
        except ValueError as exc:  # an undecodable value (e.g. an image encoding)
            raise UnknownTypeError(f"topic {raw.topic!r}: {exc}") from None
        streams[raw.topic].log_ns.append(raw.log_ns)
        streams[raw.topic].values.append(value)
    skipped.note(notes)
    for s in streams.values():
        order = np.argsort(np.asarray(s.log_ns, dtype=np.int64), kind="stable")
        s.log_ns = [s.log_ns[i] for i in order]
        s.values = [s.values[i] for i in order]
    return streams
