"""LeRobot datasets as training data: the v2.1 layout read, ``train --data <LeRobot dir>`` runs,
foreign or broken datasets refused with what was wrong; and, where LeRobot itself is installed
in a separate environment, LeRobot's ``LeRobotDataset`` loads our export.

The v2.1 fixture is written here with pyarrow and PyAV the way LeRobot v2.1 laid datasets out
(``data/chunk-000/episode_000000.parquet``, ``meta/episodes.jsonl``, ``meta/tasks.jsonl``,
``videos/chunk-000/<key>/episode_000000.mp4``, each video from t = 0), with one camera as a
video and one as PNG images inside the parquet (LeRobot's ``image`` dtype).
"""
from __future__ import annotations

import io
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

from hermite_vla_ros.cli.main import main
from policy_server.data.episodes import EpisodeFormatError, save_episode
from policy_server.data.lerobot import is_lerobot_dir, load_lerobot
from policy_server.data.lerobot_video import VideoWriter
from policy_server.local_policy import LocalPolicy
from test_dataset_bags import write_stack_bag
from test_models_fixtures import one_torch_thread  # noqa: F401
from test_training_cli import _config

V21_DATA = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V21_VIDEO = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
# LeRobot pins an older torch, so it lives in venvs of its own: lerobot 0.4.x reads v3.0, 0.3.3
# (the v2.1 generation openpi pins) reads v2.1.
LEROBOT_PYTHONS = {
    "v3.0": Path(os.environ.get("HERMITE_LEROBOT_PYTHON", "/tmp/lerobot_venv/bin/python")),
    "v2.1": Path(os.environ.get("HERMITE_LEROBOT21_PYTHON", "/tmp/lerobot21_venv/bin/python")),
}
LEROBOT_PIP = {"v3.0": "lerobot", "v2.1": "lerobot==0.3.3"}


def _has_lerobot(python: Path) -> bool:
    """The separate LeRobot venv exists and holds the ``lerobot`` package (not imported)."""
    if not python.is_file():
        return False
    probe = "import importlib.util, sys; sys.exit(importlib.util.find_spec('lerobot') is None)"
    return subprocess.run([str(python), "-c", probe], timeout=60).returncode == 0


def _frames(n: int, shift: int) -> np.ndarray:
    yy, xx = np.mgrid[0:16, 0:16]
    return np.stack([np.stack([(xx * 8 + i + shift) % 256, yy * 12, np.full_like(xx, 90)], -1)
                     for i in range(n)]).astype(np.uint8)


