"""The ready-to-edit real-arm configs: each loads once filled in, and a FILL_ME left anywhere
(a file read by ``hermite-vla``, or the flat parameters a node gets) is refused in one line
naming every key still to fill."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hermite_vla_ros.config import (CONFIG_DIR, ConfigError, PLACEHOLDER, flat_parameters,
                                    from_ros_parameters, load_config)

REAL = {
    "franka_real": ("franka", ["driver.franka.host", "policy.checkpoint"]),
    "arx_real": ("arx", ["driver.arx.model", "driver.arx.interfaces[0]",
                         "driver.arx.interfaces[1]", "policy.checkpoint"]),
    "ros2_control_real": ("ros2_control", ["driver.ros2_control.urdf_path",
                                           "driver.ros2_control.ee_frame", "policy.checkpoint"]),
}


def _filled(text: str) -> str:
    return text.replace(f'"{PLACEHOLDER}"', '"filled"')


@pytest.mark.parametrize("name", sorted(REAL))
def test_template_is_refused_naming_each_key(name):
    with pytest.raises(ConfigError) as err:
        load_config(name)
    msg = str(err.value)
    assert "\n" not in msg and f"{name}.yaml: fill in " in msg
    for key in REAL[name][1]:
        assert key in msg
    listed = msg.split("fill in ", 1)[1].split(" (", 1)[0].split(", ")
    assert listed == REAL[name][1]


@pytest.mark.parametrize("name", sorted(REAL))
def test_filled_template_loads_with_its_backend(name, tmp_path: Path):
    path = tmp_path / f"{name}.yaml"
    path.write_text(_filled((CONFIG_DIR / f"{name}.yaml").read_text()))
    cfg = load_config(path)
    assert cfg.driver.backend == REAL[name][0]
    assert cfg.policy.checkpoint == "filled"


def test_one_placeholder_left_is_named_alone(tmp_path: Path):
    text = _filled((CONFIG_DIR / "franka_real.yaml").read_text())
    text = text.replace('host: "filled"', f'host: "{PLACEHOLDER}"')
    path = tmp_path / "franka.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"fill in driver\.franka\.host \(still 'FILL_ME'"):
        load_config(path)


def test_node_parameters_with_a_placeholder_are_refused():
    cfg = load_config("ros2_control_real", allow_placeholders=True)
    flat = flat_parameters(cfg)
    assert flat["driver.ros2_control.ee_frame"] == PLACEHOLDER
    with pytest.raises(ConfigError) as err:
        from_ros_parameters(flat)
    listed = str(err.value).split("fill in ", 1)[1].split(" (", 1)[0].split(", ")
    assert sorted(listed) == sorted(REAL["ros2_control_real"][1])
    flat = {k: ("x" if v == PLACEHOLDER else v) for k, v in flat.items()}
    assert from_ros_parameters(flat).driver.ros2_control.ee_frame == "x"


def test_templates_differ_from_their_sim_configs_only_where_the_arm_does():
    """Chunking and the executor's limits stay the stand-in's, so a policy moves from the
    stand-in to the arm with the same chunk contract."""
    for real, sim in (("franka_real", "franka_sim"), ("arx_real", "arx_sim"),
                      ("ros2_control_real", "cybopal_sim")):
        a = yaml.safe_load((CONFIG_DIR / f"{real}.yaml").read_text())["/**"]["ros__parameters"]
        b = yaml.safe_load((CONFIG_DIR / f"{sim}.yaml").read_text())["/**"]["ros__parameters"]
        assert a["chunk"] == b["chunk"] and a["executor"] == b["executor"], real
