"""Fidelity to the paper: DH gripper classification, CH supervision ablation, T=10 config.

- DH's gripper is a binary classifier: logits trained with binary cross-entropy on the
  open/closed state (physical target > 0.5 is closed), the class at inference.
- CH's supervision is a model option: the trajectory loss, or theta-space targets from the
  Hermite operator's finite-difference encoder or its least-squares fit, each with or without
  the per-step residual r.
- ``config/franka_sim_t10.yaml``: the paper's simulation geometry T=10, W=5 for the K sweep.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from hermite_vla_ros.config import load_config
from policy_server.bases import make_basis
from policy_server.checkpoint import create_untrained_checkpoint, load_checkpoint
from policy_server.data.chunks import ChunkDataset, compute_stats
from policy_server.hermite import hermite_operator, knot_grid
from policy_server.local_policy import LocalPolicy
from policy_server.models.config import ModelConfig, TrainConfig
from policy_server.models.heads import ch, dh
from policy_server.models.losses import TrainingModel
from policy_server.models.nets import CHNet, DHNet
from policy_server.training.trainer import Trainer
from vla_contracts.chunk_spec import ChunkSpec
from test_models_fixtures import SPEC, one_torch_thread, synthetic_episodes, tiny_model  # noqa: F401


def _batch(cfg: ModelConfig, n: int = 8, spec: ChunkSpec = SPEC) -> dict:
    eps = synthetic_episodes(2, steps=12)
    stats = compute_stats(eps, spec, cfg)
    return ChunkDataset(eps, spec, cfg, stats).batch(np.arange(n))


def _normalised_gripper(physical: list[float]) -> torch.Tensor:
    """Gripper targets in the model's units (fixed range [0, 1] -> [-1, 1])."""
    return torch.tensor(physical, dtype=torch.float64).view(1, -1, 1) * 2 - 1


# ---------------------------------------------------------------- DH gripper: classification


def test_dh_gripper_loss_is_binary_cross_entropy_of_the_binarised_state():
    a_g = _normalised_gripper([0.0, 0.3, 0.7, 1.0])  # open, open, closed, closed
    y = torch.tensor([0.0, 0.0, 1.0, 1.0], dtype=torch.float64).view(1, -1, 1)
    z = torch.tensor([-2.0, 0.5, 1.5, -6.0], dtype=torch.float64).view(1, -1, 1)
    z.requires_grad_(True)
    loss = dh.dh_gripper_loss(z, a_g)
    expected = (F.softplus(z) - y * z).mean()  # -y log s(z) - (1 - y) log(1 - s(z))
    assert torch.allclose(loss, expected, atol=1e-12)
    loss.backward()
    grad = z.grad.flatten()
    assert torch.allclose(grad, (torch.sigmoid(z) - y).detach().flatten() / 4, atol=1e-12)
    # the gradient pushes a closed step's logit up and an open step's logit down
    assert grad[2] < 0 and grad[3] < 0 and grad[0] > 0 and grad[1] > 0
    # a partly closed target (0.7) is the closed class: same loss as a fully closed one
    same = dh.dh_gripper_loss(z.detach(), _normalised_gripper([0.0, 0.3, 1.0, 1.0]))
    assert torch.allclose(loss.detach(), same, atol=1e-12)


def test_dh_gripper_loss_punishes_a_confident_wrong_logit_more_than_mse():
    closed = _normalised_gripper([1.0])
    wrong = torch.tensor([[[-6.0]]], dtype=torch.float64, requires_grad=True)
    ce = dh.dh_gripper_loss(wrong, closed)
    mse = (torch.sigmoid(wrong) - 1.0) ** 2  # regression on the probability, at most 1
    assert float(ce.detach()) > 5.9 and float(mse.detach()) < 1.0
    ce.backward()
    # the gradient stays near -1 instead of vanishing with the sigmoid's slope
    assert float(wrong.grad) < -0.99
    mse_grad = torch.autograd.grad(mse.sum(), wrong)[0]
    assert abs(float(mse_grad)) < 0.01


def test_dh_gripper_loss_refuses_mismatched_shapes():
    with pytest.raises(ValueError, match="logits.*shape"):
        dh.dh_gripper_loss(torch.zeros(2, 10, 1), torch.zeros(2, 9, 1))


