"""``hermite-vla export-lerobot``: bags (one recorded by the real ``hermite-vla stack``) and demo
episodes -> LeRobot v3.0 (and v2.1) -> read back, and trained on.

State, actions, object poses and expert chunks come back bit for bit (float32); images within
the codec's tolerance: with the defaults (h264, yuv420p, crf 18) on the bag's flat frames mean
|error| < 3/255 and max <= 8/255; with ``--crf 0 --pix-fmt yuv444p`` on textured frames mean <
1/255 and max <= 3/255 (what remains is the RGB <-> YUV rounding). The layout is checked
against LeRobot's own definitions (src/lerobot/datasets/utils.py, io_utils.py,
dataset_writer.py, dataset_metadata.py, compute_stats.py of huggingface/lerobot), written out
literally here so the check does not depend on this project's constants.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from hermite_vla_ros.cli.main import main
from policy_server.data.bags import episodes_from_bag
from policy_server.data.episodes import Episode, save_episode
from policy_server.data.lerobot import load_lerobot
from test_dataset_bags import write_stack_bag
from test_training_cli import _config
from tiny_model import tiny_params_yaml

LEROBOT_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
LEROBOT_VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
LEROBOT_DEFAULT_FEATURES = {"timestamp": "float32", "frame_index": "int64",
                            "episode_index": "int64", "index": "int64", "task_index": "int64"}
LEROBOT_STATS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
CAM = "observation.images.scene"


@pytest.fixture
def bag_export(tmp_path, capsys):
    bag = write_stack_bag(tmp_path / "bag")
    out = tmp_path / "lerobot"
    rc = main(["export-lerobot", str(bag), "--out", str(out), "--config",
               str(_config(tmp_path)), "--json", "--robot-type", "franka"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    return bag, out, json.loads(captured.out)  # stdout is the JSON object only


def test_bag_round_trip_is_bit_exact_on_state_and_actions(bag_export):
    bag, out, summary = bag_export
    assert summary == {"out": str(out), "codebase_version": "v3.0", "episodes": 2,
                       "frames": 37, "tasks": 2, "fps": 10, "cameras": [CAM]}
    ref = episodes_from_bag(bag, ["arm"], ["scene"], 0.1)
    back = load_lerobot(out)
    assert [e.length for e in back] == [21, 16]
    for a, b in zip(ref, back, strict=True):
        assert b.state.dtype == np.float32 and np.array_equal(a.state, b.state)
        assert np.array_equal(a.actions, b.actions)
        assert b.prompt == a.prompt and b.dt == pytest.approx(a.dt, rel=1e-12)
        assert b.meta["start_ns"] == a.meta["start_ns"] and b.meta["lerobot"]["root"] == str(out)
        err = np.abs(a.images["scene"].astype(int) - b.images["scene"].astype(int))
        assert err.mean() < 3 and err.max() <= 8, (err.mean(), err.max())


def test_layout_is_lerobot_v30(bag_export):
    _, out, _ = bag_export
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10
    assert isinstance(info["fps"], int) and info["robot_type"] == "franka"
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (2, 37, 2)
    assert info["data_path"] == LEROBOT_DATA_PATH and info["video_path"] == LEROBOT_VIDEO_PATH
    assert info["splits"] == {"train": "0:2"} and info["chunks_size"] == 1000
    feats = info["features"]
    for key, dtype in LEROBOT_DEFAULT_FEATURES.items():
        assert feats[key]["dtype"] == dtype and feats[key]["shape"] == [1]
    assert feats["observation.state"] == {
        "dtype": "float32", "shape": [8], "fps": 10,
        "names": ["arm_x", "arm_y", "arm_z", "arm_qx", "arm_qy", "arm_qz", "arm_qw",
                  "arm_gripper"]}
    assert feats["action"]["names"] == ["arm_dx", "arm_dy", "arm_dz", "arm_droll",
                                        "arm_dpitch", "arm_dyaw", "arm_gripper"]
    cam = feats[CAM]
    assert cam["dtype"] == "video" and cam["shape"] == [8, 8, 3]
    assert cam["names"] == ["height", "width", "channels"]
    assert {k: cam["info"][k] for k in ("video.height", "video.width", "video.codec",
                                        "video.pix_fmt", "video.fps", "video.channels")} == {
        "video.height": 8, "video.width": 8, "video.codec": "h264", "video.pix_fmt": "yuv420p",
        "video.fps": 10, "video.channels": 3}
    # data: one row per frame, one row group per episode, LeRobot's column types
    data = pq.ParquetFile(out / LEROBOT_DATA_PATH.format(chunk_index=0, file_index=0))
    assert data.metadata.num_rows == 37 and data.metadata.num_row_groups == 2
    schema = data.schema_arrow
    assert schema.field("observation.state").type == pa.list_(pa.float32(), 8)
    assert schema.field("action").type == pa.list_(pa.float32(), 7)
    assert schema.field("timestamp").type == pa.float32()
    assert all(schema.field(k).type == pa.int64() for k in LEROBOT_DEFAULT_FEATURES
               if k != "timestamp")
    table = data.read()
    assert table["index"].to_pylist() == list(range(37))
    assert table["frame_index"].to_pylist() == list(range(21)) + list(range(16))
    assert np.allclose(table["timestamp"].to_numpy()[21:], np.arange(16) / 10)
    assert table["task_index"].to_pylist() == [0] * 21 + [1] * 16
    # tasks: task_index with the task string as pandas index "task" (LeRobot's load_tasks)
    tasks = pq.read_table(out / "meta" / "tasks.parquet")
    assert tasks["task"].to_pylist() == ["stack block 0", "stack block 1"]
    assert tasks["task_index"].to_pylist() == [0, 1]
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]
    # episodes: the columns LeRobot's writer and metadata keep
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    e1 = eps[1]
    assert (e1["episode_index"], e1["length"], e1["tasks"]) == (1, 16, ["stack block 1"])
    assert (e1["dataset_from_index"], e1["dataset_to_index"]) == (21, 37)
    assert (e1["data/chunk_index"], e1["data/file_index"]) == (0, 0)
    assert (e1["meta/episodes/chunk_index"], e1["meta/episodes/file_index"]) == (0, 0)
    assert e1[f"videos/{CAM}/from_timestamp"] == pytest.approx(2.1)
    assert e1[f"videos/{CAM}/to_timestamp"] == pytest.approx(3.7)
    assert LEROBOT_STATS <= {k.split("/")[-1] for k in e1 if k.startswith("stats/action/")}
    # the video: 37 frames at k / fps
    path = out / LEROBOT_VIDEO_PATH.format(video_key=CAM, chunk_index=0, file_index=0)
    with av.open(str(path)) as c:
        times = [float(f.pts * f.time_base) for f in c.decode(video=0)]
    assert np.allclose(sorted(times), np.arange(37) / 10, atol=1e-6)


def test_stats_are_the_data_statistics(bag_export):
    bag, out, _ = bag_export
    stats = json.loads((out / "meta" / "stats.json").read_text())
    ref = episodes_from_bag(bag, ["arm"], ["scene"], 0.1)
    actions = np.concatenate([e.actions for e in ref]).astype(np.float64)
    s = stats["action"]
    assert set(s) == LEROBOT_STATS and s["count"] == [37]
    assert np.allclose(s["mean"], actions.mean(0)) and np.allclose(s["std"], actions.std(0))
    assert np.allclose(s["q50"], np.quantile(actions, 0.5, axis=0))
    assert np.allclose(s["min"], actions.min(0)) and np.allclose(s["max"], actions.max(0))
    img = np.concatenate([e.images["scene"] for e in ref]).astype(np.float64) / 255
    si = stats[CAM]
    assert np.array(si["mean"]).shape == (3, 1, 1) and si["count"] == [37]
    assert np.allclose(np.array(si["mean"])[:, 0, 0], img.mean((0, 1, 2)))
    assert np.allclose(np.array(si["std"])[:, 0, 0], img.std((0, 1, 2)))
    assert np.array(si["max"])[2, 0, 0] == pytest.approx(7 / 255)


def _demo(n: int, seed: int, prompt: str) -> Episode:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:12, 0:16]
    frames = np.stack([np.stack([(xx * 9 + 5 * i) % 256, (yy * 13 + i) % 256,
                                 (xx * yy + 3 * i) % 256], -1) for i in range(n)])
    return Episode({"wrist": frames.astype(np.uint8), "scene": frames[:, ::-1].astype(np.uint8)},
                   rng.normal(size=(n, 16)), rng.normal(size=(n, 14)) * 1e-3, prompt, 1 / 15,
                   {"seed": seed, "success": True}, objects=rng.normal(size=(n, 21)),
                   chunks=rng.normal(size=(n, 5, 14)))


def test_demo_episodes_with_objects_and_chunks_round_trip(tmp_path, capsys):
    demos = [_demo(9, 1, "lid on the pot"), _demo(6, 2, "lid on the pot")]
    for ep in demos:
        save_episode(tmp_path / "demos", ep)
    out = tmp_path / "lerobot"
    rc = main(["export-lerobot", str(tmp_path / "demos"), "--out", str(out), "--crf", "0",
               "--pix-fmt", "yuv444p", "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    feats = json.loads((out / "meta" / "info.json").read_text())["features"]
    assert feats["observation.state"]["names"][8:10] == ["right_x", "right_y"]  # two arms
    assert feats["observation.environment_state"]["names"][:8] == [
        "pot_x", "pot_y", "pot_z", "pot_qx", "pot_qy", "pot_qz", "pot_qw", "lid_x"]
    assert feats["expert_chunk"]["shape"] == [5, 14]
    back = load_lerobot(out, cameras=["wrist", "scene"])
    for a, b in zip(demos, back, strict=True):
        for key in ("state", "actions", "objects", "chunks"):
            assert np.array_equal(getattr(a, key), getattr(b, key)), key
        assert b.meta["seed"] == a.meta["seed"] and b.prompt == "lid on the pot"
        assert b.dt == pytest.approx(1 / 15)
        for cam in ("wrist", "scene"):
            err = np.abs(a.images[cam].astype(int) - b.images[cam].astype(int))
            assert err.mean() < 1 and err.max() <= 3, (cam, err.mean(), err.max())
    # a LeRobot directory is also a source: re-exported, bit for bit again
    rc = main(["export-lerobot", str(out), "--out", str(tmp_path / "again"), "--no-progress"])
    assert rc == 0
    again = load_lerobot(tmp_path / "again")
    assert np.array_equal(again[1].chunks, demos[1].chunks)


def test_refusals_name_the_problem(tmp_path, capsys):
    bag = write_stack_bag(tmp_path / "bag")
    assert main(["export-lerobot", str(bag), "--out", str(tmp_path / "a"), "--no-progress"]) == 2
    assert "pass --config" in capsys.readouterr().err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    save_episode(tmp_path / "demos", _demo(4, 3, "p"))
    assert main(["export-lerobot", str(tmp_path / "demos"), "--out", str(tmp_path / "full"),
                 "--no-progress"]) == 2
    assert "not an empty directory" in capsys.readouterr().err
    odd = _demo(4, 4, "p")
    odd.dt = 1 / 7.5
    save_episode(tmp_path / "odd", odd)
    assert main(["export-lerobot", str(tmp_path / "odd"), "--out", str(tmp_path / "b"),
                 "--no-progress"]) == 2
    assert "integer fps" in capsys.readouterr().err
    small = _demo(4, 5, "p")
    small.images = {"wrist": small.images["wrist"]}
    save_episode(tmp_path / "demos", small)
    assert main(["export-lerobot", str(tmp_path / "demos"), "--out", str(tmp_path / "c"),
                 "--no-progress"]) == 2
    assert "episode 1: arrays" in capsys.readouterr().err
    assert main(["export-lerobot", str(tmp_path / "nothing"), "--out", str(tmp_path / "d"),
                 "--no-progress"]) == 2
    assert "not a bag" in capsys.readouterr().err


def test_v21_export_is_lerobot_v21_and_reads_back(tmp_path, capsys):
    """``--codebase-version v2.1``: LeRobot v2.1's layout (src/lerobot/common/datasets/utils.py
    at the commit openpi pins): per-episode parquet and MP4, jsonl metadata, no fps in the
    features; read back bit-exact like v3.0."""
    bag = write_stack_bag(tmp_path / "bag")
    out = tmp_path / "v21"
    assert main(["export-lerobot", str(bag), "--out", str(out), "--config",
                 str(_config(tmp_path)), "--codebase-version", "v2.1", "--no-progress"]) == 0
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v2.1"
    assert info["data_path"] == "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
    assert info["video_path"] == ("videos/chunk-{episode_chunk:03d}/{video_key}/"
                                  "episode_{episode_index:06d}.mp4")
    assert (info["total_chunks"], info["total_videos"], info["chunks_size"]) == (1, 2, 1000)
    assert all("fps" not in f for f in info["features"].values())
    for e, n in enumerate((21, 16)):
        assert pq.read_metadata(out / f"data/chunk-000/episode_{e:06d}.parquet").num_rows == n
        with av.open(str(out / f"videos/chunk-000/{CAM}/episode_{e:06d}.mp4")) as c:
            assert sum(1 for _ in c.decode(video=0)) == n
    eps = [json.loads(x) for x in (out / "meta" / "episodes.jsonl").read_text().splitlines()]
    assert [(d["episode_index"], d["tasks"], d["length"]) for d in eps] == [
        (0, ["stack block 0"], 21), (1, ["stack block 1"], 16)]
    tasks = [json.loads(x) for x in (out / "meta" / "tasks.jsonl").read_text().splitlines()]
    assert tasks == [{"task_index": 0, "task": "stack block 0"},
                     {"task_index": 1, "task": "stack block 1"}]
    st = [json.loads(x) for x in (out / "meta" / "episodes_stats.jsonl").read_text().splitlines()]
    assert st[1]["episode_index"] == 1 and st[1]["stats"]["action"]["count"] == [16]
    assert not (out / "meta" / "episodes").exists() and not (out / "meta" / "tasks.parquet").exists()
    ref = episodes_from_bag(bag, ["arm"], ["scene"], 0.1)
    for a, b in zip(ref, load_lerobot(out), strict=True):
        assert np.array_equal(a.state, b.state) and np.array_equal(a.actions, b.actions)
        assert b.prompt == a.prompt and b.meta["start_ns"] == a.meta["start_ns"]
        assert np.abs(a.images["scene"].astype(int) - b.images["scene"]).mean() < 3


STACK_TINY = tiny_params_yaml("flow", 30.0, steps=3, every=3, warmup=1)


@pytest.mark.timeout(600)
def test_a_bag_recorded_by_hermite_vla_stack_exports_and_trains(tmp_path, ros, capsys):
    """The real stack (driver, policy, executor, recorder processes, MuJoCo stand-in with
    rendered 96x96 cameras at 10 Hz) records 3 s; its bag exports, reads back bit-exact on
    state / actions (images: mean |error| < 3/255, 99th percentile <= 16/255 with the
    defaults; max <= 3/255 with crf 0 yuv444p) and trains."""
    bag = tmp_path / "bag"
    cmd = [sys.executable, "-m", "hermite_vla_ros.cli.main", "stack", "--config",
           "config/franka_sim.yaml", "--duration", "3", "--episodes", "1", "--bag", str(bag),
           "--untrained", "--no-report", "--log-dir", str(tmp_path / "logs"), "--json"]
    root = Path(__file__).resolve().parent.parent
    run = subprocess.run(cmd, cwd=root, env=dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id)),
                         capture_output=True, text=True, timeout=400)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    ref = episodes_from_bag(bag, ["arm"], ["scene", "wrist"], 1 / 30)
    for name, extra, (mean, p99, top) in (("lossy", [], (3, 16, 255)),
                                          ("near_lossless", ["--crf", "0", "--pix-fmt",
                                                             "yuv444p"], (1, 3, 3))):
        out = tmp_path / name
        assert main(["export-lerobot", str(bag), "--out", str(out), "--config", "franka_sim",
                     "--no-progress", *extra]) == 0, capsys.readouterr().err
        back = load_lerobot(out)
        assert len(back) == len(ref) == 1 and back[0].length == ref[0].length >= 80
        assert np.array_equal(back[0].state, ref[0].state)
        assert np.array_equal(back[0].actions, ref[0].actions)
        assert back[0].prompt == ref[0].prompt == "open the pot, put the block in, close the pot"
        for cam in ("scene", "wrist"):
            mine, theirs = ref[0].step_frames(cam), back[0].step_frames(cam)  # one per step
            assert theirs.shape == mine.shape == (back[0].length, 96, 96, 3)
            err = np.abs(theirs.astype(int) - mine.astype(int))
            assert err.mean() < mean and np.percentile(err, 99) <= p99 and err.max() <= top, \
                (name, cam, err.mean(), np.percentile(err, 99), err.max())
    cfg = tmp_path / "tiny30.yaml"
    cfg.write_text(STACK_TINY)
    capsys.readouterr()
    rc = main(["train", "--config", str(cfg), "--data", str(tmp_path / "lossy"), "--out",
               str(tmp_path / "run"), "--no-progress"])
    assert rc == 0, capsys.readouterr().out
    assert (tmp_path / "run" / "final").is_dir()
