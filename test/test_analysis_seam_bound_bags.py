"""The seam deviation bound on the recorded sample bags (analysis/seam_bound.py): every seam
bounded, the binding limit named, the bound's own blend within the executor's limits, and no
registered strategy deviating less than the bound at its own smoothness; ``replay --bound``
and ``replay --sweep`` print it."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hermite_vla_ros.analysis import seam_bound as SB
from hermite_vla_ros.analysis.replay import replay
from hermite_vla_ros.cli.main import main
from hermite_vla_ros.config import load_config
from hermite_vla_ros.executor.seams import registry
from vla_contracts.bags.episodes import match_seams

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "sample_none"
CFG = load_config(ROOT / "bags" / "sample_none.config.yaml").executor
K = CFG.blend_steps  # one tick per chunk step on these bags


@pytest.fixture(scope="module")
def none_run():
    return replay(BAG, "none", config=CFG)


@pytest.fixture(scope="module")
def start_bound(none_run):
    """The bound at the targets, windows starting at the handover (solved once)."""
    return SB.stream_bound(none_run, K, "start", cfg=CFG)


def _seams(run) -> np.ndarray:
    return match_seams(np.asarray(run.data.command.stamp_ns),
                       np.asarray(run.data.seam_stamp_ns), [])


def test_every_seam_of_the_sample_bag_is_bounded_within_the_limits(none_run, start_bound):
    seams = _seams(none_run)
    b = start_bound
    # all but those within a window of an episode's ends (two episodes)
    assert len(seams) - 4 <= b.n_seams == len(b.seam_ticks) and b.n_seams > 20
    assert b.unsolved == 0
    assert 0 < b.feasible.sum() < b.n_seams  # both kinds of seam on this stream
    assert set(b.binding[i] for i in np.nonzero(~b.feasible)[0]) <= set(SB.BINDING)
    assert all(lab == "" for lab, ok in zip(b.binding, b.feasible) if ok)
    # the infeasible seams now count too: the bound over the feasible ones alone is lower
    assert (b.per_seam_mm2[~b.feasible] > 0).all()
    assert b.rms_mm > np.sqrt(b.per_seam_mm2[b.feasible].sum() / b.n_ticks)
    # the bound's own blend: within every executor limit on the ticks it changed
    lim = SB.KinematicLimits.from_config(CFG, 1 / 30)
    p = b.blend * 1e3
    for s in b.seam_ticks:
        seg = p[s - 3:s + K + 3]
        v, a, j = (np.abs(np.diff(seg, n=n, axis=0))[3 - n:K + 3] for n in (1, 2, 3))
        assert (v <= lim.velocity * (1 + 1e-5)).all() and (a <= lim.acceleration * (1 + 1e-5)).all()
        assert (j <= lim.jerk * (1 + 1e-5)).all()
        assert (np.linalg.norm(np.diff(seg, axis=0)[2:K + 3], axis=1) <= lim.step * (1 + 1e-5)).all()
        assert ((p[s:s + K] >= lim.box_min - 1e-6) & (p[s:s + K] <= lim.box_max + 1e-6)).all()
    # windows placed earlier (as arrivals allow, or centred) lower it; a centred window also
    # fits a handover whose start window would run into the end of its episode
    centred = SB.stream_bound(none_run, K, "centred", cfg=CFG)
    assert centred.n_seams >= b.n_seams and centred.rms_mm < b.rms_mm


def _own_smoothness(q_mm: np.ndarray, seams: np.ndarray, k: int, lead: np.ndarray) -> tuple:
    """Largest ``dd`` of a path on the first tick of its windows, and on the others."""
    dd = np.r_[np.nan, np.nan, np.linalg.norm(np.diff(q_mm, n=2, axis=0), axis=1)]
    firsts, rests = [], []
    for s, ld in zip(seams, lead):
        s = int(s) - int(ld)
        if s >= 2 and s + k + 2 <= len(q_mm):
            firsts.append(dd[s])
            rests.append(np.nanmax(dd[s + 1:s + k + 2]))
    return float(np.nanmax(firsts)), float(np.nanmax(rests))


@pytest.mark.parametrize("blend", registry.names())
def test_no_strategy_beats_the_bound_at_its_own_smoothness(none_run, start_bound, blend):
    """The bound at the smoothness a strategy reaches on every seam is at most that
    strategy's RMS deviation from the none replay, over the same ticks."""
    run = none_run if blend == "none" else replay(BAG, blend, config=CFG)
    seams = _seams(none_run)
    ref = none_run.data.command.pos
    mask = none_run.replayed
    dev = float(np.sqrt(np.mean(np.sum((run.data.command.pos - ref) ** 2, axis=1)[mask]))) * 1e3
    lead = np.zeros(len(seams), np.int64)
    first, rest = _own_smoothness(run.data.command.pos * 1e3, seams, K, lead)
    loose = SB.deviation_bound(ref, seams, K, tick_mask=mask, rms_ticks=int(mask.sum()))
    m, none_w = loose.interior_mm, loose.none_windowed
    b = SB.deviation_bound(ref, seams, K, tick_mask=mask, rms_ticks=int(mask.sum()),
                           rho_max=1.001 * first / m,
                           window_share=1.001 * max(first, rest) / (none_w * m),
                           limits=SB.KinematicLimits.from_config(CFG, 1 / 30))
    assert b.rms_mm <= dev + 1e-6, (blend, b.rms_mm, dev, b.infeasible)
    # and at the targets: a strategy that deviates less must be rougher somewhere
    at = start_bound
    if dev < at.rms_mm:
        q = run.data.command.pos * 1e3
        dd = np.r_[np.nan, np.nan, np.linalg.norm(np.diff(q, n=2, axis=0), axis=1)]
        rough = [(dd[s] > at.first_limit_mm * 1.001
                  or np.nanmax(dd[s + 1:s + K + 2]) > at.window_limit_mm * 1.001) if ok
                 else np.nanmax(dd[s:s + K + 2]) > lw * at.interior_mm * 1.001
                 for s, ok, lw in zip(at.seam_ticks, at.feasible, at.least_windowed)]
        assert any(rough), blend


def test_replay_bound_and_sweep_print_the_bound(capsys, monkeypatch):
    cfg = str(ROOT / "bags" / "sample_none.config.yaml")
    assert main(["replay", str(BAG), "--config", cfg, "--bound", "--steps", str(K),
                 "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["bound"]
    assert [r["lead_mode"] for r in rows] == list(SB.LEAD_MODES)
    for r in rows:
        assert r["n_seams"] == r["feasible_seams"] + r["infeasible"] > 20
        assert sum(r["binding"].values()) == r["infeasible"] and r["unsolved"] == 0
    # the text view of the same rows (solved once above, not again)
    monkeypatch.setattr(SB, "replay_bounds", lambda *a, **kw: rows)
    assert main(["replay", str(BAG), "--config", cfg, "--bound", "--steps", str(K)]) == 0
    out = capsys.readouterr().out
    assert "binding limits" in out and "stream" in out
    assert f"{rows[0]['bound_rms_mm']:9.3f}" in out
    monkeypatch.undo()
    assert main(["replay", str(BAG), "--config", cfg, "--sweep", "--strategies", "none",
                 "ruckig", "--steps", str(K), "--json"]) == 0
    sweep = json.loads(capsys.readouterr().out)["sweep"]
    stream = next(r for r in rows if r["lead_mode"] == "stream")
    for r in sweep:
        assert r["bound_rms_mm"] == pytest.approx(stream["bound_rms_mm"], rel=1e-9)
        assert r["bound_seams"] == stream["n_seams"]
