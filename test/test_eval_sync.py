"""hermite-vla eval, sync protocol (no ROS): the scripted expert scored as a policy reaches
SR on 2 held-out seeds (serial and with 2 worker processes, identical), the bundled
checkpoint runs 2 episodes, chunks are executed from step 0 for exactly W steps with no
blending, targets past the workspace box are clamped and counted, and the seam rho reported
equals ``hermite-vla analyze`` on the written bag and the metric functions on the arrays."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hermite_vla_ros.analysis.analyze import analyze_bag
from hermite_vla_ros.config import load_config
from hermite_vla_ros.evaluation.sources import SceneView
from hermite_vla_ros.evaluation.summary import summarize
from hermite_vla_ros.evaluation.sync_protocol import run_sync_episode
from hermite_vla_ros.evaluation.sync_run import EXPERT, SyncJob, _driver, run_sync

ROOT = Path(__file__).resolve().parent.parent
CONFIG = "config/franka_sim.yaml"
BUNDLED = str(ROOT / "models" / "franka_sim_state_ch")
SEEDS = [10000, 10001]
pytestmark = pytest.mark.timeout(600)


def test_expert_as_policy_reaches_sr_serial_and_parallel(tmp_path):
    serial = run_sync(SyncJob(CONFIG, EXPERT, 900), SEEDS, tmp_path / "a", progress=False)
    s = summarize(serial)
    assert s["stage_rates"] == {"S1": 1.0, "S2": 1.0, "SR": 1.0}, [r.as_dict() for r in serial]
    assert [r.seed for r in serial] == SEEDS and all(r.reason == "task success" for r in serial)
    assert all(r.length_s < 30.0 and r.extra["box_clamps"] == 0 for r in serial)
    parallel = run_sync(SyncJob(CONFIG, EXPERT, 900), SEEDS, tmp_path / "b", jobs=2,
                        progress=False)
    strip = lambda r: {k: v for k, v in r.as_dict().items() if k != "bag"}  # noqa: E731
    assert [strip(r) for r in parallel] == [strip(r) for r in serial]  # lock-step: repeatable


def test_expert_cut_short_is_a_failure(tmp_path):
    (r,) = run_sync(SyncJob(CONFIG, EXPERT, 60), SEEDS[:1], tmp_path / "bag", progress=False)
    assert not r.success and r.stages == 0 and r.reason == "step limit 60"
    assert r.length_s == pytest.approx(60 / 30.0) and r.chunks == 3


def test_bundled_checkpoint_two_episodes_and_rho_equals_analyze(tmp_path):
    bag = tmp_path / "bag"
    res = run_sync(SyncJob(CONFIG, BUNDLED, 240), SEEDS, bag, progress=False)
    assert [r.seed for r in res] == SEEDS
    metrics = analyze_bag(bag).metrics
    assert metrics["strategy"] == "none"
    for i, r in enumerate(res):
        assert r.length_s == pytest.approx(8.0) and r.chunks == 12  # 240 steps, W = 20
        ep = metrics["episodes"][i]
        assert ep["outcome"] == ("success" if r.success else "failure")
        assert r.rho == ep["rho"] and r.jerk_rms_cmd == ep["jerk_si"]["rms"]
        assert r.sparc == ep["sparc"]
        assert r.jerk_rms_meas == metrics["measured"]["episodes"][i]["jerk_si"]["rms"]
        assert np.isfinite(r.rho) and r.jerk_rms_cmd > 0 and r.extra["infer_ms_median"] > 0
    # the same as `hermite-vla analyze <bag> --json`
    p = subprocess.run([sys.executable, "-m", "hermite_vla_ros.cli.main", "analyze", str(bag),
                        "--json"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    cli = json.loads(p.stdout.strip().splitlines()[-1])
    assert [e["rho"] for e in cli["episodes"]] == [r.rho for r in res]


class _Ramp:
    """A chunk source with a known answer: step i of every chunk moves +1 mm in x for i < W
    and +5 cm beyond (steps past W must never be executed), z as given, gripper 0."""

    needs_cameras = False

    def __init__(self, spec, dz=0.0):
        self.spec, self.dz, self.calls = spec, dz, 0

    def reset(self):
        self.calls = 0

    def chunk(self, scene: SceneView):
        self.calls += 1
        a = np.zeros((self.spec.T, self.spec.D))
        a[:, 0] = 0.001
        a[self.spec.W:, 0] = 0.05
        a[:, 2] = self.dz
        return a, 0.0


@pytest.fixture(scope="module")
def sim():
    cfg = load_config(CONFIG)
    drv = _driver(cfg, cameras=False)
    yield cfg, drv
    drv.close()


def test_chunks_run_from_step_zero_for_w_steps(sim):
    cfg, drv = sim
    src = _Ramp(cfg.chunk)
    ep = run_sync_episode(drv, src, 10000, 70)
    assert ep.steps == 70 and src.calls == 4  # ceil(70 / W)
    assert ep.seam_ticks.tolist() == [0, 20, 40, 60]
    d = np.diff(ep.cmd_pos, axis=0)
    assert np.allclose(d[:, 0], 0.001, atol=1e-12) and np.allclose(d[:, 1:], 0.0, atol=1e-12)
    assert ep.meas_pos.shape == (71, 3) and ep.box_clamps == 0
    # the first command is one step from the measured start pose (the executor's anchor)
    assert np.allclose(ep.cmd_pos[0] - ep.meas_pos[0], [0.001, 0, 0], atol=1e-9)


def test_targets_past_the_box_are_clamped_and_counted(sim):
    cfg, drv = sim
    ep = run_sync_episode(drv, _Ramp(cfg.chunk, dz=0.01), 10000, 120)
    top = cfg.driver.workspace_max[2]
    assert ep.box_clamps > 0 and np.all(ep.cmd_pos[:, 2] <= top)
    assert ep.cmd_pos[-1, 2] == pytest.approx(top)
    assert drv._fault is None and ep.steps == 120  # no driver fault froze the arm
    assert ep.meas_pos[-1, 2] > ep.meas_pos[0, 2] + 0.1  # the arm did climb to the lid


def test_bad_chunk_is_refused(sim):
    cfg, drv = sim

    class Short(_Ramp):
        def chunk(self, scene):
            return np.zeros((3, self.spec.D)), 0.0

    with pytest.raises(ValueError, match=r"chunk must be finite \(50, 7\), got shape \(3, 7\)"):
        run_sync_episode(drv, Short(cfg.chunk), 10000, 10)


def test_state_observation_checkpoint_runs_without_cameras(tmp_path):
    """A ``model.observation: state`` checkpoint gets the objects' poses (privileged) from the
    simulator and no camera is rendered for it."""
    from policy_server.checkpoint import create_untrained_checkpoint
    from hermite_vla_ros.evaluation.sync_run import make_source

    cfg = load_config(CONFIG)
    model = dataclasses.replace(cfg.model, observation="state")
    ckpt = create_untrained_checkpoint(tmp_path / "state_ckpt", cfg.chunk, model, seed=0,
                                       smooth_scale=0.2)
    src = make_source(cfg, str(ckpt))
    assert not src.needs_cameras and "objects" in src.obs_spec
    drv = _driver(cfg, cameras=src.needs_cameras)
    try:
        drv.reset_episode(10000)
        obs = src.observation(SceneView(drv, {}, {}, "open the pot"))
        assert set(obs) == {"state", "objects", "prompt"} and obs["objects"].shape == (21,)
        lid = drv.object_poses()["lid"].position - drv.base_position("arm")
        assert np.allclose(obs["objects"][7:10], lid, atol=1e-6)  # pot, lid, block order
        ep = run_sync_episode(drv, src, 10000, 40)
        assert ep.steps == 40 and len(ep.infer_ms) == 2
    finally:
        drv.close()
