"""Rename observation keys for a remote server that names them differently.

Entries are ``"ours=theirs"``. ``ours`` is a slash path into this project's nested
observation (``images/scene``, ``state``, ``images`` for the whole sub-map). ``theirs`` is the
key the remote server expects, taken literally at the top level (openpi's keys contain
slashes: ``observation/image``); dots nest (``images.cam_high`` puts the value at
``{"images": {"cam_high": ...}}``). Unmapped keys stay where they are.

Example, this project's single-arm observation to openpi's LIBERO example::

    KeyMap.parse(["images/scene=observation/image", "images/wrist=observation/wrist_image",
                  "state=observation/state"])
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["KeyMap"]


def _pop_path(tree: dict[str, Any], path: list[str], entry: str) -> Any:
    node = tree
    for i, part in enumerate(path[:-1]):
        child = node.get(part)
        if not isinstance(child, Mapping):
            raise KeyError(f"key map entry {entry!r}: observation has no "
                           f"{'/'.join(path[:i + 1])!r} map")
        child = dict(child)  # copy on write: the caller's observation is never modified
        node[part] = child
        node = child
    if path[-1] not in node:
        raise KeyError(f"key map entry {entry!r}: observation has no key {'/'.join(path)!r}; "
                       f"keys at that level: {sorted(node)}")
    value = node.pop(path[-1])
    # drop maps emptied by the move, so only what the remote expects is sent
    for depth in range(len(path) - 1, 0, -1):
        parent = tree
        for part in path[:depth - 1]:
            parent = parent[part]
        if parent[path[depth - 1]] == {}:
            del parent[path[depth - 1]]
    return value


class KeyMap:
    """An ordered list of (our path, their key) renames."""

    def __init__(self, pairs: Iterable[tuple[str, str]] = ()) -> None:
        self.pairs = [(ours.strip().strip("/"), theirs.strip()) for ours, theirs in pairs]

    @classmethod
    def parse(cls, entries: Iterable[str]) -> KeyMap:
        """From ``"ours=theirs"`` strings (the config form).

        Raises:
            ValueError: an entry without ``=`` or with an empty side.
        """
        pairs = []
        for entry in entries:
            ours, sep, theirs = entry.partition("=")
            if not sep or not ours.strip() or not theirs.strip():
                raise ValueError(f"key map entry {entry!r} must look like "
                                 f"'images/scene=observation/image'")
            pairs.append((ours, theirs))
        return cls(pairs)

    def __bool__(self) -> bool:
        return bool(self.pairs)

    def apply(self, obs: Mapping[str, Any]) -> dict[str, Any]:
        """Return a renamed copy of ``obs`` (the input is not modified).

        Raises:
            KeyError: a mapped key is absent from the observation (names it).
        """
        out = dict(obs)
        moved = []
        for ours, theirs in self.pairs:
            moved.append((theirs, _pop_path(out, ours.split("/"), f"{ours}={theirs}")))
        for theirs, value in moved:
            *parents, leaf = theirs.split(".")
            node = out
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
        return out
