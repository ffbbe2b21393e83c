"""Backends register by name; ``create_driver`` builds one from a DriverConfig.

Backends are imported lazily so a missing vendor SDK only matters when it is selected.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from robot_drivers.base import Driver, DriverError

if TYPE_CHECKING:
    from robot_drivers.config import DriverConfig

# name -> "module:factory"; factory(config: DriverConfig, arms: tuple[str, ...]) -> Driver
BACKENDS: dict[str, str] = {
    "mujoco": "robot_drivers.mujoco_sim.driver:create",
    "franka": "robot_drivers.franka_driver:create",
    "arx": "robot_drivers.arx_driver:create",
}


def known_backends() -> list[str]:
    return sorted(BACKENDS)


def create_driver(config: "DriverConfig", arms: tuple[str, ...]) -> Driver:
    """Instantiate the backend named by ``config.backend`` (not yet connected).

    Raises:
        DriverError: unknown backend name (the message lists the known ones).
    """
    if config.backend not in BACKENDS:
        raise DriverError(
            f"unknown driver backend {config.backend!r}; known backends: {known_backends()}"
        )
    module, _, factory = BACKENDS[config.backend].partition(":")
    return getattr(importlib.import_module(module), factory)(config, arms)
