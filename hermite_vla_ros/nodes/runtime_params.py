"""Run-time ``ros2 param set`` of the chunk executor node's seam settings (no node state).

Only ``executor.*`` keys of :data:`~hermite_vla_ros.executor.config.RUNTIME_KEYS` change
while the node runs (they apply from the next handover); a key of another section of the
stack config is refused with the reason, naming what can change.
"""
from __future__ import annotations

from collections.abc import Iterable

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from hermite_vla_ros.config import ConfigError, StackConfig
from hermite_vla_ros.executor.config import RUNTIME_KEYS
from hermite_vla_ros.executor.core import ChunkExecutor


def apply_runtime_parameters(params: Iterable[Parameter],
                             core: ChunkExecutor) -> tuple[SetParametersResult, dict]:
    """Reconfigure ``core`` with the ``executor.*`` values among ``params``.

    Returns:
        (the result for rclpy, the changes applied: key -> value, empty when refused).
    """
    changes, fixed = {}, []
    for p in params:
        section, _, key = p.name.partition(".")
        if section == "executor":
            changes[key] = p.value
        elif section in StackConfig.__dataclass_fields__:
            fixed.append(p.name)
    if fixed:
        return SetParametersResult(successful=False, reason=(
            f"{fixed} cannot change while the node runs (restart it); changeable: "
            f"{['executor.' + k for k in RUNTIME_KEYS]}")), {}
    if changes:
        try:
            core.reconfigure(**changes)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc)), {}
    return SetParametersResult(successful=True), changes
