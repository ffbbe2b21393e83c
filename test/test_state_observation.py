"""The ``state`` observation mode (privileged simulator state): the MuJoCo driver_node publishes
every scene object's pose as a stamped topic, policy_node assembles it into the observation's
``objects`` like any other part, and a state-mode checkpoint (real network, no cameras) answers
chunk requests through policy_node. Also the model side: observation spec, validation, the
state encoder's input width, checkpoints and training data with object poses."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import PoseStamped  # noqa: E402
from std_msgs.msg import Header, String  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from vla_contracts import topics as T  # noqa: E402
from hermite_vla_ros.config import load_config  # noqa: E402
from hermite_vla_ros.messages import from_stamp, msg_to_chunk, msg_to_pose, to_stamp  # noqa: E402
from hermite_vla_ros.nodes.driver_node import DriverNode  # noqa: E402
from hermite_vla_ros.nodes.policy_node import PolicyNode  # noqa: E402
from hermite_vla_ros.policy.observation import ObservationAssembler, StaleObservation  # noqa: E402
from policy_server.checkpoint import CheckpointError, create_untrained_checkpoint, load_checkpoint  # noqa: E402
from policy_server.data.chunks import ChunkDataset, compute_stats  # noqa: E402
from policy_server.data.episodes import Episode, EpisodeFormatError, load_episode, save_episode  # noqa: E402
from policy_server.data.objects import object_state  # noqa: E402
from policy_server.local_policy import LocalPolicy  # noqa: E402
from policy_server.models.inputs import ObservationError, check_observation, observation_spec  # noqa: E402
from robot_drivers.base import Pose  # noqa: E402
from ros_fixtures import wait_for  # noqa: E402

pytestmark = pytest.mark.timeout(240)
CFG = load_config("config/franka_sim.yaml")
STATE_MODEL = CFG.model.replace(observation="state", d_model=32, expert_layers=1, heads=2,
                                aux_hidden=32, text_encoder="hashed")


@pytest.fixture(scope="module")
def state_checkpoint(tmp_path_factory):
    return create_untrained_checkpoint(tmp_path_factory.mktemp("state_ckpt"), CFG.chunk,
                                       STATE_MODEL, seed=3, smooth_scale=0.2)


def _driver_cfg():
    mj = dataclasses.replace(CFG.driver.mujoco, cameras=("scene",), camera_width=32,
                             camera_height=32)
    drv = dataclasses.replace(CFG.driver, mujoco=mj, real_time_factor=0.0, lockstep_wait_s=0.02)
    return dataclasses.replace(CFG, driver=drv)


def test_state_mode_spec_and_validation():
    spec = observation_spec(CFG.chunk, STATE_MODEL)
    assert "images" not in spec and spec["objects"]["shape"] == [21]
    assert spec["objects"]["names"] == ["pot", "lid", "block"]
    obs = {"state": np.zeros(8, np.float32), "prompt": "x"}
    with pytest.raises(ObservationError, match=r"lacks \['objects'\].*state observation mode"):
        check_observation(obs, CFG.chunk, STATE_MODEL)
    with pytest.raises(ObservationError, match=r"objects'\] must be float32 of shape \(21,\)"):
        check_observation({**obs, "objects": np.zeros(14, np.float32)}, CFG.chunk, STATE_MODEL)
    check_observation({**obs, "objects": np.zeros(21, np.float32)}, CFG.chunk, STATE_MODEL)
    with pytest.raises(ValueError, match="model.observation = 'lidar': must be one of"):
        CFG.model.replace(observation="lidar")


def test_state_checkpoint_roundtrip_and_mismatch(state_checkpoint, tmp_path):
    ck = load_checkpoint(state_checkpoint)
    assert ck.model.observation == "state" and ck.stats.state.channels == 8 + 21
    pol = LocalPolicy.from_checkpoint(state_checkpoint)
    obs = pol.dummy_observation()
    assert "images" not in obs
    a = pol.infer(obs)["actions"]
    b = pol.infer({**obs, "objects": obs["objects"] + 0.3})["actions"]
    assert a.shape == (50, 7) and not np.allclose(a, b)  # the objects reach the network
    # a checkpoint whose config says images but whose stats are state-sized is refused
    import json
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in state_checkpoint.iterdir():
        (bad / f.name).write_bytes(f.read_bytes())
    cfg = json.loads((bad / "config.json").read_text())
    cfg["model"]["observation"] = "images"
    (bad / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError):
        load_checkpoint(bad)


def test_episodes_carry_objects_into_the_model_state(tmp_path):
    n = 60
    rng = np.random.default_rng(0)
    state = rng.normal(size=(n, 8)).astype(np.float32)
    objects = rng.normal(size=(n, 21)).astype(np.float32)
    ep = Episode({}, state, np.zeros((n, 7), np.float32), "p", 1 / 30, objects=objects)
    back = load_episode(save_episode(tmp_path, ep))
    np.testing.assert_array_equal(back.objects, objects)
    assert back.images == {} and back.chunks is None
    with pytest.raises(EpisodeFormatError, match="at least one camera in images or the objects"):
        Episode({}, state, np.zeros((n, 7), np.float32), "p", 1 / 30)
    stats = compute_stats([back], CFG.chunk, STATE_MODEL)
    ds = ChunkDataset([back], CFG.chunk, STATE_MODEL, stats)
    want = stats.state.normalize(np.concatenate([state, objects], 1).astype(np.float64))
    np.testing.assert_allclose(ds.state.numpy(), want, atol=1e-5)
    no_objects = Episode({"scene": np.zeros((n, 8, 8, 3), np.uint8)}, state,
                         np.zeros((n, 7), np.float32), "p", 1 / 30)
    with pytest.raises(EpisodeFormatError, match="state observation mode needs the objects"):
        ChunkDataset([no_objects], CFG.chunk, STATE_MODEL, stats)


def test_assembler_requires_fresh_object_poses():
    a = ObservationAssembler(("arm",), (), 0.5, "go", objects=("pot", "lid"))
    a.update_pose("arm", 1.0, Pose(np.zeros(3), np.array([0, 0, 0, 1.0])))
    a.update_gripper("arm", 1.0, 0.0)
    a.update_object("pot", 1.0, Pose(np.array([0.4, 0.1, 0.0]), np.array([0, 0, 0, -1.0])))
    with pytest.raises(StaleObservation, match="object lid pose: nothing received yet"):
        a.assemble(1.1)
    a.update_object("lid", 0.2, Pose(np.array([0.4, 0.1, 0.07]), np.array([0, 0, 0, 1.0])))
    with pytest.raises(StaleObservation, match=r"object lid pose: 0.900 s old"):
        a.assemble(1.1)
    a.update_object("lid", 1.0, Pose(np.array([0.4, 0.1, 0.07]), np.array([0, 0, 0, 1.0])))
    obs = a.assemble(1.1).observation
    assert "images" not in obs
    np.testing.assert_allclose(obs["objects"], [0.4, 0.1, 0, 0, 0, 0, 1, 0.4, 0.1, 0.07, 0, 0, 0, 1],
                               atol=1e-6)  # quaternion sign made w >= 0
    with pytest.raises(ValueError, match=r"unknown object 'block'; configured objects"):
        a.update_object("block", 1.0, Pose(np.zeros(3), np.array([0, 0, 0, 1.0])))


def test_driver_publishes_object_poses_and_policy_node_uses_them(ros, state_checkpoint):
    """driver_node (MuJoCo) -> /sim/objects/<name>/pose -> policy_node (state checkpoint) ->
    /action_chunk, all real nodes; the assembled objects are the simulator's poses."""
    cfg = _driver_cfg()
    driver = ros.make(DriverNode, cfg, before_stop="close")
    policy = ros.make(PolicyNode, cfg, params={"policy.checkpoint": str(state_checkpoint),
                                               "policy.max_obs_age_s": 5.0,
                                               "use_sim_time": True})
    io = ros.node("state_obs_probe")
    seen: dict[str, list[PoseStamped]] = {k: [] for k in ("pot", "lid", "block")}
    for k, lst in seen.items():
        io.create_subscription(PoseStamped, T.object_pose(k), lst.append, 10)
    chunks: list[JointTrajectory] = []
    io.create_subscription(JointTrajectory, T.ACTION_CHUNK, chunks.append, 10)
    instr = io.create_publisher(String, T.INSTRUCTION, 10)
    request = io.create_publisher(Header, T.CHUNK_REQUEST, 10)
    ros.spin()
    wait_for(lambda: all(seen.values()), what="a pose on every /sim/objects/<name>/pose")
    msg = seen["lid"][-1]
    assert msg.header.frame_id == "base"
    pose, _ = msg_to_pose(msg)
    with driver.core.lock:
        world = driver.driver.object_poses()
        base = driver.driver.base_position("arm")
    # the lid rests on the pot: the published pose is the simulator's, in the arm base frame
    np.testing.assert_allclose(pose.position, world["lid"].position - base, atol=2e-3)
    assert policy.assembler.objects == ("pot", "lid", "block")
    assert policy.assembler.cameras == ()
    wait_for(lambda: request.get_subscription_count() and instr.get_subscription_count(),
             what="policy_node's subscriptions")
    wait_for(lambda: (instr.publish(String(data="open the pot")), policy.assembler.instruction)[1],
             what="the instruction at policy_node")
    for _ in range(50):
        request.publish(Header(stamp=policy.get_clock().now().to_msg()))
        try:
            wait_for(lambda: chunks, timeout=2.0, what="a chunk")
            break
        except Exception:
            continue
    assert chunks, f"no chunk; stale observations: {policy.stale}"
    chunk, stamp = msg_to_chunk(chunks[0], CFG.chunk)
    assert chunk.shape == (50, 7) and np.all(np.isfinite(chunk))
    obs = policy.assembler.assemble(policy.get_clock().now().nanoseconds * 1e-9).observation
    want = object_state({k: msg_to_pose(v[-1])[0] for k, v in seen.items()}, ("pot", "lid", "block"))
    np.testing.assert_allclose(obs["objects"][:3], want[:3], atol=1e-3)  # the pot does not move
    assert stamp >= 0 and from_stamp(to_stamp(stamp)) == pytest.approx(stamp)
