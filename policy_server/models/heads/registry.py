"""Action heads by name (the values of ``model.variant``).

Adding a head: one module with a :class:`~policy_server.models.heads.base.PolicyNet` subclass
(its network, ``compute_loss``, ``sample_actions`` and capability flags) and one
:func:`register` line below, or a :func:`register` call from outside the package with the
class itself. Nothing else looks at the name: configuration validation, the CLIs, the
checkpoint loader, the trainer and the server all ask this registry.

This module imports no torch: a built-in head is registered as ``"module:Class"`` and its
module is imported on first use, so validating a configuration (on a robot without torch)
only needs the names.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Union

if TYPE_CHECKING:
    from policy_server.models.heads.base import PolicyNet

HeadTarget = Union[str, "type[PolicyNet]"]
"""A head class, or its ``"module:Class"`` path (imported on first use)."""

_HEADS: dict[str, HeadTarget] = {}


def register(name: str, head: HeadTarget) -> None:
    """Add ``head`` under ``name`` (then ``model.variant: <name>`` selects it).

    Raises:
        ValueError: ``name`` is empty or taken (the registered names are listed), or ``head``
            is neither a ``"module:Class"`` string nor a class.
    """
    if not isinstance(name, str) or not name or name in _HEADS:
        raise ValueError(f"head name {name!r} is empty or taken; registered: {list(_HEADS)}")
    if isinstance(head, str):
        if head.count(":") != 1:
            raise ValueError(f"head {name!r}: {head!r} must be 'module:Class'")
    else:
        from policy_server.models.heads.base import PolicyNet  # a class: torch is loaded

        if not (isinstance(head, type) and issubclass(head, PolicyNet)):
            raise ValueError(f"head {name!r} must be a PolicyNet subclass or 'module:Class', "
                             f"got {head!r}")
    _HEADS[name] = head


def unregister(name: str) -> None:
    """Remove a head added with :func:`register` (tests, plugins).

    Raises:
        ValueError: ``name`` is not registered.
    """
    if name not in _HEADS:
        raise ValueError(f"no head {name!r}; registered: {list(_HEADS)}")
    del _HEADS[name]


def head_names() -> tuple[str, ...]:
    """Names of the registered heads, in registration order (the built-in four first)."""
    return tuple(_HEADS)


def check_name(name: str, where: str = "model.variant") -> None:
    """Raise ``ValueError`` (naming ``where`` and the registered heads) for an unknown name."""
    if name not in _HEADS:
        raise ValueError(f"{where} = {name!r}: must be one of {list(_HEADS)}")


def head_class(name: str) -> "type[PolicyNet]":
    """The class registered as ``name`` (its module is imported on first use).

    Raises:
        ValueError: unknown name (the registered ones are listed), or a registered class that
            is not a PolicyNet.
    """
    check_name(name)
    target = _HEADS[name]
    if isinstance(target, str):
        module, _, attr = target.partition(":")
        target = getattr(importlib.import_module(module), attr)
        _HEADS[name] = target
    from policy_server.models.heads.base import PolicyNet

    if not (isinstance(target, type) and issubclass(target, PolicyNet)):
        raise ValueError(f"head {name!r} is {target!r}, not a PolicyNet subclass")
    return target


def rtc_head_names() -> tuple[str, ...]:
    """Registered heads whose sampler takes a real-time-chunking prefix
    (``supports_rtc``; imports every head's module)."""
    return tuple(n for n in _HEADS if head_class(n).supports_rtc)


# The built-in heads (docs/method.md section 4), one line each.
register("flow", "policy_server.models.heads.flow:FlowNet")
register("reg", "policy_server.models.heads.reg:RegNet")
register("ch", "policy_server.models.heads.ch:CHNet")
register("dh", "policy_server.models.heads.dh:DHNet")
