"""Driver backends by name (the values of ``driver.backend``), one :class:`DriverEntry` each.

An entry names the backend's factory, the class of its settings section
(``driver.<name>``, a field of :class:`~robot_drivers.config.DriverConfig`) and what the
factory needs from the program that hosts the driver (``needs``: e.g. ``node``, the rclpy
node a ROS-side backend publishes on). Capabilities of the driver itself are declared on its
class (:class:`~robot_drivers.base.Driver`).

Adding a backend: its module with a ``Driver`` subclass and a factory, its settings
dataclass and ``DriverConfig`` field, and one :func:`register` line (below, or from the
package that owns it: ``hermite_vla_ros`` registers its ROS-side ``ros2_control`` bridge,
so this package never imports ROS). Factories given as ``"module:function"`` are imported
on first use, so a missing vendor SDK only matters when its backend is selected.
"""
from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Union

from robot_drivers.backend_configs import ArxConfig, FrankaConfig
from robot_drivers.base import Driver, DriverError
from robot_drivers.mujoco_sim.config import MujocoConfig

if TYPE_CHECKING:
    from robot_drivers.config import DriverConfig

Factory = Callable[..., Driver]
"""``factory(config: DriverConfig, arms: tuple[str, ...], **needs) -> Driver`` (unconnected)."""


@dataclass(frozen=True)
class DriverEntry:
    """One registered backend.

    Attributes:
        name: the value of ``driver.backend``; its settings live in ``driver.<name>``.
        factory: the factory, or its ``"module:function"`` path (imported on first use).
        config_class: the dataclass of the ``driver.<name>`` section (a field of
            ``DriverConfig``), or None for a backend without settings.
        needs: keyword arguments the host must pass to :func:`create_driver` (``node``: the
            rclpy node of a ROS-side backend).
        simulated: the backend is a simulator (its driver a
            :class:`~robot_drivers.base.SimulatedDriver`): the stack runs on its clock
            (``use_sim_time``), known before the driver is built.
    """

    name: str
    factory: Union[str, Factory]
    config_class: type | None
    needs: tuple[str, ...] = ()
    simulated: bool = False

    def load(self) -> Factory:
        """The factory callable."""
        if callable(self.factory):
            return self.factory
        module, _, attr = self.factory.partition(":")
        return getattr(importlib.import_module(module), attr)


_ENTRIES: dict[str, DriverEntry] = {}


def register(entry: DriverEntry) -> None:
    """Add a backend.

    Raises:
        ValueError: the name is empty or taken (the registered ones are listed), or the
            factory is neither callable nor ``"module:function"``.
    """
    if not entry.name or entry.name in _ENTRIES:
        raise ValueError(f"driver backend name {entry.name!r} is empty or taken; registered: "
                         f"{known_backends()}")
    if not callable(entry.factory) and (not isinstance(entry.factory, str)
                                        or entry.factory.count(":") != 1):
        raise ValueError(f"driver backend {entry.name!r}: factory {entry.factory!r} must be a "
                         "callable or 'module:function'")
    _ENTRIES[entry.name] = entry


def unregister(name: str) -> None:
    """Remove a backend added with :func:`register` (tests, plugins).

    Raises:
        ValueError: ``name`` is not registered.
    """
    if name not in _ENTRIES:
        raise ValueError(f"no driver backend {name!r}; registered: {known_backends()}")
    del _ENTRIES[name]


def known_backends() -> list[str]:
    """Registered backend names, in registration order (the built-in ones first)."""
    return list(_ENTRIES)


def check_name(name: str, where: str = "driver.backend") -> None:
    """Raise ``ValueError`` (naming ``where`` and the registered backends) for an unknown name."""
    if name not in _ENTRIES:
        raise ValueError(f"{where} = {name!r}: must be one of {known_backends()}")


def entry(name: str) -> DriverEntry:
    """The entry of backend ``name``.

    Raises:
        DriverError: unknown name (the message lists the registered ones).
    """
    if name not in _ENTRIES:
        raise DriverError(f"unknown driver backend {name!r}; known backends: {known_backends()}")
    return _ENTRIES[name]


def create_driver(config: "DriverConfig", arms: tuple[str, ...], **host: Any) -> Driver:
    """Instantiate the backend named by ``config.backend`` (not yet connected).

    Args:
        config: the whole ``driver`` section.
        arms: arm names, in the order of ``chunk.arms``.
        host: what the hosting program offers (``node=...``); each backend gets the ones it
            ``needs``.

    Raises:
        DriverError: unknown backend name (the message lists the known ones), a settings
            section that is not the entry's ``config_class``, or a backend whose needs the
            host does not provide (named, with the host that does).
    """
    e = entry(config.backend)
    settings = getattr(config, e.name, None)
    if e.config_class is not None and not isinstance(settings, e.config_class):
        raise DriverError(f"driver backend {e.name!r} reads its settings from driver.{e.name}, "
                          f"which must be a {e.config_class.__name__}; got {settings!r}")
    missing = [n for n in e.needs if host.get(n) is None]
    if missing:
        raise DriverError(f"driver backend {e.name!r} needs {missing} from its host; run it "
                          "under driver_node (hermite_vla_ros), which provides them")
    return e.load()(config, tuple(arms), **{n: host[n] for n in e.needs})


# The built-in backends of this package, one line each (ros2_control is registered by
# hermite_vla_ros: its bridge speaks ROS).
register(DriverEntry("mujoco", "robot_drivers.mujoco_sim.driver:create", MujocoConfig,
                     simulated=True))
register(DriverEntry("franka", "robot_drivers.franka_driver:create", FrankaConfig))
register(DriverEntry("arx", "robot_drivers.arx_driver:create", ArxConfig))