def test_dh_training_loss_uses_the_gripper_logits_with_cross_entropy():
    torch.manual_seed(0)
    cfg = tiny_model("dh")
    model = TrainingModel(SPEC, cfg)
    batch = _batch(cfg)
    _, terms = model.loss(batch)
    net = model.net
    with torch.no_grad():
        ctx = net.context(batch["images"], batch["state"], batch["tokens"])
        logits = net.gripper_logits(ctx)
        a_g = batch["actions"].index_select(-1, net.grip_idx)
        ce = F.binary_cross_entropy_with_logits(logits, (a_g > 0).to(logits.dtype))
    assert logits.shape == (8, SPEC.T, 1)
    assert terms["grip"] == pytest.approx(float(ce), rel=1e-6)
    assert terms["total"] == pytest.approx(terms["ce"] + terms["grip"], rel=1e-6)


def test_dh_inference_gives_binary_gripper_values(tmp_path):
    torch.manual_seed(3)
    net = DHNet(SPEC, tiny_model("dh", bins=16)).eval()
    with torch.no_grad():
        # bias the head so both classes occur across the chunk's steps
        net.gripper_head[2].bias.copy_(torch.linspace(-3, 3, SPEC.T))
        ctx = net.context({"scene": torch.rand(2, 3, 16, 16) * 2 - 1}, torch.randn(2, 8),
                          torch.randint(0, 64, (2, 4)))
        out = net.sample_actions(ctx)[..., list(SPEC.gripper_index)]
        logits = net.gripper_logits(ctx)
    assert set(out.unique().tolist()) == {-1.0, 1.0}
    assert torch.equal(out > 0, logits > 0)  # the class: probability thresholded at 0.5
    path = create_untrained_checkpoint(tmp_path / "dh", SPEC, tiny_model("dh", bins=16))
    policy = LocalPolicy.from_checkpoint(path, warmup=False)
    grip = policy.infer(policy.dummy_observation())["actions"][:, list(SPEC.gripper_index)]
    assert set(np.unique(grip).tolist()) <= {0.0, 1.0}


# ------------------------------------------------------------ CH supervision ablation option


def test_ch_supervision_options_are_validated_and_default_to_the_paper():
    cfg = ModelConfig()
    assert (cfg.ch_supervision, cfg.ch_residual) == ("trajectory", True)
    with pytest.raises(ValueError, match="ch_supervision.*'trajectory', 'theta_fd', 'theta_lsq'"):
        ModelConfig(variant="ch", ch_supervision="theta")
    with pytest.raises(ValueError, match="theta_fd.*hermite"):
        ModelConfig(variant="ch", basis="bspline", ch_supervision="theta_fd")
    with pytest.raises(ValueError, match="ch_residual.*bool"):
        ModelConfig(variant="ch", ch_residual="no")
    ModelConfig(variant="ch", basis="bspline", ch_supervision="theta_lsq")
    d = ModelConfig(variant="ch", ch_supervision="theta_lsq", ch_residual=False).to_dict()
    assert ModelConfig.from_dict(d).ch_supervision == "theta_lsq"


def test_old_ch_checkpoint_config_without_the_options_still_loads(tmp_path):
    path = create_untrained_checkpoint(tmp_path / "ch", SPEC, tiny_model("ch"))
    cfg_file = path / "config.json"
    cfg = json.loads(cfg_file.read_text())
    for key in ("ch_supervision", "ch_residual"):
        cfg["model"].pop(key, None)
    cfg_file.write_text(json.dumps(cfg))
    ck = load_checkpoint(path)
    assert ck.model.ch_supervision == "trajectory" and ck.model.ch_residual
    assert ck.net.residual_head is not None


def _smooth_chunks(n: int = 4, T: int = SPEC.T) -> torch.Tensor:
    t = torch.arange(T, dtype=torch.float64)
    rows = [torch.stack([torch.sin(t / (3 + c) + k) * (0.5 + 0.1 * c) for c in range(6)], -1)
            for k in range(n)]
    return torch.stack(rows)


