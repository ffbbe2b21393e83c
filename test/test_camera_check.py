"""An image checkpoint whose cameras or frame sizes the configured driver does not publish is
refused at start-up (``hermite-vla stack`` preflight and the policy node's ``create_policy``)
with one line naming what it needs and what the config publishes."""
from __future__ import annotations

import dataclasses
import re

import pytest

from hermite_vla_ros.cli.main import main
from hermite_vla_ros.config import load_config
from hermite_vla_ros.policy.backend import check_checkpoint, create_policy
from policy_server.checkpoint import create_untrained_checkpoint
from policy_server.models.config import ModelConfig

CONFIG = "config/franka_sim.yaml"


@pytest.fixture(scope="module")
def image_checkpoint(tmp_path_factory):
    """An (untrained) image checkpoint needing scene and wrist at 96x96."""
    cfg = load_config(CONFIG)
    model = ModelConfig(cameras=("scene", "wrist"), image_size=(96, 96), d_model=32,
                        cnn_channels=(8, 16), expert_layers=1, text_encoder="hashed")
    return create_untrained_checkpoint(tmp_path_factory.mktemp("ck") / "img", cfg.chunk, model)


def _scene_only_yaml(tmp_path, width: int = 64):
    """franka_sim.yaml with the stand-in rendering only the scene camera, at width px."""
    text = open(CONFIG).read()
    text, n = re.subn(r"(\n {8}cameras: )\[scene, wrist\]", r"\1[scene]", text)
    text, m = re.subn(r"(\n {8}camera_width: )96", rf"\g<1>{width}", text)
    assert n == 1 and m == 1
    path = tmp_path / "scene_only.yaml"
    path.write_text(text)
    return path


def test_stack_refuses_a_checkpoint_whose_cameras_are_not_published(tmp_path, capsys,
                                                                    image_checkpoint):
    rc = main(["stack", "--config", str(_scene_only_yaml(tmp_path)), "--checkpoint",
               str(image_checkpoint)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1, err
    assert "needs cameras scene 96x96, wrist 96x96" in err
    assert "publishes scene 96x64" in err  # height x width
    assert "not published: wrist" in err and "scene is 96x64" in err


def test_policy_node_start_up_refuses_it_too(tmp_path, image_checkpoint):
    cfg = load_config(_scene_only_yaml(tmp_path, width=96))
    cfg = dataclasses.replace(cfg, policy=dataclasses.replace(cfg.policy,
                                                              checkpoint=str(image_checkpoint)))
    with pytest.raises(ValueError, match=r"not published: wrist\)"):
        create_policy(cfg)


def test_published_cameras_and_camera_map_are_accepted(tmp_path, image_checkpoint):
    check_checkpoint(load_config(CONFIG), image_checkpoint)  # scene + wrist at 96x96
    cfg = load_config(_scene_only_yaml(tmp_path, width=96))
    mapped = dataclasses.replace(cfg, policy=dataclasses.replace(
        cfg.policy, camera_map=("wrist=scene",)))
    check_checkpoint(mapped, image_checkpoint)  # the scene camera feeds both
    state = "models/franka_sim_state_ch"  # no images: nothing to publish
    check_checkpoint(cfg, state)


def test_a_camera_mapped_to_an_external_stream_is_not_the_drivers(tmp_path, image_checkpoint):
    cfg = load_config(_scene_only_yaml(tmp_path, width=96))
    external = dataclasses.replace(cfg, policy=dataclasses.replace(
        cfg.policy, camera_map=("wrist=usb_wrist",)))
    check_checkpoint(external, image_checkpoint)  # another node publishes usb_wrist
    unmapped_small = load_config(_scene_only_yaml(tmp_path, width=64))
    mapped_small = dataclasses.replace(unmapped_small, policy=dataclasses.replace(
        unmapped_small.policy, camera_map=("wrist=usb_wrist",)))
    with pytest.raises(ValueError, match=r"scene is 96x64"):
        check_checkpoint(mapped_small, image_checkpoint)  # the driver's own camera still is


def test_a_real_arm_is_not_checked_and_no_driver_is_made(image_checkpoint):
    cfg = load_config(CONFIG)
    for backend in ("ros2_control", "franka"):  # ros2_control's driver needs a node to exist
        real = dataclasses.replace(cfg, driver=dataclasses.replace(cfg.driver, backend=backend))
        check_checkpoint(real, image_checkpoint)  # its cameras are other nodes' streams


def test_stack_refuses_a_policy_server_whose_cameras_are_not_published(tmp_path, capsys,
                                                                       image_checkpoint):
    """The remote backend's preflight makes the same camera check as a checkpoint's."""
    from policy_server.local_policy import LocalPolicy
    from policy_server.server.config import ServerConfig
    from policy_server.server.server import ServerThread

    path = _scene_only_yaml(tmp_path)
    text, n = re.subn(r"(\n {6}backend: )local", r"\1remote", path.read_text())
    assert n == 1
    policy = LocalPolicy.from_checkpoint(image_checkpoint, warmup=False)
    with ServerThread(policy, ServerConfig(port=0)) as srv:
        path.write_text(text.replace("url: ws://127.0.0.1:8000", f"url: {srv.url}"))
        rc = main(["stack", "--config", str(path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1, err
    assert f"policy server {srv.url} needs cameras scene 96x96, wrist 96x96" in err
    assert "not published: wrist" in err and "scene is 96x64" in err
