"""Platform configuration: one YAML per platform in ROS ``ros__parameters`` layout.

Layout of ``config/<platform>.yaml`` (every node reads the wildcard section)::

    /**:
      ros__parameters:
        chunk: {T: 50, W: 20, K: 2, rate_hz: 30.0, arms: [arm]}
        executor: {...}
        model: {...}
        policy: {...}
        server: {...}
        driver: {...}
        recorder: {...}
        run: {...}

Missing keys take documented defaults; a bad key or value raises :class:`ConfigError` naming
the file, the dotted key, the value and what is allowed. Nodes get the same values through
``--ros-args --params-file`` as flat dotted parameters (``chunk.T``), which
:func:`from_ros_parameters` folds back into the same dataclasses.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from hermite_vla_ros.config_schema import ConfigError, build, to_mapping
from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.recorder.config import RecorderConfig
from hermite_vla_ros.policy.config import PolicyNodeConfig
from hermite_vla_ros.stack.config import RunConfig
from vla_contracts.chunk_spec import ChunkSpec
from policy_server.models.config import ModelConfig
from policy_server.server.config import ServerConfig
from robot_drivers.config import DriverConfig

__all__ = ["StackConfig", "ConfigError", "load_config", "from_ros_parameters", "flat_parameters",
           "PLACEHOLDER", "placeholder_keys"]

CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"


@dataclass(frozen=True)
class StackConfig:
    """Everything one platform needs, validated."""

    chunk: ChunkSpec = field(default_factory=ChunkSpec)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    policy: PolicyNodeConfig = field(default_factory=PolicyNodeConfig)
    server: ServerConfig = field(default_factory=ServerConfig)
    driver: DriverConfig = field(default_factory=DriverConfig)
    recorder: RecorderConfig = field(default_factory=RecorderConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self) -> None:
        if self.driver.backend == "mujoco":
            control = self.executor.control_rate(self.chunk.rate_hz)
            if abs(self.driver.mujoco.control_hz - control) > 1e-9:
                raise ConfigError(
                    f"driver.mujoco.control_hz = {self.driver.mujoco.control_hz:g} Hz must equal "
                    f"the executor's control rate {control:g} Hz (executor.control_rate_hz, "
                    f"0 = chunk.rate_hz): the stand-in steps one control period per command"
                )
        _check_box_inside(self.executor, self.driver)


_AXES = ("x", "y", "z")


def _check_box_inside(executor: ExecutorConfig, driver: DriverConfig) -> None:
    """The executor's workspace box must lie inside the driver's (equal corners allowed): the
    executor brakes to rest at its own box edge, while the driver faults on any target outside
    its box.

    Raises:
        ConfigError: naming both boxes and every offending axis.
    """
    bad = []
    for i, axis in enumerate(_AXES):
        if executor.workspace_min[i] < driver.workspace_min[i]:
            bad.append(f"executor.workspace_min.{axis} = {executor.workspace_min[i]:g} is below "
                       f"driver.workspace_min.{axis} = {driver.workspace_min[i]:g}")
        if executor.workspace_max[i] > driver.workspace_max[i]:
            bad.append(f"executor.workspace_max.{axis} = {executor.workspace_max[i]:g} is above "
                       f"driver.workspace_max.{axis} = {driver.workspace_max[i]:g}")
    if bad:
        raise ConfigError(
            f"the executor's workspace box {list(executor.workspace_min)}..."
            f"{list(executor.workspace_max)} must lie inside the driver's box "
            f"{list(driver.workspace_min)}...{list(driver.workspace_max)} (m, arm base frame; "
            f"the driver faults on targets outside its box): " + "; ".join(bad))


PLACEHOLDER = "FILL_ME"
"""What the ready-to-edit real-arm configs (``config/*_real.yaml``) hold where a value must be
filled in; a config still holding it is refused at start-up."""


def placeholder_keys(params: Any, prefix: str = "") -> list[str]:
    """Dotted keys (``driver.franka.host``, ``driver.arx.interfaces[0]``) whose string value
    still contains :data:`PLACEHOLDER`, in file order."""
    if isinstance(params, dict):
        return [k for key, value in params.items()
                for k in placeholder_keys(value, f"{prefix}.{key}" if prefix else str(key))]
    if isinstance(params, (list, tuple)):
        return [k for i, value in enumerate(params) for k in placeholder_keys(value, f"{prefix}[{i}]")]
    return [prefix] if isinstance(params, str) and PLACEHOLDER in params else []


def refuse_placeholders(params: Any, source: str) -> None:
    """Raise :class:`ConfigError` naming every key that still reads :data:`PLACEHOLDER`."""
    keys = placeholder_keys(params)
    if keys:
        raise ConfigError(
            f"{source}: fill in {', '.join(keys)} (still {PLACEHOLDER!r}; the comment beside each "
            f"key says what goes there, docs/robots.md explains the settings)")


def resolve_config_path(path: str | Path) -> Path:
    """Accept a path, or a bare platform name (``franka_sim``) found in ``config/``."""
    p = Path(path)
    if p.exists():
        return p
    candidate = CONFIG_DIR / f"{p.stem}.yaml"
    if p.parent == Path(".") and candidate.exists():
        return candidate
    known = sorted(q.stem for q in CONFIG_DIR.glob("*.yaml"))
    raise ConfigError(f"config file {str(path)!r} not found; bundled platforms: {known}")


def from_mapping(params: dict[str, Any] | None, source: str = "<config>") -> StackConfig:
    """Build a StackConfig from the ``ros__parameters`` mapping (nested dicts)."""
    try:
        return build(StackConfig, params or {}, "")
    except ConfigError as exc:
        msg = str(exc).removeprefix(".")
        raise ConfigError(f"{source}: {msg}") from None


def load_config(path: str | Path, allow_placeholders: bool = False) -> StackConfig:
    """Read ``config/<platform>.yaml`` (or any path) into a validated StackConfig.

    A value still reading :data:`PLACEHOLDER` is refused with the keys named, unless
    ``allow_placeholders`` (checking a ready-to-edit template without starting anything).
    """
    p = resolve_config_path(path)
    try:
        doc = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from None
    if not isinstance(doc, dict) or "/**" not in doc:
        raise ConfigError(f"{p}: expected a top-level '/**:' section (ROS params-file layout)")
    section = doc["/**"]
    if not isinstance(section, dict) or "ros__parameters" not in section:
        raise ConfigError(f"{p}: expected '/**: ros__parameters:'")
    if not allow_placeholders:
        refuse_placeholders(section["ros__parameters"], str(p))
    return from_mapping(section["ros__parameters"], str(p))


def _unflatten(flat: dict[str, Any]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for key, value in flat.items():
        node = tree
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def from_ros_parameters(flat: dict[str, Any], source: str = "<ros parameters>") -> StackConfig:
    """Fold flat dotted ROS parameters (``chunk.T``) into a StackConfig.

    Keys outside the StackConfig sections (``use_sim_time``, ...) are ignored.
    """
    sections = {f for f in StackConfig.__dataclass_fields__}
    mine = {k: v for k, v in flat.items() if k.split(".", 1)[0] in sections}
    refuse_placeholders(_unflatten(mine), source)
    return from_mapping(_unflatten(mine), source)


def flat_parameters(cfg: StackConfig) -> dict[str, Any]:
    """StackConfig -> flat dotted parameters (parameter overrides, ``-p key:=value``); empty
    lists and None values are left out because ROS parameters cannot hold them untyped (the
    nodes declare them typed, from the schema: ``nodes/param_descriptors.py``)."""
    out: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else k, v)
        elif value is not None and value != []:
            out[prefix] = value

    walk("", to_mapping(cfg))
    return out
