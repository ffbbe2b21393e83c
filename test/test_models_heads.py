"""Heads and the Policy interface: CH exactness, DH quantisation, Reg == baseline, sampler."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from policy_server.checkpoint import create_untrained_checkpoint, load_checkpoint, param_shapes
from policy_server.data.chunks import compute_stats
from policy_server.hermite.quantize import dequantize, quantize
from policy_server.local_policy import LocalPolicy
from policy_server.models.inputs import ObservationError
from policy_server.models.losses import TrainingModel
from policy_server.models.nets import CHNet, DHNet, FlowNet, RegNet, build_net
from policy_server.policy import Policy
from test_models_fixtures import SPEC, one_torch_thread, synthetic_episodes, tiny_model  # noqa: F401


def _ctx(net, batch=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    images = {c: torch.rand(batch, 3, 16, 16, generator=g) * 2 - 1 for c in ("scene",)}
    return net.context(images, torch.randn(batch, 8, generator=g),
                       torch.randint(0, 64, (batch, 4), generator=g))


def _obs(i=0):
    ep = synthetic_episodes(1, steps=12)[0]
    return {"images": {"scene": ep.images["scene"][i]}, "state": ep.state[i],
            "prompt": ep.prompt}


def test_ch_output_is_exactly_basis_times_theta_plus_residual():
    torch.manual_seed(0)
    net = CHNet(SPEC, tiny_model("ch")).eval()
    with torch.no_grad():
        ctx = _ctx(net)
        a_t = torch.randn(3, SPEC.T, SPEC.D)
        theta, r, a0 = net.components(a_t, torch.full((3,), 0.4), ctx)
        H = net.basis.matrix("cpu", torch.float32)
        smooth = a0[..., list(SPEC.smooth_index)]
        assert torch.equal(smooth, H @ theta + r)
        assert theta.shape == (3, 8, 6) and r.shape == (3, SPEC.T, 6)


@pytest.mark.parametrize("basis", ["hermite", "bspline"])
def test_dh_quantise_dequantise_error_is_within_half_a_bin(basis):
    cfg = tiny_model("dh", basis=basis, bins=256)
    eps = synthetic_episodes(3, steps=12)
    stats = compute_stats(eps, SPEC, cfg)
    net = DHNet(SPEC, cfg)
    net.set_ranges(stats.theta_lo, stats.theta_hi)
    from policy_server.data.chunks import ChunkDataset

    a = ChunkDataset(eps, SPEC, cfg, stats).actions[..., list(SPEC.smooth_index)]
    theta = net.basis.encode_torch(a)
    q = quantize(theta, net.theta_lo, net.theta_hi, 256)
    back = dequantize(q, net.theta_lo, net.theta_hi, 256)
    half_bin = (net.theta_hi - net.theta_lo) / (2 * 255)
    assert q.min() >= 0 and q.max() <= 255
    assert torch.all((back - theta).abs() <= half_bin * (1 + 1e-4))


def test_dh_samples_are_decoded_quantised_coordinates():
    torch.manual_seed(1)
    net = DHNet(SPEC, tiny_model("dh", bins=16)).eval()
    with torch.no_grad():
        out = net.sample_actions(_ctx(net, 2))
    smooth = out[..., list(SPEC.smooth_index)].double().numpy()
    theta = net.basis.lstsq(smooth)  # recovers the coordinates (H has full column rank)
    lo, hi = net.theta_lo.double().numpy(), net.theta_hi.double().numpy()
    steps = (theta - lo) / (hi - lo) * 15
    assert np.allclose(steps, np.round(steps), atol=1e-3)


def test_reg_inference_network_has_exactly_the_baseline_parameters():
    reg_train = TrainingModel(SPEC, tiny_model("reg"))
    flow_train = TrainingModel(SPEC, tiny_model("flow"))
    assert isinstance(reg_train.net, FlowNet) and reg_train.aux is not None
    assert flow_train.aux is None
    assert param_shapes(reg_train.net) == param_shapes(flow_train.net)
    n_reg = sum(p.numel() for p in reg_train.net.parameters())
    assert n_reg == sum(p.numel() for p in flow_train.net.parameters())
    assert sum(p.numel() for p in reg_train.parameters()) > n_reg  # aux exists in training


def test_reg_and_flow_give_identical_chunks_with_the_same_weights(tmp_path):
    create_untrained_checkpoint(tmp_path / "flow", SPEC, tiny_model("flow"), seed=3)
    create_untrained_checkpoint(tmp_path / "reg", SPEC, tiny_model("reg"), seed=4)
    flow = LocalPolicy.from_checkpoint(tmp_path / "flow")
    reg = LocalPolicy.from_checkpoint(tmp_path / "reg")
    obs = _obs(2)
    assert not np.array_equal(flow.infer(obs)["actions"], reg.infer(obs)["actions"])
    reg.net.load_state_dict(flow.net.state_dict())
    flow.reset()
    reg.reset()
    for _ in range(2):
        assert np.array_equal(flow.infer(obs)["actions"], reg.infer(obs)["actions"])


@pytest.mark.parametrize("variant", ["flow", "reg", "ch", "dh"])
def test_policy_interface_metadata_and_deterministic_sampler(tmp_path, variant):
    create_untrained_checkpoint(tmp_path, SPEC, tiny_model(variant), seed=0)
    p = LocalPolicy.from_checkpoint(tmp_path, seed=7)
    assert isinstance(p, Policy)
    md = p.metadata
    assert md["variant"] == variant
    assert md["action_spec"] == {"T": 10, "D": 7, "channels": list(SPEC.joint_names),
                                 "dt": SPEC.dt, "variant": variant}
    assert md["observation_spec"] == {
        "images": {"scene": {"shape": [16, 16, 3], "dtype": "uint8"}},
        "state": {"shape": [8], "dtype": "float32"},
        "prompt": {"shape": [], "dtype": "str"}}
    obs = _obs(1)
    r1 = p.infer(obs)
    assert r1["actions"].dtype == np.float32 and r1["actions"].shape == (10, 7)
    assert r1["policy_timing"]["infer_ms"] > 0
    assert np.all((r1["actions"][:, 6] >= 0) & (r1["actions"][:, 6] <= 1))
    r2 = p.infer(obs)
    p.reset()
    assert np.array_equal(p.infer(obs)["actions"], r1["actions"])  # same seed, same chunk
    q = LocalPolicy.from_checkpoint(tmp_path, seed=7)
    assert np.array_equal(q.infer(obs)["actions"], r1["actions"])
    if variant != "dh":  # flow sampler: noise moves on; DH has no noise
        assert not np.array_equal(r2["actions"], r1["actions"])
        other = LocalPolicy.from_checkpoint(tmp_path, seed=8)
        assert not np.array_equal(other.infer(obs)["actions"], r1["actions"])


def test_infer_batch_matches_single_inference(tmp_path):
    create_untrained_checkpoint(tmp_path / "dh", SPEC, tiny_model("dh"), seed=0)
    create_untrained_checkpoint(tmp_path / "flow", SPEC, tiny_model("flow"), seed=0)
    dh = LocalPolicy.from_checkpoint(tmp_path / "dh")
    obs = [_obs(0), _obs(5), _obs(9)]
    batch = dh.infer_batch(obs)
    assert len(batch) == 3 and batch[0]["policy_timing"]["batch_size"] == 3
    for o, r in zip(obs, batch):
        assert np.allclose(dh.infer(o)["actions"], r["actions"], atol=1e-5)
    flow = LocalPolicy.from_checkpoint(tmp_path / "flow")
    one = flow.infer_batch([obs[1]])[0]["actions"]
    flow.reset()
    assert np.array_equal(flow.infer(obs[1])["actions"], one)
    assert flow.infer_batch([]) == []


def test_bad_observations_get_clear_errors(tmp_path):
    create_untrained_checkpoint(tmp_path, SPEC, tiny_model("flow", cameras=("scene", "wrist")))
    p = LocalPolicy.from_checkpoint(tmp_path, warmup=False)
    good = p.dummy_observation()
    p.infer(good)
    cases = [
        ({k: v for k, v in good.items() if k != "state"}, "lacks \\['state'\\]"),
        ({**good, "images": {"scene": good["images"]["scene"]}}, "lacks cameras \\['wrist'\\]"),
        ({**good, "images": {**good["images"], "wrist": np.zeros((8, 8, 3), np.float32)}},
         "must be uint8"),
        ({**good, "state": np.zeros(7, np.float32)}, "shape \\(8,\\)"),
        ({**good, "state": np.full(8, np.nan, np.float32)}, "NaN"),
        ({**good, "prompt": 3}, "must be a str"),
    ]
    for obs, msg in cases:
        with pytest.raises(ObservationError, match=msg):
            p.infer(obs)
    # other image sizes are resized, not rejected
    big = {**good, "images": {c: np.zeros((40, 30, 3), np.uint8) for c in ("scene", "wrist")}}
    assert p.infer(big)["actions"].shape == (10, 7)


def test_device_selection_is_validated(tmp_path):
    create_untrained_checkpoint(tmp_path, SPEC, tiny_model("dh"))
    with pytest.raises(ValueError, match="use one of \\['cpu', 'cuda'\\]"):
        LocalPolicy.from_checkpoint(tmp_path, device="tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA device"):
            LocalPolicy.from_checkpoint(tmp_path, device="cuda")


def test_build_net_classes():
    assert type(build_net(SPEC, tiny_model("flow"))) is FlowNet
    assert type(build_net(SPEC, tiny_model("reg"))) is RegNet  # FlowNet's network, Reg's loss
    assert issubclass(RegNet, FlowNet) and RegNet.velocity is FlowNet.velocity
    assert type(build_net(SPEC, tiny_model("ch"))) is CHNet
    assert type(build_net(SPEC, tiny_model("dh"))) is DHNet
    assert load_checkpoint  # imported API used by other tests