def test_theta_targets_come_from_the_hermite_operator():
    basis = make_basis("hermite", SPEC.T, SPEC.K)
    op = hermite_operator(SPEC.T, SPEC.K)
    a = _smooth_chunks()
    fd = ch.ch_theta_target(basis, a, "theta_fd")
    lsq = ch.ch_theta_target(basis, a, "theta_lsq")
    assert np.allclose(fd.numpy(), op.encode(a.numpy()), atol=1e-12)
    assert np.allclose(lsq.numpy(), op.lstsq(a.numpy()), atol=1e-9)
    # a chunk in the span of H is reproduced exactly by its least-squares coordinates
    theta0 = torch.randn(4, basis.n_coef, 6, dtype=torch.float64)
    in_span = torch.tensor(op.H) @ theta0
    assert torch.allclose(ch.ch_theta_target(basis, in_span, "theta_lsq"), theta0, atol=1e-9)
    # an affine chunk is reproduced exactly by the finite-difference coordinates
    affine = 0.3 + 0.05 * torch.arange(SPEC.T, dtype=torch.float64).view(1, -1, 1).repeat(1, 1, 6)
    H = torch.tensor(op.H)
    assert torch.allclose(H @ ch.ch_theta_target(basis, affine, "theta_fd"), affine, atol=1e-12)
    # FD coordinates hit the chunk at every knot; LS minimises the trajectory error
    knots = list(knot_grid(SPEC.T, SPEC.K).knots)
    assert torch.allclose((H @ fd)[:, knots], a[:, knots], atol=1e-12)
    err_fd, err_lsq = ((H @ fd - a) ** 2).mean(), ((H @ lsq - a) ** 2).mean()
    assert err_lsq < err_fd
    theta = lsq.clone().requires_grad_(True)
    ((H @ theta - a) ** 2).mean().backward()  # the trajectory loss is stationary there
    assert float(theta.grad.abs().max()) < 1e-9


def test_theta_lsq_target_for_a_non_hermite_basis_is_its_least_squares_fit():
    basis = make_basis("bspline", SPEC.T, SPEC.K)
    a = _smooth_chunks()
    target = ch.ch_theta_target(basis, a, "theta_lsq")
    assert np.allclose(target.numpy(), basis.lstsq(a.numpy()), atol=1e-9)


def test_theta_lsq_refuses_a_rank_deficient_operator():
    spec = ChunkSpec(T=10, W=5, K=3, rate_hz=10.0)  # segments hold 3, 3, 4 steps
    with pytest.raises(ValueError, match="rank deficient.*theta_fd|theta_fd.*rank deficient"):
        TrainingModel(spec, tiny_model("ch", ch_supervision="theta_lsq"))
    TrainingModel(spec, tiny_model("ch", ch_supervision="theta_fd"))  # FD needs no rank


@pytest.mark.parametrize("supervision", ["trajectory", "theta_fd", "theta_lsq"])
@pytest.mark.parametrize("residual", [True, False])
def test_every_ch_supervision_gives_a_finite_loss_of_its_documented_terms(supervision, residual):
    torch.manual_seed(0)
    cfg = tiny_model("ch", ch_supervision=supervision, ch_residual=residual)
    model = TrainingModel(SPEC, cfg)
    batch = _batch(cfg)
    torch.manual_seed(5)
    total, terms = model.loss(batch)
    assert torch.isfinite(total) and all(np.isfinite(v) for v in terms.values())
    net = model.net
    a = batch["actions"]
    a_c, a_g = a.index_select(-1, net.smooth_idx), a.index_select(-1, net.grip_idx)
    torch.manual_seed(5)  # the same flow time and noise as the loss drew
    with torch.no_grad():
        ctx = net.context(batch["images"], batch["state"], batch["tokens"])
        _, t, a_t = model._flow_inputs(a)
        theta, r, a0 = net.components(a_t, t, ctx)
    x0 = float(F.mse_loss(a0.index_select(-1, net.smooth_idx), a_c))
    grip = float(F.mse_loss(a0.index_select(-1, net.grip_idx), a_g))
    assert terms["x0"] == pytest.approx(x0, rel=1e-5)
    assert terms["grip"] == pytest.approx(grip, rel=1e-5)
    if supervision == "trajectory":
        assert set(terms) == {"x0", "grip", "total"}
        assert terms["total"] == pytest.approx(x0 + grip, rel=1e-5)
        return
    target = ch.ch_theta_target(net.basis, a_c, supervision)
    th = float(F.mse_loss(theta, target))
    assert terms["theta"] == pytest.approx(th, rel=1e-5)
    expected = th + grip
    if residual:
        B = net.basis_matrix(a_c)
        res = float(F.mse_loss(r, a_c - B @ target))
        assert terms["residual"] == pytest.approx(res, rel=1e-5)
        expected += res
    else:
        assert "residual" not in terms
    assert terms["total"] == pytest.approx(expected, rel=1e-5)  # x0 is monitored only


