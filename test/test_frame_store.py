"""Frames stored once per render, the per-step frame index and age, and lazy reading in
training: what a training sample sees is the frame the stand-in had rendered at that step."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from hermite_vla_ros.config import load_config
from hermite_vla_ros.demos.rollout import run_expert_episode
from policy_server.data.augment import draw_shifts, random_shift
from policy_server.data.chunks import ChunkDataset, compute_stats
from policy_server.data.episodes import Episode, EpisodeFormatError, load_episode, save_episode
from policy_server.data.frame_store import FrameStore, build_frame_store
from policy_server.models.config import ModelConfig
from policy_server.training.trainer import Trainer
from robot_drivers.registry import create_driver
from test_models_fixtures import SPEC, synthetic_episodes, tiny_model

CFG = load_config("config/franka_sim.yaml")


class RenderLog:
    """Wraps a driver's ``read_cameras`` and keeps, per call, the sim time and the frames it
    returned (what the camera topics would carry at that step)."""

    def __init__(self, driver) -> None:
        self.calls: list[tuple[float, dict]] = []
        inner = driver.read_cameras

        def read():
            frames = inner()
            self.calls.append((driver.sim_time, {k: (f.stamp, f.rgb.copy())
                                                 for k, f in frames.items()}))
            return frames

        driver.read_cameras = read


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A 45-step expert rollout with 32x32 cameras, its render log and its saved episode."""
    mj = dataclasses.replace(CFG.driver.mujoco, camera_width=32, camera_height=32,
                             clock="lockstep")
    drv = create_driver(dataclasses.replace(CFG.driver, mujoco=mj), CFG.chunk.arms)
    drv.connect()
    try:
        log = RenderLog(drv)
        rec = run_expert_episode(drv, CFG.chunk, 21, cameras=True, max_steps=45)
    finally:
        drv.close()
    ep = Episode(rec.images, rec.state, rec.actions, rec.prompt, rec.dt, objects=rec.objects,
                 frame_index=rec.frame_index, frame_age=rec.frame_age)
    path = save_episode(tmp_path_factory.mktemp("demos"), ep)
    return rec, log, path


def test_each_step_keeps_the_index_and_age_of_the_frame_it_saw(rendered):
    rec, log, _ = rendered
    n = len(rec.actions)
    assert len(log.calls) == n
    for cam in ("scene", "wrist"):
        stamps = sorted({c[1][cam][0] for c in log.calls})
        assert len(rec.images[cam]) == len(stamps) < n  # each render stored once
        for i, (now, frames) in enumerate(log.calls):
            stamp, rgb = frames[cam]
            assert np.array_equal(rec.images[cam][rec.frame_index[cam][i]], rgb), (cam, i)
            assert rec.frame_age[cam][i] == pytest.approx(now - stamp, abs=1e-6), (cam, i)
        assert rec.frame_age[cam].max() > 0  # some steps see an older frame


def test_saved_frames_reach_training_samples_at_their_steps(rendered, tmp_path):
    rec, log, path = rendered
    ep = load_episode(path)
    assert {c: len(v) for c, v in ep.images.items()} == {c: len(v) for c, v in
                                                         rec.images.items()}
    for cam in ep.images:
        assert np.array_equal(ep.frame_index[cam], rec.frame_index[cam])
        assert np.array_equal(ep.frame_age[cam], rec.frame_age[cam])
    cfg = ModelConfig(image_size=(32, 32), text_encoder="hashed")
    store, light = build_frame_store(iter([ep]), cfg.cameras, cfg.image_size, tmp_path / "fs")
    assert light[0].images == {} and store.rows == {c: len(v) for c, v in ep.images.items()}
    stats = compute_stats(light, CFG.chunk, cfg)
    data = ChunkDataset(light, CFG.chunk, cfg, stats, store)
    batch = data.batch(np.arange(len(data)))
    for cam in cfg.cameras:
        seen = np.stack([frames[cam][1] for _, frames in log.calls])
        want = torch.from_numpy(seen).permute(0, 3, 1, 2).float() / 127.5 - 1.0
        assert torch.equal(batch["images"][cam], want), cam