def write_v21(root: Path, lengths=(7, 5), version: str = "v2.1", action_dim: int = 7) -> dict:
    """A v2.1 dataset of ``len(lengths)`` episodes; returns the arrays written."""
    rng = np.random.default_rng(0)
    feats = {"observation.state": {"dtype": "float32", "shape": [8], "names": None},
             "action": {"dtype": "float32", "shape": [action_dim], "names": None},
             "observation.images.scene": {"dtype": "video", "shape": [16, 16, 3],
                                          "names": ["height", "width", "channels"]},
             "observation.images.wrist": {"dtype": "image", "shape": [16, 16, 3],
                                          "names": ["height", "width", "channels"]}}
    for k in ("frame_index", "episode_index", "index", "task_index"):
        feats[k] = {"dtype": "int64", "shape": [1], "names": None}
    feats["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    info = {"codebase_version": version, "robot_type": "franka", "fps": 20,
            "total_episodes": len(lengths), "total_frames": sum(lengths), "total_tasks": 2,
            "total_videos": len(lengths), "total_chunks": 1, "chunks_size": 1000,
            "splits": {"train": f"0:{len(lengths)}"}, "data_path": V21_DATA,
            "video_path": V21_VIDEO, "features": feats}
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps(info))
    tasks = ["open the lid", "close the lid"]
    (root / "meta" / "tasks.jsonl").write_text(
        "".join(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(tasks)))
    written, index, lines = [], 0, []
    for e, n in enumerate(lengths):
        state = rng.normal(size=(n, 8)).astype(np.float32)
        action = rng.normal(size=(n, action_dim)).astype(np.float32)
        scene, wrist = _frames(n, 3 * e), _frames(n, 100 + e)
        pngs = []
        for img in wrist:
            buf = io.BytesIO()
            Image.fromarray(img).save(buf, format="PNG")
            pngs.append({"bytes": buf.getvalue(), "path": None})
        ids = {"episode_chunk": 0, "episode_index": e}
        table = pa.table({
            "observation.state": pa.array(state.tolist(), pa.list_(pa.float32())),
            "action": pa.array(action.tolist(), pa.list_(pa.float32())),
            "observation.images.wrist": pa.array(
                pngs, pa.struct([("bytes", pa.binary()), ("path", pa.string())])),
            "timestamp": pa.array(np.arange(n, dtype=np.float32) / 20),
            "frame_index": pa.array(np.arange(n)), "episode_index": pa.array(np.full(n, e)),
            "index": pa.array(np.arange(index, index + n)),
            "task_index": pa.array(np.full(n, e % 2))})
        path = root / V21_DATA.format(**ids)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, path)
        video = VideoWriter(root / V21_VIDEO.format(video_key="observation.images.scene", **ids),
                            20, 16, 16, pix_fmt="yuv444p", crf=0)
        video.write(scene)
        video.close()
        lines.append(json.dumps({"episode_index": e, "tasks": [tasks[e % 2]], "length": n}))
        written.append({"state": state, "action": action, "scene": scene, "wrist": wrist,
                        "task": tasks[e % 2]})
        index += n
    (root / "meta" / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    return {"episodes": written}


def test_v21_layout_is_read(tmp_path):
    ref = write_v21(tmp_path / "v21")["episodes"]
    assert is_lerobot_dir(tmp_path / "v21") and not is_lerobot_dir(tmp_path)
    eps = load_lerobot(tmp_path / "v21", progress=True)
    assert [e.length for e in eps] == [7, 5]
    for r, e in zip(ref, eps, strict=True):
        assert np.array_equal(e.state, r["state"]) and np.array_equal(e.actions, r["action"])
        assert e.prompt == r["task"] and e.dt == pytest.approx(0.05)
        assert np.array_equal(e.images["wrist"], r["wrist"])  # PNG: lossless
        err = np.abs(e.images["scene"].astype(int) - r["scene"].astype(int))
        assert err.max() <= 3, err.max()
    only = load_lerobot(tmp_path / "v21", cameras=["wrist"])
    assert set(only[0].images) == {"wrist"}


def test_foreign_and_broken_datasets_are_refused(tmp_path):
    write_v21(tmp_path / "old", version="v2.0")
    with pytest.raises(EpisodeFormatError, match=r"v2\.0.*reads \['v3\.0', 'v2\.1'\]"):
        load_lerobot(tmp_path / "old")
    write_v21(tmp_path / "joints", action_dim=14)
    with pytest.raises(EpisodeFormatError, match=r"7 per arm .* action \[14\]"):
        load_lerobot(tmp_path / "joints")
    write_v21(tmp_path / "ok")
    with pytest.raises(EpisodeFormatError, match=r"no camera \['top'\].*\['scene', 'wrist'\]"):
        load_lerobot(tmp_path / "ok", cameras=["top"])
    lines = (tmp_path / "ok" / "meta" / "episodes.jsonl").read_text().splitlines()
    lines[1] = lines[1].replace('"length": 5', '"length": 6')
    (tmp_path / "ok" / "meta" / "episodes.jsonl").write_text("\n".join(lines))
    with pytest.raises(EpisodeFormatError, match="no frame for 1 of 6 frames"):
        load_lerobot(tmp_path / "ok")
    with pytest.raises(EpisodeFormatError, match="episode 1 has 5 frames, meta/episodes says 6"):
        load_lerobot(tmp_path / "ok", cameras=["wrist"])


def test_train_runs_on_an_exported_bag(tmp_path, capsys):
    bag = write_stack_bag(tmp_path / "bag")
    cfg = str(_config(tmp_path))
    assert main(["export-lerobot", str(bag), "--out", str(tmp_path / "lr"), "--config", cfg,
                 "--no-progress"]) == 0
    rc = main(["train", "--config", cfg, "--data", str(tmp_path / "lr"), "--variant", "reg",
               "--out", str(tmp_path / "run"), "--steps", "3", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "2 episodes, 37 steps; variant=reg" in out  # the bag's own count (train CLI test)
    p = LocalPolicy.from_checkpoint(tmp_path / "run" / "final")
    assert np.isfinite(p.infer(p.dummy_observation())["actions"]).all()


LOAD_WITH_LEROBOT = r"""
import json, sys
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
ds = LeRobotDataset("local/export", root=sys.argv[1], video_backend="pyav")
items = [ds[i] for i in range(len(ds))]
keys = [k for k, v in items[0].items() if hasattr(v, "numpy")]
np.savez(sys.argv[2], **{k: np.stack([it[k].numpy() for it in items]) for k in keys})
print(json.dumps({"n": len(ds), "eps": ds.meta.total_episodes, "fps": ds.fps,
                  "tasks": sorted({it["task"] for it in items})}))
"""


def _load_with_lerobot(python: Path, root: Path, tmp_path: Path) -> tuple[dict, dict]:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1",
           "HF_HOME": str(tmp_path / "hf")}
    out = tmp_path / f"{root.name}.npz"
    run = subprocess.run([str(python), "-c", LOAD_WITH_LEROBOT, str(root), str(out)],
                         capture_output=True, text=True, timeout=300, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1]), dict(np.load(out))


@pytest.mark.parametrize("version", [
    pytest.param(v, marks=pytest.mark.skipif(
        not _has_lerobot(py), reason=f"LeRobot for {v} is not installed at {py} (it pins an "
        f"older torch, so it lives in its own venv: python3 -m venv {py.parent.parent} && "
        f"{py.parent}/pip install '{LEROBOT_PIP[v]}'; or set HERMITE_LEROBOT"
        f"{'' if v == 'v3.0' else '21'}_PYTHON)"))
    for v, py in LEROBOT_PYTHONS.items()])
def test_lerobot_itself_loads_the_exports(tmp_path, version):
    """LeRobot's LeRobotDataset (pyav video backend) reads a bag export and a demo export
    with object poses and expert chunks: every float feature equal to ours bit for bit, every
    frame within 2/255 of our decoding of the same video."""
    from test_lerobot_export import _demo

    bag = write_stack_bag(tmp_path / "bag")
    fmt = ["--codebase-version", version, "--no-progress"]
    assert main(["export-lerobot", str(bag), "--out", str(tmp_path / "from_bag"), "--config",
                 str(_config(tmp_path)), *fmt]) == 0
    for i, ep in enumerate([_demo(9, 1, "lid on"), _demo(6, 2, "lid off")]):
        save_episode(tmp_path / "demos", ep, index=i)
    assert main(["export-lerobot", str(tmp_path / "demos"), "--out", str(tmp_path / "demo"),
                 *fmt]) == 0
    for name, tasks in (("from_bag", ["stack block 0", "stack block 1"]),
                        ("demo", ["lid off", "lid on"])):
        ours = load_lerobot(tmp_path / name)
        summary, got = _load_with_lerobot(LEROBOT_PYTHONS[version], tmp_path / name, tmp_path)
        lengths = [e.length for e in ours]
        assert summary == {"n": sum(lengths), "eps": 2, "fps": round(1 / ours[0].dt),
                           "tasks": tasks}
        assert np.array_equal(got["episode_index"], np.repeat([0, 1], lengths))
        fields = {"observation.state": "state", "action": "actions",
                  "observation.environment_state": "objects", "expert_chunk": "chunks"}
        for key, attr in fields.items():
            if getattr(ours[0], attr) is not None:
                assert np.array_equal(got[key], np.concatenate([getattr(e, attr) for e in ours]))
        assert ("expert_chunk" in got) == (name == "demo")
        for cam in ours[0].images:
            # LeRobot returns float (C, H, W) in [0, 1]; ours is uint8 (H, W, C)
            mine = np.concatenate([e.images[cam] for e in ours]).transpose(0, 3, 1, 2) / 255.0
            assert np.abs(got[f"observation.images.{cam}"] - mine).max() <= 2 / 255, cam