def test_ch_without_residual_drops_its_head_and_outputs_the_scaffold_exactly():
    with_r = CHNet(SPEC, tiny_model("ch"))
    without = CHNet(SPEC, tiny_model("ch", ch_residual=False))
    n_with = sum(p.numel() for p in with_r.parameters())
    n_without = sum(p.numel() for p in without.parameters())
    d, D_c = 32, SPEC.D_c
    assert n_with - n_without == d * D_c + D_c  # the residual head Linear(d_model, D_c)
    assert without.residual_head is None
    torch.manual_seed(0)
    without.eval()
    with torch.no_grad():
        ctx = without.context({"scene": torch.rand(3, 3, 16, 16) * 2 - 1}, torch.randn(3, 8),
                              torch.randint(0, 64, (3, 4)))
        theta, r, a0 = without.components(torch.randn(3, SPEC.T, SPEC.D), torch.full((3,), 0.5),
                                          ctx)
    H = without.basis_matrix(theta)
    assert torch.equal(r, torch.zeros_like(r))
    assert torch.equal(a0[..., list(SPEC.smooth_index)], H @ theta)


@pytest.mark.parametrize("supervision", ["theta_fd", "theta_lsq"])
def test_theta_supervised_ch_trains(supervision):
    torch.manual_seed(0)
    cfg = tiny_model("ch", ch_supervision=supervision, ch_residual=False)
    model = TrainingModel(SPEC, cfg)
    batch = _batch(cfg, n=12)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    history = []
    for _ in range(25):
        torch.manual_seed(7)  # the same flow time and noise every step: a fixed objective
        total, terms = model.loss(batch)
        opt.zero_grad()
        total.backward()
        opt.step()
        history.append(terms)
    assert history[-1]["theta"] < 0.9 * history[0]["theta"], [h["theta"] for h in history]
    assert history[-1]["x0"] < history[0]["x0"]


# ------------------------------------------------------------------ T = 10, W = 5 config


def test_t10_config_is_franka_sim_with_the_papers_chunk_geometry():
    t10, base = load_config("franka_sim_t10"), load_config("franka_sim")
    c = t10.chunk
    assert (c.T, c.W, c.K, c.rate_hz) == (10, 5, 2, base.chunk.rate_hz)
    grid = knot_grid(c.T, c.K)
    assert c.W - 1 in grid.knots  # knot-aligned seams (docs/method.md section 5)
    assert grid.identifiable
    assert t10.model == base.model and t10.driver == base.driver
    for f in dataclasses.fields(t10.executor):
        assert getattr(t10.executor, f.name) == getattr(base.executor, f.name), f.name


def test_t10_config_builds_a_model_that_trains_one_step(tmp_path):
    cfg = load_config("franka_sim_t10")
    spec = cfg.chunk
    model = cfg.model.replace(train=TrainConfig(steps=1, batch_size=4, warmup_steps=0,
                                                val_fraction=0.0, val_every=0, ckpt_every=0,
                                                log_every=1, num_threads=1))
    eps = [dataclasses.replace(ep, dt=spec.dt)
           for ep in synthetic_episodes(2, steps=14, size=96, cameras=("scene", "wrist"))]
    res = Trainer(spec, model, eps, tmp_path, progress=False).run()
    totals = [h["train_total"] for h in res.history if "train_total" in h]
    assert totals and np.isfinite(totals[0])
    policy = LocalPolicy.from_checkpoint(res.final, warmup=False)
    assert policy.infer(policy.dummy_observation())["actions"].shape == (10, 7)