def test_store_reads_from_disk_and_refuses_a_truncated_file(tmp_path):
    eps = synthetic_episodes(3, steps=9, size=16)
    store, light = build_frame_store((e for e in eps), ("scene",), (16, 16), tmp_path)
    assert store.cameras["scene"]._array is None  # frames are not held by the process
    assert store.nbytes() == 27 * 16 * 16 * 3
    rows = np.array([26, 0, 13, 13])
    want = np.concatenate([e.images["scene"] for e in eps])[rows]
    assert np.array_equal(store.read("scene", rows), want)
    assert [int(e.frame_index["scene"][0]) for e in light] == [0, 9, 18]
    with pytest.raises(IndexError, match=r"\[0, 27\)"):
        store.read("scene", np.array([27]))
    with open(tmp_path / "frames_scene.u8", "r+b") as f:
        f.truncate(100)
    with pytest.raises(EpisodeFormatError, match="bytes, the manifest says"):
        FrameStore.open(tmp_path)


def test_old_per_step_episodes_still_load(tmp_path):
    """Format 1 files (one frame per step, no frame_index): every step sees its own frame."""
    ep = synthetic_episodes(1, steps=6)[0]
    data = {"format_version": np.int64(1), "prompt": np.str_(ep.prompt),
            "dt": np.float64(ep.dt), "state": ep.state, "actions": ep.actions,
            "image.scene": ep.images["scene"]}
    np.savez_compressed(tmp_path / "episode_000000.npz", **data)
    old = load_episode(tmp_path / "episode_000000.npz")
    assert np.array_equal(old.frame_index["scene"], np.arange(6))
    assert np.array_equal(old.step_frames("scene"), ep.images["scene"])


def test_frame_index_must_point_at_stored_frames():
    ep = synthetic_episodes(1, steps=6)[0]
    with pytest.raises(EpisodeFormatError, match=r"frame_index\['scene'\] must be"):
        Episode({"scene": ep.images["scene"][:2]}, ep.state, ep.actions, ep.prompt, ep.dt,
                frame_index={"scene": np.arange(6)})
    with pytest.raises(EpisodeFormatError, match="must not decrease"):
        Episode(ep.images, ep.state, ep.actions, ep.prompt, ep.dt,
                frame_index={"scene": np.array([0, 1, 0, 1, 2, 3])})


def test_random_shift_moves_images_by_at_most_pad_pixels():
    img = torch.zeros(2, 1, 12, 12)
    img[:, :, 6, 6] = 1.0
    torch.manual_seed(0)
    offsets = draw_shifts(200, 1, 3)[:, 0]
    assert offsets.min() == 0 and offsets.max() == 6  # every shift in [-3, 3] is drawn
    out = random_shift(img.repeat(100, 1, 1, 1), 3, offsets)
    ys, xs = np.unravel_index(out.flatten(1).argmax(1).numpy(), (12, 12))
    assert np.array_equal(ys, 6 + 3 - offsets[:, 0]) and np.array_equal(xs, 6 + 3 - offsets[:, 1])
    assert torch.equal(random_shift(img, 0, offsets[:2]), img)


def test_training_batches_are_shifted_only_in_training(tmp_path):
    """Drives Trainer.run with validation: every image the model sees while validating is a
    row of the unshifted validation set, while training images are shifted."""
    eps = synthetic_episodes(4, steps=8)
    rng = np.random.default_rng(0)
    for e in eps:  # texture, so that a shift shows
        e.images["scene"] = rng.integers(0, 256, e.images["scene"].shape, dtype=np.uint8)
    train = dataclasses.replace(tiny_model("flow").train, steps=2, val_fraction=0.5,
                                val_every=1, random_shift_px=2)
    trainer = Trainer(SPEC, tiny_model("flow", train=train), eps, tmp_path, progress=False,
                      log=lambda _: None)
    seen: list[tuple[bool, torch.Tensor]] = []
    loss = trainer.model.loss

    def recording_loss(batch):
        seen.append((trainer.model.training, batch["images"]["scene"].clone()))
        return loss(batch)

    trainer.model.loss = recording_loss
    trainer.run()

    def rows_of(data):
        return {r.numpy().tobytes() for r in data.batch(np.arange(len(data)))["images"]["scene"]}

    plain_val, plain_train = rows_of(trainer.val_set), rows_of(trainer.train_set)
    val = [x for training, x in seen if not training]
    fit = [x for training, x in seen if training]
    assert len(val) >= 2 and len(fit) == 2
    assert all(r.numpy().tobytes() in plain_val for x in val for r in x)
    assert any(r.numpy().tobytes() not in plain_train for x in fit for r in x)
