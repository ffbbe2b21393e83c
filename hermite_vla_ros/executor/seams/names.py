"""The names of the seam strategies (the values of ``executor.blend``), without importing
any strategy: the configuration checks a name here, and
:mod:`hermite_vla_ros.executor.seams.registry` (which imports the strategies) keeps this list
in step with its table (test/test_seam_registry.py checks both)."""
from __future__ import annotations

STRATEGY_MODULES: dict[str, str] = {
    "none": "none",
    "ruckig": "ruckig",
    "hermite": "hermite",
    "crossfade": "crossfade",
    "ensemble": "ensemble",
    "centred": "centred",
}
"""Built-in strategy name -> its module in ``executor/seams`` (listing order)."""

_NAMES: list[str] = list(STRATEGY_MODULES)


def names() -> tuple[str, ...]:
    """Names of the registered strategies, in registration order."""
    return tuple(_NAMES)


def add(name: str) -> None:
    """Record a name registered from outside (:func:`~.registry.register` calls it)."""
    _NAMES.append(name)


def remove(name: str) -> None:
    """Forget a name added with :func:`add` (:func:`~.registry.unregister` calls it)."""
    _NAMES.remove(name)
