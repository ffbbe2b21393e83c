"""Counterfactual replay through the real executor core on a recorded executor run."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hermite_vla_ros.analysis.analyze import analyze_bag
from vla_contracts.bags.reader import read_bag
from vla_contracts.bags.source import MissingTopicError
from hermite_vla_ros.analysis.bag_synth import seam_stream, write_bag
from hermite_vla_ros.analysis.replay import ReplayError, infer_spec, replay, write_replay_bag
from hermite_vla_ros.analysis.sim_record import record_bag
from hermite_vla_ros.cli.main import main as cli


@pytest.fixture(scope="module")
def none_bag(tmp_path_factory):
    return record_bag(tmp_path_factory.mktemp("rec") / "none", "none", T=20, W=8,
                      duration_s=6.0, n_episodes=2, seed=3)


def test_replay_none_reproduces_recorded_commands(none_bag):
    rec = read_bag(none_bag, chunks=True)
    res = replay(none_bag, "none")
    r = res.report
    assert r["spec"]["W"] == 8 and r["spec"]["T"] == 20
    assert r["chunks"] == {"accepted": len(rec.chunks)}
    assert r["ticks_replayed"] == len(rec.command)
    # the simulation stamped chunks in float s, the bag stores integer ns: ~1e-10 m round-off
    assert r["deviation"]["max_m"] < 1e-6
    np.testing.assert_array_equal(res.data.seam_stamp_ns, rec.seam_stamp_ns)
    assert r["rho"] == pytest.approx(r["recorded"]["rho"], rel=1e-5)
    assert r["recorded"]["rho"] > 3  # the none run has real seams


def test_replay_ruckig_lowers_rho_and_jerk(none_bag):
    r = replay(none_bag, "ruckig").report
    assert r["rho"] < 0.5 * r["recorded"]["rho"]
    assert r["jerk_si"]["rms"] < r["recorded"]["jerk_si"]["rms"]
    assert r["n_seams"] > 0 and r["deviation"]["max_m"] > 1e-4  # it did change the path


def test_replay_bag_out_is_analysable(none_bag, tmp_path):
    res = replay(none_bag, "hermite", overrides={"blend_steps": "4"})
    assert res.report["executor"]["blend_steps"] == 4
    out = write_replay_bag(res, tmp_path / "hermite")
    m = analyze_bag(out).metrics
    assert m["strategy"] == "hermite"
    assert m["rho"] == pytest.approx(res.report["rho"], rel=1e-9)
    assert m["n_seams"] == res.report["n_seams"]
    assert m["measured"] is not None and len(read_bag(out, chunks=True).chunks) > 0


def test_replay_errors_are_clear(tmp_path, none_bag):
    r = seam_stream(4, 10, 1e-4, 2.0)
    r.chunks = []
    with pytest.raises(MissingTopicError, match="/action_chunk"):
        replay(write_bag(tmp_path / "nochunks", r), "none")
    with pytest.raises(ReplayError, match="unknown executor parameter 'blend_stepz'.*blend_steps"):
        replay(none_bag, "none", overrides={"blend_stepz": "3"})
    with pytest.raises(ReplayError, match="not a valid int"):
        replay(none_bag, "none", overrides={"blend_steps": "three"})


def test_infer_spec_from_synthetic_stream(tmp_path):
    data = read_bag(write_bag(tmp_path / "s", seam_stream(6, 10, 1e-4, 2.0, T_steps=25)),
                    chunks=True)
    spec = infer_spec(data)
    assert (spec.T, spec.W, spec.arms) == (25, 10, ("arm",))
    assert spec.rate_hz == pytest.approx(30.0, rel=1e-6)


def test_replay_cli_json_and_bad_blend(none_bag, capsys, tmp_path):
    assert cli(["replay", str(none_bag), "--blend", "crossfade", "--json",
                "--bag-out", str(tmp_path / "x.mcap")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["blend"] == "crossfade" and {"seam", "interior", "rho", "jerk", "sparc",
                                            "n_seams", "n_steps", "deviation"} <= set(out)
    assert (tmp_path / "x.mcap").is_file()
    with pytest.raises(SystemExit):
        cli(["replay", str(none_bag), "--blend", "magic"])
    assert "invalid choice: 'magic'" in capsys.readouterr().err


def test_replay_none_reproduces_despite_recorder_jitter(tmp_path):
    """Chunks logged up to a few ms late (recorder receive jitter) still take over where
    they did."""
    from hermite_vla_ros.analysis.bag_synth import write_bag as wb
    from hermite_vla_ros.analysis.sim_record import simulate
    from hermite_vla_ros.executor.config import ExecutorConfig
    from vla_contracts.chunk_spec import ChunkSpec

    rec = simulate(ChunkSpec(T=20, W=8, K=2, rate_hz=30.0), ExecutorConfig(blend="none"), 5.0,
                   latency_jitter_s=0.03, seed=7)
    rng = np.random.default_rng(1)
    rec.chunks = [(s, log + int(rng.uniform(0, 3e6)), a) for s, log, a in rec.chunks]
    bag = wb(tmp_path / "jitter", rec)
    r = replay(bag, "none").report
    assert r["deviation"]["max_m"] < 1e-6
    assert r["n_seams_replayed"] == r["n_seams_recorded"]


def test_calibrate_moves_a_chunk_to_the_recorded_handover():
    from hermite_vla_ros.analysis.arrivals import calibrate

    period = 33_333_333
    seams = np.array([10 * period, 30 * period])
    arrival = np.array([9 * period + 5, 27 * period + 5])
    # the replay took chunk 1 over two ticks early (at 28 periods instead of 30)
    assert calibrate(arrival, [(10 * period, 0), (28 * period, 1)], seams, period) == 1
    assert 29 * period < arrival[1] < 30 * period and arrival[0] == 9 * period + 5
    # a late replay handover moves the chunk before the recorded tick
    arrival = np.array([9 * period + 5, 30 * period + 5])
    assert calibrate(arrival, [(10 * period, 0), (31 * period, 1)], seams, period) == 1
    assert arrival[1] < 30 * period
    assert calibrate(arrival, [(10 * period, 0), (30 * period, 1)], seams, period) == 0
