"""One parameter schema per node: which parameters each of the six nodes declares.

A node declares the parameters of the stack config sections it reads (``chunk.*``,
``executor.*``, ...; :class:`~hermite_vla_ros.config.StackConfig`) plus its own (the Foxglove
port, the recorder's bag path, ``teleop.*``), each with the type, default, description and
range of :mod:`vla_contracts.param_schema`. A parameter is read-only unless its field is marked
``runtime=True`` *and* the node applies that section at run time (only the chunk executor
node, for its seam settings). The whole parameter file is still validated by every node, so a
bad key in any section is refused at start-up with one line. Pure Python: no rclpy (the
rclpy descriptors are built in ``nodes/param_descriptors.py``).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hermite_vla_ros.config import StackConfig
from hermite_vla_ros.config_schema import ConfigError, build, to_mapping
from hermite_vla_ros.teleop.config import TeleopConfig, teleop_from_parameters
from vla_contracts.param_schema import ParamSpec, param, schema

__all__ = ["NodeSchema", "NODE_SCHEMAS", "FoxgloveParams", "RecorderNodeParams", "node_schema"]


@dataclass(frozen=True)
class FoxgloveParams:
    """``foxglove_bridge_node``'s own parameters.

    Attributes:
        foxglove_host: address the Foxglove WebSocket server binds to (127.0.0.1: this machine
            only).
        foxglove_port: TCP port of the Foxglove WebSocket server (0 = any free port; the node
            logs the one it took).
    """

    foxglove_host: str = "127.0.0.1"
    foxglove_port: int = param(8765, ge=0, le=65535, allowed="in [0, 65535] (0 = any free port)")


@dataclass(frozen=True)
class RecorderNodeParams:
    """``recorder_node``'s own parameters.

    Attributes:
        bag_path: directory of the new bag ("" = ``recorder.bag_dir/run_<UTC time>``).
    """

    bag_path: str = ""


@dataclass(frozen=True)
class NodeSchema:
    """The parameters one node declares.

    Attributes:
        node: the node's name.
        sections: the StackConfig sections it reads (``chunk``, ``executor``, ...).
        extras: its own parameter groups: (dataclass, key prefix; "" = top-level names).
        runtime_sections: sections whose ``runtime=True`` fields this node applies while it
            runs; every other parameter it declares is read-only.
    """

    node: str
    sections: tuple[str, ...]
    extras: tuple[tuple[type, str], ...] = ()
    runtime_sections: tuple[str, ...] = ()

    def specs(self) -> list[ParamSpec]:
        """Every parameter of the node, in declaration order."""
        out = [s for s in schema(StackConfig) if s.name.split(".", 1)[0] in self.sections]
        for cls, prefix in self.extras:
            out.extend(schema(cls, prefix))
        return out

    def read_only(self, spec: ParamSpec) -> bool:
        """Whether this node refuses run-time changes of ``spec``."""
        return not (spec.rule.runtime and spec.name.split(".", 1)[0] in self.runtime_sections)

    def runtime_keys(self) -> tuple[str, ...]:
        """The dotted keys this node lets change while it runs."""
        return tuple(s.name for s in self.specs() if not self.read_only(s))

    def extra_values(self, flat: Mapping[str, Any]) -> dict[str, Any]:
        """The node's own parameters (flat dotted keys), validated against their schema,
        defaults filled in (``teleop.*`` as :func:`teleop_from_parameters` reads it).

        Raises:
            ValueError: an unknown key of the node's own prefix, a value of the wrong type or
                out of range, naming the key (ConfigError, TeleopConfigError, ParamError).
        """
        out: dict[str, Any] = {}
        for cls, prefix in self.extras:
            if cls is TeleopConfig:
                values = to_mapping(teleop_from_parameters(flat))
            else:
                names = {f.name for f in dataclasses.fields(cls)}
                mine = {k.removeprefix(f"{prefix}."): v for k, v in flat.items()
                        if (k.startswith(f"{prefix}.") if prefix else k in names)}
                try:
                    values = to_mapping(build(cls, mine, prefix))
                except ConfigError as exc:
                    raise ConfigError(f"{self.node} parameters: "
                                      f"{str(exc).removeprefix('.')}") from None
            out.update({f"{prefix}.{k}" if prefix else k: v for k, v in values.items()})
        return out


_NODES = (
    NodeSchema("chunk_executor_node", ("chunk", "executor"), runtime_sections=("executor",)),
    NodeSchema("policy_node", ("chunk", "executor", "model", "policy", "server")),
    NodeSchema("driver_node", ("chunk", "driver")),
    NodeSchema("recorder_node", ("chunk", "recorder"), extras=((RecorderNodeParams, ""),)),
    NodeSchema("teleop_node", ("chunk", "executor"), extras=((TeleopConfig, "teleop"),)),
    NodeSchema("foxglove_bridge_node", ("chunk", "driver", "model"),
               extras=((FoxgloveParams, ""),)),
)
NODE_SCHEMAS: dict[str, NodeSchema] = {s.node: s for s in _NODES}
"""The schema of each node of the stack, by node name."""


def node_schema(node: str) -> NodeSchema:
    """The schema of ``node``.

    Raises:
        KeyError: an unknown node name, listing the known ones.
    """
    try:
        return NODE_SCHEMAS[node]
    except KeyError:
        raise KeyError(f"no parameter schema for node {node!r}; known: "
                       f"{sorted(NODE_SCHEMAS)}") from None
