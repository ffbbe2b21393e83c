"""Episode format, delta actions, chunk cutting with end padding, training statistics."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from policy_server.bases import make_basis
from vla_contracts.deltas import deltas_from_targets, integrate_deltas
from policy_server.data.chunks import ChunkDataset, check_episodes, compute_stats, cut_chunk
from policy_server.data.episodes import (
    Episode,
    EpisodeFormatError,
    load_episode,
    load_episodes,
    save_episode,
)
from test_models_fixtures import SPEC, one_torch_thread, synthetic_episodes, tiny_model  # noqa: F401


def test_episode_round_trips_through_npz(tmp_path):
    ep = synthetic_episodes(1, steps=7, cameras=("scene", "wrist"))[0]
    ep.meta = {"task": "reach", "success": True}
    p0 = save_episode(tmp_path, ep)
    p1 = save_episode(tmp_path, ep)
    assert (p0.name, p1.name) == ("episode_000000.npz", "episode_000001.npz")
    back = load_episodes(tmp_path)
    assert len(back) == 2
    b = back[0]
    assert b.prompt == ep.prompt and b.dt == ep.dt and b.meta == ep.meta
    assert np.array_equal(b.actions, ep.actions) and np.array_equal(b.state, ep.state)
    for cam in ("scene", "wrist"):
        assert np.array_equal(b.images[cam], ep.images[cam])


def test_episode_validation_names_the_problem(tmp_path):
    good = synthetic_episodes(1, steps=5)[0]
    with pytest.raises(EpisodeFormatError, match=r"actions must be \(N=5, D=7\)"):
        Episode(good.images, good.state, good.actions[:, :6], "x", 0.1)
    with pytest.raises(EpisodeFormatError, match="uint8"):
        Episode({"scene": good.images["scene"].astype(np.float32)}, good.state, good.actions,
                "x", 0.1)
    with pytest.raises(EpisodeFormatError, match="dt must be a positive number"):
        Episode(good.images, good.state, good.actions, "x", 0.0)
    with pytest.raises(EpisodeFormatError, match="does not exist"):
        load_episodes(tmp_path / "nope")
    with pytest.raises(EpisodeFormatError, match="holds no episode"):
        load_episodes(tmp_path)
    bad = tmp_path / "episode_000000.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(EpisodeFormatError, match="not a readable episode"):
        load_episode(bad)
    p = save_episode(tmp_path, good, index=3)
    with np.load(p) as z:
        data = dict(z)
    data["format_version"] = np.int64(99)
    np.savez_compressed(p, **data)
    with pytest.raises(EpisodeFormatError, match="format_version 99"):
        load_episode(p)


def test_deltas_follow_the_chunk_conventions_and_integrate_back():
    rng = np.random.default_rng(0)
    n = 30
    pos = np.cumsum(rng.normal(0, 0.01, (n, 3)), 0)
    quat = (Rotation.from_rotvec(rng.normal(0, 0.05, (n, 3))) * Rotation.from_euler(
        "xyz", [3.0, 0.1, -0.4])).as_quat()
    grip = (np.arange(n) > 10).astype(float)
    a = deltas_from_targets(pos, quat, grip)
    assert a.shape == (n, 7) and np.all(a[-1, :6] == 0) and np.array_equal(a[:, 6], grip)
    # left-multiplied rotation delta: R_{i+1} = R_delta * R_i
    r = Rotation.from_euler("xyz", a[3, 3:6].astype(np.float64)) * Rotation.from_quat(quat[3])
    assert np.allclose(np.abs(np.dot(r.as_quat(), quat[4])), 1.0, atol=1e-6)
    p2, q2 = integrate_deltas(pos[0], quat[0], a[:-1])
    assert np.allclose(p2, pos, atol=1e-6)
    assert np.allclose(np.abs(np.sum(q2 * quat, 1)), 1.0, atol=1e-6)


def test_chunks_are_padded_at_the_end_with_zero_deltas_and_held_gripper():
    ep = synthetic_episodes(1, steps=12)[0]
    first = cut_chunk(ep.actions, 0, 10, SPEC.gripper_index)
    assert np.array_equal(first, ep.actions[:10])  # no padded prefix at the start
    tail = cut_chunk(ep.actions, 8, 10, SPEC.gripper_index)
    assert np.array_equal(tail[:4], ep.actions[8:])
    assert np.all(tail[4:, :6] == 0.0)
    assert np.all(tail[4:, 6] == ep.actions[-1, 6]) and ep.actions[-1, 6] == 1.0
    with pytest.raises(ValueError, match="outside the episode"):
        cut_chunk(ep.actions, 12, 10, SPEC.gripper_index)


def test_dataset_has_one_sample_per_step_and_normalised_tensors():
    eps = synthetic_episodes(2, steps=12)
    cfg = tiny_model("dh")
    stats = compute_stats(eps, SPEC, cfg)
    ds = ChunkDataset(eps, SPEC, cfg, stats)
    assert len(ds) == 24
    b = ds.batch([0, 13])
    assert b["images"]["scene"].shape == (2, 3, 16, 16)
    assert float(b["images"]["scene"].min()) >= -1.0 and float(b["images"]["scene"].max()) <= 1.0
    raw = stats.action.denormalize(b["actions"].double().numpy())
    assert np.allclose(raw[1], cut_chunk(eps[1].actions, 1, 10, SPEC.gripper_index), atol=1e-6)
    # DH ranges cover every training chunk's basis coordinates
    normed = stats.action.normalize(np.stack([cut_chunk(e.actions, i, 10, SPEC.gripper_index)
                                              for e in eps for i in range(12)]).astype(float))
    theta = make_basis("hermite", 10, 2).encode(normed[..., list(SPEC.smooth_index)])
    assert np.all(theta >= stats.theta_lo) and np.all(theta <= stats.theta_hi)
    assert stats.action.lo[6] == 0.0 and stats.action.hi[6] == 1.0


def test_episodes_that_do_not_fit_the_config_are_rejected():
    eps = synthetic_episodes(1, steps=6)
    with pytest.raises(EpisodeFormatError, match=r"lacks cameras \['wrist'\]"):
        check_episodes(eps, SPEC, tiny_model(cameras=("scene", "wrist")))
    slow = Episode(eps[0].images, eps[0].state, eps[0].actions, "x", 0.5)
    with pytest.raises(EpisodeFormatError, match="record \\(or resample\\)"):
        check_episodes([slow], SPEC, tiny_model())
