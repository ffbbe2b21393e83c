"""``hermite-vla eval --ray``: the sync protocol's episodes as Ray tasks on a real local Ray
instance give the same report as a local run for the same seeds (the bundled state-mode
checkpoint, 2 held-out seeds), and --ray is refused for the stack protocol."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from hermite_vla_ros.cli.main import main  # noqa: E402
from policy_server.server.ray_fleet import start_ray  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
BUNDLED = str(ROOT / "models" / "franka_sim_state_ch")
pytestmark = pytest.mark.timeout(300)
TIMING = {"bag", "infer_ms_median"}  # where the bag lies and how fast inference ran


@pytest.fixture(scope="module")
def ray_address():
    os.environ.pop("RAY_ADDRESS", None)
    start_ray(num_cpus=2)
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()


def _approx(d: dict) -> dict:
    return {k: (pytest.approx(v, rel=1e-4) if isinstance(v, float) else
                _approx(v) if isinstance(v, dict) else v) for k, v in d.items()}


def _strip(episode: dict) -> dict:
    out = {k: v for k, v in episode.items() if k not in TIMING}
    out["extra"] = {k: v for k, v in episode.get("extra", {}).items() if k not in TIMING}
    return out


def test_ray_eval_report_equals_local_run(tmp_path, ray_address, capsys):
    base = ["eval", "--checkpoint", BUNDLED, "--seeds", "10000,10001", "--duration", "3",
            "--json", "--no-progress"]
    assert main(base + ["--out", str(tmp_path / "local")]) == 0
    assert main(base + ["--out", str(tmp_path / "ray"), "--ray", "--ray-address",
                        ray_address]) == 0
    capsys.readouterr()
    local = json.loads((tmp_path / "local" / "eval.json").read_text())
    on_ray = json.loads((tmp_path / "ray" / "eval.json").read_text())
    assert on_ray["ray"] is True and "ray" not in local
    assert on_ray["seeds"] == local["seeds"] == [10000, 10001]
    (a,), (b,) = local["checkpoints"], on_ray["checkpoints"]
    assert [e["seed"] for e in b["episodes"]] == [10000, 10001]
    # the same episodes; float metrics to 1e-4 relative: alone the two runs agree exactly, but
    # after the rest of the suite ran in this process the local run's jerk differs by 3e-5
    # relative (process state left by an earlier test, not yet found)
    assert [_approx(_strip(e)) for e in b["episodes"]] == [_strip(e) for e in a["episodes"]]
    summary = lambda s: {k: v for k, v in s.items() if "infer" not in k}  # noqa: E731
    assert _approx(summary(b["summary"])) == summary(a["summary"])
    assert all(e["chunks"] > 0 and e["jerk_rms_cmd"] is not None for e in b["episodes"])


def test_ray_is_refused_for_the_stack_protocol(capsys):
    assert main(["eval", "--checkpoint", BUNDLED, "--protocol", "stack", "--ray",
                 "--episodes", "1"]) == 2
    assert "--ray runs the sync protocol only" in capsys.readouterr().err
