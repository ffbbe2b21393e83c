"""Workspace box shared by the backends (pure numpy)."""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.config import ConfigError, from_mapping
from robot_drivers.config import DriverConfig
from robot_drivers.workspace import WorkspaceBox


def test_inside_and_each_axis_outside():
    box = WorkspaceBox(lower=(0.1, -0.2, 0.0), upper=(0.5, 0.2, 0.6))
    assert box.violation(np.array([0.3, 0.0, 0.3])) is None
    assert box.contains([0.1, -0.2, 0.0]) and box.contains([0.5, 0.2, 0.6])  # faces inclusive
    why = box.violation(np.array([0.6, -0.3, 0.3]))
    assert "x=0.6000 outside [0.1, 0.5]" in why and "y=-0.3000 outside [-0.2, 0.2]" in why
    assert "z=" not in why


@pytest.mark.parametrize("bad", [[np.nan, 0, 0], [0, np.inf, 0], [0.0, 0.0]])
def test_non_finite_or_misshaped_is_a_violation(bad):
    assert "not 3 finite numbers" in WorkspaceBox().violation(np.array(bad))


def test_from_driver_config_and_bad_box_rejected():
    cfg = DriverConfig(workspace_min=(0.0, -0.1, 0.0), workspace_max=(0.4, 0.1, 0.5))
    box = WorkspaceBox.from_driver_config(cfg)
    assert box.lower == (0.0, -0.1, 0.0) and not box.contains([0.45, 0.0, 0.1])
    with pytest.raises(ValueError, match="lower.y"):
        WorkspaceBox(lower=(0.0, 0.3, 0.0), upper=(1.0, 0.2, 1.0))
    with pytest.raises(ConfigError, match="workspace_min"):
        from_mapping({"driver": {"workspace_min": [1.0, 0.0, 0.0], "workspace_max": [0.5, 1, 1]}})


def test_franka_section_validated():
    with pytest.raises(ConfigError, match=r"realtime = 'sometimes': must be one of \['enforce', 'ignore'\]"):
        from_mapping({"driver": {"franka": {"realtime": "sometimes"}}})
    with pytest.raises(ConfigError, match="relative_dynamics_factor"):
        from_mapping({"driver": {"franka": {"relative_dynamics_factor": 1.5}}})
