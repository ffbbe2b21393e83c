"""Run-time ``ros2 param set`` of the chunk executor node's seam settings (no node state).

Which parameters may change is the node's schema (:mod:`hermite_vla_ros.node_params`: the
``executor.*`` fields marked ``runtime=True``); every other parameter is declared read-only,
and rclpy refuses a set of it before this callback runs. The values are validated by the
executor's own config (they apply from the next handover).
"""
from __future__ import annotations

from collections.abc import Iterable

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from hermite_vla_ros.config import ConfigError
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.node_params import NODE_SCHEMAS

RUNTIME = frozenset(NODE_SCHEMAS["chunk_executor_node"].runtime_keys())
"""The dotted keys the chunk executor node lets change while it runs."""


def apply_runtime_parameters(params: Iterable[Parameter],
                             core: ChunkExecutor) -> tuple[SetParametersResult, dict]:
    """Reconfigure ``core`` with the ``executor.*`` values among ``params``.

    Returns:
        (the result for rclpy, the changes applied: key -> value, empty when refused).
    """
    params = list(params)
    fixed = [p.name for p in params if p.name not in RUNTIME]
    if fixed:  # (read-only parameters never get here; this guards a schema slip)
        return SetParametersResult(successful=False, reason=(
            f"{fixed} cannot change while the node runs (restart it); changeable: "
            f"{sorted(RUNTIME)}")), {}
    changes = {p.name.removeprefix("executor."): p.value for p in params}
    if changes:
        try:
            core.reconfigure(**changes)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc)), {}
    return SetParametersResult(successful=True), changes
