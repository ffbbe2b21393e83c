"""Run-time ``ros2 param set`` of the chunk executor node's seam settings (no node state).

Which parameters may change is the executor's :data:`~hermite_vla_ros.executor.config.
RUNTIME_KEYS` (its fields marked ``runtime=True``; the node's schema,
:mod:`hermite_vla_ros.node_params`, declares every other parameter read-only from the same
marks, and rclpy refuses a set of one before this callback runs). The values are validated by
the executor's own config (they apply from the next handover).
"""
from __future__ import annotations

from collections.abc import Iterable

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from hermite_vla_ros.config import ConfigError
from hermite_vla_ros.executor.config import RUNTIME_KEYS
from hermite_vla_ros.executor.core import ChunkExecutor

RUNTIME = frozenset(f"executor.{k}" for k in RUNTIME_KEYS)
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
