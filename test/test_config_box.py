"""The executor's workspace box must lie inside the driver's (checked at configuration).

The executor brakes before its own box; the driver faults on any target outside its box, so
an executor box reaching beyond the driver's would turn the smooth boundary into a fault.
"""
from __future__ import annotations

import pytest

from hermite_vla_ros.config import CONFIG_DIR, ConfigError, StackConfig, from_mapping, load_config

DRIVER = {"workspace_min": [0.1, -0.5, 0.0], "workspace_max": [0.8, 0.5, 0.7]}


def _with_executor_box(lo, hi) -> dict:
    return {"driver": dict(DRIVER), "executor": {"workspace_min": lo, "workspace_max": hi}}


@pytest.mark.parametrize("lo, hi, key, axis", [
    ([0.1, -0.5, 0.0], [0.8, 0.5, 0.75], "workspace_max", "z"),   # above the driver's top
    ([0.05, -0.5, 0.0], [0.8, 0.5, 0.7], "workspace_min", "x"),   # behind the driver's back
    ([0.1, -0.6, 0.0], [0.8, 0.5, 0.7], "workspace_min", "y"),
])
def test_executor_box_outside_the_driver_box_is_refused(lo, hi, key, axis):
    with pytest.raises(ConfigError) as info:
        from_mapping(_with_executor_box(lo, hi), "box.yaml")
    msg = str(info.value)
    assert msg.startswith("box.yaml: ")
    assert f"executor.{key}.{axis}" in msg and f"driver.{key}.{axis}" in msg, msg
    # both boxes are named so the user sees what to change
    assert str(lo) in msg and str(hi) in msg, msg
    assert str(DRIVER["workspace_min"]) in msg and str(DRIVER["workspace_max"]) in msg, msg
    other = {"x", "y", "z"} - {axis}
    assert not any(f"executor.{key}.{a}" in msg for a in other), msg  # only the offending axis


def test_every_offending_axis_is_listed():
    with pytest.raises(ConfigError) as info:
        from_mapping(_with_executor_box([0.0, -0.5, -0.1], [0.9, 0.5, 0.7]))
    msg = str(info.value)
    for part in ("executor.workspace_min.x", "executor.workspace_min.z", "executor.workspace_max.x"):
        assert part in msg, msg


def test_executor_box_inside_or_equal_is_accepted():
    inner = from_mapping(_with_executor_box([0.105, -0.495, 0.005], [0.795, 0.495, 0.695]))
    assert inner.executor.workspace_max == (0.795, 0.495, 0.695)
    same = from_mapping(_with_executor_box(DRIVER["workspace_min"], DRIVER["workspace_max"]))
    assert same.executor.workspace_min == same.driver.workspace_min
    StackConfig()  # the defaults agree


@pytest.mark.parametrize("path", sorted(CONFIG_DIR.glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_configs_load_and_nest_the_boxes(path):
    cfg = load_config(path, allow_placeholders=True)  # *_real templates: FILL_ME
    ex, drv = cfg.executor, cfg.driver
    assert all(d <= e for d, e in zip(drv.workspace_min, ex.workspace_min)), (ex, drv)
    assert all(e <= d for d, e in zip(drv.workspace_max, ex.workspace_max)), (ex, drv)


def test_all_four_platforms_are_shipped():
    assert {p.stem for p in CONFIG_DIR.glob("*.yaml")} >= {"franka_sim", "bimanual_sim",
                                                           "arx_sim", "cybopal_sim"}
