"""Teleop core: device state -> EE-delta chunks (deadman, deadband, scaling, gripper toggle,
episode keys) with the scripted fake device; keyboard key states; evdev axis scaling; the
``teleop.*`` parameter checks; the discard outcome of episode events."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hermite_vla_ros.teleop.config import (DeviceState, TeleopConfig, TeleopConfigError,
                                           parse_buttons, teleop_from_parameters)
from hermite_vla_ros.teleop.devices import normalize_abs, normalize_trigger, open_device
from hermite_vla_ros.teleop.fake import DeviceError, FakeDevice, parse_script
from hermite_vla_ros.teleop.keyboard import KeyState
from hermite_vla_ros.teleop.mapping import TeleopMapper, deadband
from vla_contracts.bags.episodes import parse_episodes
from vla_contracts.chunk_spec import ChunkSpec

SPEC = ChunkSpec(T=10, W=5, K=2, rate_hz=30.0, arms=("arm",))
DT = 1 / 30


def _script(tmp_path, states) -> str:
    path = tmp_path / "dev.jsonl"
    path.write_text("\n".join(json.dumps(s) for s in states))
    return str(path)


def test_fake_device_drives_deadman_scaling_gripper_and_events(tmp_path):
    cfg = TeleopConfig(device="fake:" + _script(tmp_path, [
        {"t": 0.0, "buttons": ["start"]},
        {"t": 0.5, "axes": [1, 0, 0, 0, 0, 0]},                        # no deadman: no motion
        {"t": 1.0, "axes": [1, 0, 0, 0, 0, -1], "buttons": ["deadman"]},
        {"t": 2.0, "axes": [0.05, 0, 0, 0, 0, 0], "buttons": ["deadman", "gripper"]},
        {"t": 3.0, "buttons": ["success", "discard"]},
    ]), max_speed_m_s=0.1, max_rot_speed_rad_s=0.5, deadband=0.1, motion_horizon_s=0.2)
    dev = open_device(cfg)
    mapper = TeleopMapper(cfg, SPEC)
    assert mapper.update(dev.read(10.0)) == ["start"]               # t = 0 (first read)
    assert mapper.update(dev.read(10.2)) == []                      # held: no second edge
    assert mapper.update(dev.read(10.6)) == []
    assert not mapper.chunk({"arm": 0.0})[:, :6].any()              # deadman released
    mapper.update(dev.read(11.0))
    c = mapper.chunk({"arm": 0.0})
    assert c.shape == (SPEC.T, SPEC.D)
    assert np.allclose(c[:6, 0], 0.1 * DT) and np.allclose(c[:6, 5], -0.5 * DT)  # full scale
    assert not c[6:, :6].any()                                      # holds after 0.2 s
    assert not c[:, 1:5].any() and not c[:, 6].any()
    mapper.update(dev.read(12.0))                                   # inside the deadband
    c = mapper.chunk({"arm": 0.0})
    assert not c[:, :6].any() and np.all(c[:, 6] == 1.0)            # gripper toggled closed
    assert mapper.update(dev.read(13.5)) == ["success", "discard"]
    assert np.all(mapper.chunk({"arm": 0.0})[:, 6] == 1.0)          # stays until next toggle


def test_diagonal_is_not_faster_and_deadband_is_continuous():
    cfg = TeleopConfig(device="keyboard", max_speed_m_s=0.1, deadband=0.2)
    m = TeleopMapper(cfg, SPEC)
    m.update(DeviceState((1.0, 1.0, 1.0, 0, 0, 0), frozenset({"deadman"})))
    assert np.linalg.norm(m.velocity()[:3]) == pytest.approx(0.1)
    assert deadband(np.array([0.2, 0.21, 0.6, -1.5]), 0.2) == pytest.approx([0, 0.0125, 0.5, -1])


def test_other_arm_holds_its_gripper_and_toggle_starts_from_measured():
    spec = ChunkSpec(T=4, W=2, K=2, rate_hz=30.0, arms=("left", "right"))
    m = TeleopMapper(TeleopConfig(device="keyboard", arm="right"), spec)
    m.update(DeviceState((0, 1.0, 0, 0, 0, 0), frozenset({"deadman"})))
    c = m.chunk({"left": 0.7, "right": 1.0})
    assert not c[:, 0:6].any() and np.all(c[:, 6] == 0.7)           # left holds
    assert c[0, 8] > 0 and np.all(c[:, 13] == 1.0)                 # right moves +y, closed
    m.update(DeviceState(buttons=frozenset({"gripper"})))
    assert np.all(m.chunk({"left": 0.7, "right": 1.0})[:, 13] == 0.0)  # toggled open
    m.sync_gripper(1.0)                                             # episode start
    assert np.all(m.chunk({"right": 1.0})[:, 13] == 1.0)


def test_keyboard_keys_hold_then_release():
    k = KeyState(hold_s=0.5)
    k.press("w", 0.0)
    k.press("J", 0.1)
    k.press("g", 0.1)
    s = k.state(0.2)
    assert s.axes == (1.0, 0, 0, 0, 0, 1.0) and s.buttons == {"deadman", "gripper"}
    assert k.state(0.3).buttons == {"deadman"}                      # a press is one edge
    assert k.state(0.55).axes == (0.0, 0, 0, 0, 0, 1.0)               # w expired, j held
    k.press(" ", 0.8)
    assert k.state(0.8) == DeviceState()                             # space: stop now
    k.press("\x03", 0.9)
    assert k.state(0.9).buttons == {"quit"}


def test_evdev_axis_scaling():
    assert normalize_abs(0, -32768, 32767) == pytest.approx(0.0, abs=1e-4)
    assert normalize_abs(32767, -32768, 32767) == 1.0
    assert normalize_abs(-32768, -32768, 32767) == -1.0
    assert normalize_abs(140, 0, 255, flat=15) == 0.0               # inside absinfo.flat
    assert normalize_abs(255, 0, 255) == 1.0
    assert normalize_trigger(0, 0, 1023) == 0.0 and normalize_trigger(1023, 0, 1023) == 1.0


def test_bad_scripts_and_parameters_name_the_problem(tmp_path):
    with pytest.raises(DeviceError, match="'axes' must be 6 numbers"):
        parse_script('{"t": 0, "axes": [2, 0, 0, 0, 0, 0]}')
    with pytest.raises(DeviceError, match="does not increase"):
        parse_script('{"t": 1}\n{"t": 1}')
    with pytest.raises(DeviceError, match="must be a list of roles"):
        parse_script('{"t": 0, "buttons": ["fire"]}')
    with pytest.raises(DeviceError, match="does not exist"):
        FakeDevice(tmp_path / "missing.jsonl")
    with pytest.raises(TeleopConfigError, match="allowed"):
        TeleopConfig(device="joystick").check(SPEC, 0.02, 0.1)
    with pytest.raises(TeleopConfigError, match="max_step_translation_m"):
        TeleopConfig(device="keyboard", max_speed_m_s=1.0).check(SPEC, 0.02, 0.1)
    with pytest.raises(TeleopConfigError, match="role one of"):
        parse_buttons("fire=1")
    with pytest.raises(TeleopConfigError, match="known"):
        teleop_from_parameters({"teleop.speed": 1.0})
    cfg = teleop_from_parameters({"teleop.device": "gamepad", "teleop.max_speed_m_s": 0.2,
                                  "teleop.buttons": "deadman=BTN_TL", "chunk.T": 5})
    assert (cfg.device, cfg.max_speed_m_s, cfg.buttons) == ("gamepad", 0.2, {"deadman": "BTN_TL"})


def test_discard_is_an_episode_outcome():
    notes: list[str] = []
    eps = parse_episodes([(1, "start 0"), (5, "end 0 discard stages=0"), (6, "start 1"),
                          (9, "end 1 success stages=2")], 0, 10, notes)
    assert [(e.index, e.outcome) for e in eps] == [(0, "discard"), (1, "success")] and not notes


def test_fake_device_script_waits_while_paused(tmp_path):
    """teleop_node pauses a scripted device from a start press until the episode opens: the
    script's clock does not run meanwhile, however long the scene reset takes."""
    dev = FakeDevice(_script(tmp_path, [{"t": 0.0, "buttons": ["start"]},
                                        {"t": 1.0, "buttons": ["success"]}]))
    assert dev.read(5.0).buttons == {"start"}
    dev.pause(5.0)
    assert dev.read(9.0).buttons == {"start"}          # 4 s of reset: still at t = 0
    dev.resume(9.0)
    assert dev.read(9.5).buttons == {"start"}          # t = 0.5
    assert dev.read(10.0).buttons == {"success"}       # t = 1.0
    dev.pause(10.0)
    assert dev.read(10.0 + 31.0).buttons == {"success"}  # a pause ends by itself after 30 s
    assert dev.read(10.0 + 31.0) == dev.read(10.0 + 45.0)
