"""Checkpoints: bit-for-bit round trip, clear errors for corrupt / mismatched files."""
from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from policy_server.checkpoint import (
    CheckpointError,
    create_untrained_checkpoint,
    export_inference,
    load_checkpoint,
    read_train_state,
    save_checkpoint,
)
from policy_server.data.chunks import compute_stats
from policy_server.local_policy import LocalPolicy
from policy_server.models.nets import build_net
from policy_server.training.trainer import Trainer
from test_models_fixtures import SPEC, one_torch_thread, synthetic_episodes, tiny_model  # noqa: F401


@pytest.mark.parametrize("variant,basis", [("flow", "hermite"), ("reg", "bspline"),
                                           ("ch", "bernstein"), ("dh", "hermite"),
                                           ("dh", "poly")])
def test_save_load_round_trips_bit_for_bit(tmp_path, variant, basis):
    cfg = tiny_model(variant, basis=basis)
    torch.manual_seed(5)
    net = build_net(SPEC, cfg)
    stats = compute_stats(synthetic_episodes(2, steps=12), SPEC, cfg)
    save_checkpoint(tmp_path, net, SPEC, cfg, stats, step=42)
    ck = load_checkpoint(tmp_path)
    assert ck.step == 42 and ck.spec == SPEC and ck.model == cfg
    a, b = net.state_dict(), ck.net.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), k
    for k, v in stats.to_arrays().items():
        assert np.array_equal(ck.stats.to_arrays()[k], v), k
    if variant == "dh":  # the quantisation range reaches the network exactly
        assert np.array_equal(ck.net.theta_lo.numpy(), stats.theta_lo.astype(np.float32))
    # saving the loaded one again gives identical bytes
    save_checkpoint(tmp_path / "again", ck.net, ck.spec, ck.model, ck.stats, step=42)
    for name in ("model.safetensors", "stats.safetensors", "config.json"):
        assert (tmp_path / name).read_bytes() == (tmp_path / "again" / name).read_bytes()


def test_corrupt_and_mismatched_checkpoints_give_clear_errors(tmp_path):
    good = create_untrained_checkpoint(tmp_path / "good", SPEC, tiny_model("flow"))

    def copy(name):
        dst = tmp_path / name
        shutil.copytree(good, dst)
        return dst

    with pytest.raises(CheckpointError, match="not a directory"):
        load_checkpoint(tmp_path / "missing")
    c = copy("nomodel")
    (c / "model.safetensors").unlink()
    with pytest.raises(CheckpointError, match="lacks model.safetensors"):
        load_checkpoint(c)
    c = copy("corrupt")
    data = (c / "model.safetensors").read_bytes()
    (c / "model.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt safetensors"):
        load_checkpoint(c)
    c = copy("garbage_json")
    (c / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_checkpoint(c)
    c = copy("version")
    cfg = json.loads((c / "config.json").read_text())
    cfg["format_version"] = 99
    (c / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="format_version 99 is not supported.*reads "
                                              "format_version 1"):
        load_checkpoint(c)
    c = copy("shapes")
    cfg = json.loads((c / "config.json").read_text())
    cfg["model"]["d_model"] = 64
    (c / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="parameters do not match.*file \\[.*32.*\\] vs "
                                              "model \\[.*64.*\\]"):
        load_checkpoint(c)
    c = copy("variant")
    cfg = json.loads((c / "config.json").read_text())
    cfg["model"]["variant"] = "dh"
    (c / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="missing .*unexpected"):
        load_checkpoint(c)
    c = copy("badvalue")
    cfg = json.loads((c / "config.json").read_text())
    cfg["model"]["variant"] = "diffusion"
    (c / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="invalid config.*'flow', 'reg', 'ch', 'dh'"):
        load_checkpoint(c)
    c = copy("stats")
    shutil.copyfile(create_untrained_checkpoint(
        tmp_path / "bimanual", type(SPEC)(T=10, W=5, K=2, rate_hz=10.0, arms=("left", "right")),
        tiny_model("flow")) / "stats.safetensors", c / "stats.safetensors")
    with pytest.raises(CheckpointError, match="stats have 14 action"):
        load_checkpoint(c)


def test_reg_training_checkpoint_keeps_aux_outside_the_inference_weights(tmp_path):
    cfg = tiny_model("reg", train=tiny_model().train.__class__(
        steps=3, batch_size=4, warmup_steps=1, val_fraction=0.0, val_every=0, ckpt_every=0))
    res = Trainer(SPEC, cfg, synthetic_episodes(1, steps=12), tmp_path, progress=False).run()
    weights = load_file(str(res.last_checkpoint / "model.safetensors"))
    assert not any(k.startswith("aux") for k in weights)
    tensors, meta = read_train_state(res.last_checkpoint)
    assert any(k.startswith("aux.") for k in tensors) and meta["step"] == 3
    assert not (res.final / "train_state.safetensors").exists()
    with pytest.raises(CheckpointError, match="inference export and cannot be resumed"):
        read_train_state(res.final)
    flow = build_net(SPEC, tiny_model("flow"))
    assert {k: v.shape for k, v in weights.items()} == {k: v.shape for k, v in
                                                        flow.state_dict().items()}
    out = export_inference(res.last_checkpoint, tmp_path / "exported")
    assert LocalPolicy.from_checkpoint(out).metadata["variant"] == "reg"


@pytest.mark.parametrize("where", ["weights", "stats"])
def test_non_finite_values_are_named_as_such(tmp_path, where):
    """NaN or inf in a checkpoint are reported as that, naming the file and the tensor (not
    as a later failure of whatever the NaNs reach first)."""
    from safetensors.numpy import load_file as load_np, save_file as save_np
    from safetensors.torch import save_file

    path = create_untrained_checkpoint(tmp_path / "ck", SPEC, tiny_model("reg"), seed=1)
    if where == "weights":
        weights = load_file(path / "model.safetensors")
        name = sorted(weights)[2]
        weights[name].view(-1)[0] = float("nan")
        weights[sorted(weights)[4]].view(-1)[1] = float("inf")
        save_file(weights, path / "model.safetensors")
        match = (rf"model\.safetensors: weight '{re.escape(name)}' holds 1 NaN .* "
                 r"\(and 1 more weights\)")
    else:
        arrays = load_np(path / "stats.safetensors")
        name = sorted(arrays)[0]
        arrays[name].reshape(-1)[0] = np.inf
        save_np(arrays, path / "stats.safetensors")
        match = rf"stats\.safetensors: statistics array '{re.escape(name)}' holds 1 NaN or infinite"
    with pytest.raises(CheckpointError, match=match):
        load_checkpoint(path)
