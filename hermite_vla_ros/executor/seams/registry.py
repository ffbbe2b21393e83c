"""Seam strategies by name (the values of ``executor.blend``).

Adding a strategy: one module with a :class:`~hermite_vla_ros.executor.seams.base.SeamStrategy`
subclass, one line in :data:`STRATEGIES` and in
:data:`~hermite_vla_ros.executor.seams.names.STRATEGY_MODULES` (or :func:`register` from outside
the package), and its tests. The executor core never looks at the name.
"""
from __future__ import annotations

from hermite_vla_ros.executor.seams import names as strategy_names
from hermite_vla_ros.executor.seams.base import SeamStrategy
from hermite_vla_ros.executor.seams.centred import CentredSeam
from hermite_vla_ros.executor.seams.crossfade import CrossfadeSeam
from hermite_vla_ros.executor.seams.ensemble import EnsembleSeam
from hermite_vla_ros.executor.seams.hermite import HermiteSeam
from hermite_vla_ros.executor.seams.none import NoSeam
from hermite_vla_ros.executor.seams.ruckig import RuckigSeam

STRATEGIES: dict[str, type[SeamStrategy]] = {
    "none": NoSeam,
    "ruckig": RuckigSeam,
    "hermite": HermiteSeam,
    "crossfade": CrossfadeSeam,
    "ensemble": EnsembleSeam,
    "centred": CentredSeam,
}
"""Registered strategies in listing order (the built-in six first)."""


def names() -> tuple[str, ...]:
    """Names of the registered strategies, in registration order."""
    return strategy_names.names()


def register(name: str, strategy: type[SeamStrategy]) -> None:
    """Add ``strategy`` under ``name`` (then ``executor.blend: <name>`` selects it).

    Raises:
        ValueError: ``name`` is taken or empty, or ``strategy`` is not a SeamStrategy class.
    """
    if not name or name in STRATEGIES:
        raise ValueError(f"seam strategy name {name!r} is empty or taken; registered: "
                         f"{list(STRATEGIES)}")
    if not (isinstance(strategy, type) and issubclass(strategy, SeamStrategy)):
        raise ValueError(f"seam strategy {name!r} must be a SeamStrategy subclass, got "
                         f"{strategy!r}")
    STRATEGIES[name] = strategy
    strategy_names.add(name)


def unregister(name: str) -> None:
    """Remove a strategy added with :func:`register` (tests, plugins).

    Raises:
        ValueError: ``name`` is not registered.
    """
    if name not in STRATEGIES:
        raise ValueError(f"no seam strategy {name!r}; registered: {list(STRATEGIES)}")
    del STRATEGIES[name]
    strategy_names.remove(name)


def create(name: str) -> SeamStrategy:
    """A fresh instance of strategy ``name`` (one per executor: strategies keep run state).

    Raises:
        ValueError: unknown name; the message lists the registered ones.
    """
    try:
        cls = STRATEGIES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown seam strategy {name!r}; registered: {list(STRATEGIES)}") \
            from None
    return cls()
