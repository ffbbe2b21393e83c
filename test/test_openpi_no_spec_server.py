"""policy_node (``policy.backend: remote``) against an openpi-protocol server that sends only
model metadata (as openpi's servers do: no ``observation_spec``).

Before: policy_node subscribed to no camera ("cameras []") and every inference failed with
"observation has no key 'images/scene'", so the arm never moved. Now the cameras come from the
configuration (``model.cameras`` of an image model; ``policy.cameras`` overrides), and a key
map that renames a camera policy_node would not feed refuses the start with one line saying
what to set.

The end-to-end test runs ``hermite-vla stack`` (MuJoCo stand-in, recorder) against
test/openpi_style_client.py's ``OpenpiStyleServer`` (openpi's serving loop re-implemented,
none of our server code) whose policy needs openpi's LIBERO keys and answers a chunk that
moves the EE along +x; the bag shows the arm moved.
"""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from hermite_vla_ros.config import load_config
from hermite_vla_ros.policy.backend import policy_cameras
from openpi_style_client import OpenpiStyleServer
from test_recorder_core import read_both

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "franka_sim.yaml"
KEY_MAP = ["images/scene=observation/image", "images/wrist=observation/wrist_image",
           "state=observation/state"]
STEP_M = 0.0005  # +x per chunk step (m): 15 mm/s at 30 Hz, far inside the executor's limits
pytestmark = pytest.mark.timeout(400)


def _cfg(**policy):
    cfg = load_config(CONFIG)
    client = dataclasses.replace(cfg.server.client, key_map=tuple(KEY_MAP))
    return dataclasses.replace(cfg, policy=dataclasses.replace(cfg.policy, backend="remote", **policy),
                               server=dataclasses.replace(cfg.server, client=client))


OPENPI_METADATA = {"policy": "pi0_libero", "action_horizon": 50}  # no observation_spec


def test_cameras_come_from_the_model_section_without_a_spec():
    assert policy_cameras(OPENPI_METADATA, _cfg()) == ("scene", "wrist")
    assert policy_cameras(OPENPI_METADATA, _cfg(cameras=("wrist", "scene"))) == ("wrist", "scene")
    # a spec, when sent, still decides
    spec = {"observation_spec": {"images": {"scene": {"shape": [96, 96, 3], "dtype": "uint8"}}}}
    cfg = _cfg()
    cfg = dataclasses.replace(cfg, server=dataclasses.replace(cfg.server, client=dataclasses.replace(
        cfg.server.client, key_map=("images/scene=observation/image",))))
    assert policy_cameras(spec, cfg) == ("scene",)


def test_a_key_map_camera_that_would_not_be_fed_refuses_the_start():
    with pytest.raises(ValueError) as info:
        policy_cameras(OPENPI_METADATA, _cfg(cameras=("scene",)))
    msg = str(info.value)
    assert "\n" not in msg and "['wrist']" in msg and "set policy.cameras" in msg, msg
    state_cfg = _cfg()
    state_cfg = dataclasses.replace(state_cfg, model=dataclasses.replace(
        state_cfg.model, observation="state", objects=("pot", "lid", "block")))
    with pytest.raises(ValueError, match=r"model.observation = 'state'.*set policy.cameras"):
        policy_cameras(OPENPI_METADATA, state_cfg)


class LiberoLikePolicy:
    """What an openpi LIBERO server reads (``observation/image`` ...) -> a +x chunk."""

    def __init__(self, T: int, D: int) -> None:
        self.T, self.D = T, D

    def __call__(self, obs: dict) -> dict:
        for key in ("observation/image", "observation/wrist_image"):
            img = obs[key]  # KeyError, as openpi's transforms raise, when a camera is missing
            assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3, img.shape
        assert obs["observation/state"].shape == (8,) and isinstance(obs["prompt"], str)
        actions = np.zeros((self.T, self.D), np.float32)
        actions[:, 0] = STEP_M
        return {"actions": actions}


def _write_params(path: Path, url: str) -> None:
    doc = yaml.safe_load(CONFIG.read_text())
    params = doc["/**"]["ros__parameters"]
    params["policy"].update(backend="remote", url=url)
    params["policy"].pop("checkpoint", None)
    params["server"]["client"]["key_map"] = KEY_MAP
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def test_stack_drives_the_arm_from_a_server_without_observation_spec(tmp_path, ros_domain):
    _ctx, domain = ros_domain
    cfg = load_config(CONFIG)
    policy = LiberoLikePolicy(cfg.chunk.T, cfg.chunk.D)
    with OpenpiStyleServer(policy, metadata=OPENPI_METADATA) as server:
        params = tmp_path / "openpi_remote.yaml"
        _write_params(params, f"ws://127.0.0.1:{server.port}")
        bag = tmp_path / "bag"
        cmd = [sys.executable, "-m", "hermite_vla_ros.cli.main", "stack", "--config", str(params),
               "--duration", "6", "--episodes", "1", "--bag", str(bag), "--no-stop-on-success",
               "--log-dir", str(tmp_path / "logs"), "--json", "--no-report"]
        proc = subprocess.run(cmd, cwd=ROOT, env=dict(os.environ, ROS_DOMAIN_ID=str(domain)),
                              capture_output=True, text=True, timeout=300)
        requests = list(server.requests)
    log = (tmp_path / "logs" / "policy_node.log").read_text()
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr}\n{log[-2000:]}"
    assert "cameras ['scene', 'wrist']" in log, log[-2000:]
    result = json.loads(proc.stdout)
    assert result["episodes"][0]["chunks"] >= 3, result["episodes"]
    assert len(requests) >= 3 and {"observation/image", "observation/wrist_image",
                                   "observation/state", "prompt"} <= set(requests[0])
    _, by_rosbags = read_both(bag)
    ep = result["episodes"][0]
    xs = [m.pose.position.x for m in by_rosbags["/arm/ee_pose"]
          if ep["start_s"] <= m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 <= ep["end_s"]]
    assert len(xs) > 30
    assert xs[-1] - xs[0] > 0.02, f"the arm did not move along +x: {xs[0]:.4f} -> {xs[-1]:.4f} m"
