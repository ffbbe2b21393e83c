"""Platform YAMLs load into frozen dataclasses; bad keys/values fail naming key, value, allowed."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from hermite_vla_ros.config import (
    CONFIG_DIR,
    ConfigError,
    flat_parameters,
    from_ros_parameters,
    load_config,
)


def _write(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "cfg.yaml"
    p.write_text("/**:\n  ros__parameters:\n" + body)
    return p


def test_franka_sim_yaml():
    cfg = load_config(CONFIG_DIR / "franka_sim.yaml")
    c = cfg.chunk
    assert (c.T, c.W, c.K, c.rate_hz, c.D, c.D_c) == (50, 20, 2, 30.0, 7, 6)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.T = 10  # type: ignore[misc]


def test_bimanual_sim_yaml():
    c = load_config("bimanual_sim").chunk
    assert (c.D, c.D_c) == (14, 12)
    assert c.joint_names[7] == "right_dx" and c.gripper_index == (6, 13)


def test_every_bundled_config_loads():
    paths = sorted(CONFIG_DIR.glob("*.yaml"))
    assert len(paths) >= 2
    for p in paths:
        load_config(p, allow_placeholders=True)  # the *_real templates hold FILL_ME


def test_unknown_key_names_known_keys(tmp_path):
    p = _write(tmp_path, "    chunk:\n      T: 10\n      Wx: 5\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert "chunk" in msg and "Wx" in msg and "known keys" in msg and "'W'" in msg


def test_wrong_type_names_key_and_value(tmp_path):
    p = _write(tmp_path, "    chunk:\n      T: ten\n")
    with pytest.raises(ConfigError, match=r"chunk\.T = 'ten': must be an integer"):
        load_config(p)


def test_range_check_names_allowed_range(tmp_path):
    p = _write(tmp_path, "    chunk:\n      T: 10\n      W: 12\n")
    with pytest.raises(ConfigError, match=r"chunk.*W must be in \[1, T=10\], got 12"):
        load_config(p)


def test_literal_lists_allowed_values(tmp_path):
    p = _write(tmp_path, "    executor:\n      blend: magic\n")
    with pytest.raises(ConfigError, match=r"executor\.blend = 'magic': must be one of \['none', 'ruckig'"):
        load_config(p)


def test_unknown_section(tmp_path):
    p = _write(tmp_path, "    chunks: {T: 10}\n")
    with pytest.raises(ConfigError, match="unknown key.*chunks.*known keys"):
        load_config(p)


def test_layout_errors(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("chunk: {T: 10}\n")
    with pytest.raises(ConfigError, match=r"'/\*\*:'"):
        load_config(p)
    p.write_text("/**: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(p)
    with pytest.raises(ConfigError, match="bundled platforms"):
        load_config("no_such_platform")


def test_ros_parameter_roundtrip():
    cfg = load_config("bimanual_sim")
    flat = flat_parameters(cfg)
    assert flat["chunk.T"] == 50 and flat["chunk.arms"] == ["left", "right"]
    flat["use_sim_time"] = True  # ROS's own parameters are ignored
    assert from_ros_parameters(flat) == cfg


def test_stand_in_rate_must_match_executor_rate(tmp_path):
    p = _write(tmp_path, "    chunk: {rate_hz: 30.0}\n    driver:\n      mujoco: {control_hz: 50.0}\n")
    with pytest.raises(ConfigError, match=r"driver\.mujoco\.control_hz = 50 Hz must equal .* 30 Hz"):
        load_config(p)


def test_unknown_driver_backend_lists_known(tmp_path):
    p = _write(tmp_path, "    driver: {backend: kuka}\n")
    with pytest.raises(ConfigError, match=r"driver\.backend = 'kuka': must be one of \['mujoco', 'franka', 'arx', 'ros2_control'\]"):
        load_config(p)


def test_thread_priority_range_is_named(tmp_path):
    for bad in (-1, 100):
        p = _write(tmp_path, f"    executor:\n      thread_priority: {bad}\n")
        with pytest.raises(ConfigError, match=r"thread_priority must be 0 .* 1\.\.99, got "
                                              + str(bad)):
            load_config(p)
    p = _write(tmp_path, "    executor:\n      thread_priority: 50\n")
    assert load_config(p).executor.thread_priority == 50


def test_thread_priority_zero_keeps_the_scheduler_and_a_refusal_is_explained(monkeypatch):
    import os

    from hermite_vla_ros.nodes.realtime import set_thread_priority

    before = os.sched_getscheduler(0)
    assert set_thread_priority(0) is None and os.sched_getscheduler(0) == before

    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    msg = set_thread_priority(50)
    assert "SCHED_FIFO priority 50 refused" in msg and "CAP_SYS_NICE" in msg


@pytest.mark.parametrize("key, value", [
    ("max_velocity", "[.inf, 1.0, 1.0, 2.0, 2.0, 2.0]"),
    ("max_jerk", "[3000.0, .nan, 3000.0, 6000.0, 6000.0, 6000.0]"),
    ("stop_max_acceleration", "[1.0, 1.0, 1.0, 2.0, 2.0, -.inf]"),
    ("max_acceleration", "[8.0, 8.0, 0.0, 16.0, 16.0, 16.0]"),
    ("request_timeout_s", ".inf"),
])
def test_limits_must_be_finite_and_positive(tmp_path, key, value):
    """An infinite limit would turn the limiter off; zero or nan are no limit either."""
    p = _write(tmp_path, f"    executor:\n      {key}: {value}\n")
    with pytest.raises(ConfigError, match=rf"executor\.{key} must be .*finite number > 0, got"):
        load_config(p)
