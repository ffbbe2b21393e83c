"""Latency in the stack evaluation: the injected inference delay (policy.inject_delay_*,
``eval --delay-ms``), its validation, the worker holding a chunk on the node clock, the
latency read back from a bag, the delay-sweep table and plot, and one short episode through
the real ROS stack with a delay whose recorded latency must reflect it."""
from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hermite_vla_ros.analysis.bag_synth import Recording, write_bag
from hermite_vla_ros.config import ConfigError, load_config
from hermite_vla_ros.evaluation.delay_sweep import sweep_markdown, sweep_rows, write_sweep
from hermite_vla_ros.evaluation.latency import episode_latency
from hermite_vla_ros.evaluation.report import build_report, markdown
from hermite_vla_ros.evaluation.stack_protocol import StackJob, derived_config, run_stack_eval
from hermite_vla_ros.evaluation.summary import EpisodeResult
from hermite_vla_ros.policy.config import PolicyNodeConfig
from hermite_vla_ros.policy.delay import DelayInjector, DelaySpec, parse_delay
from hermite_vla_ros.policy.inference import InferenceRequest, InferenceWorker
from vla_contracts.bags.source import ReadNotes

ROOT = Path(__file__).resolve().parent.parent
CONFIG = "config/franka_sim.yaml"
MS = 1_000_000  # ns


# ---------------------------------------------------------------- the setting and its checks
def test_delay_forms_parse_and_bad_ones_name_the_valid_forms():
    assert parse_delay("60") == DelaySpec(60.0)
    assert parse_delay("uniform:40:80") == DelaySpec(60.0, "uniform", 20.0)
    assert parse_delay("normal:60:10") == DelaySpec(60.0, "normal", 10.0)
    for spec in ("60", "uniform:40:80", "normal:60:10", "0"):
        assert parse_delay(spec).label == spec  # the label reads back as the same setting
    for bad in ("-5", "60ms", "gauss:1:2", "normal:60", "uniform:80:40"):
        with pytest.raises(ValueError, match="--delay-ms item"):
            parse_delay(bad)


@pytest.mark.parametrize("fields, message", [
    ({"inject_delay_ms": -1.0}, "policy.inject_delay_ms must be a finite number in [0, 60000]"),
    ({"inject_delay_ms": float("nan")}, "policy.inject_delay_ms must be a finite number"),
    ({"inject_delay_dist": "gauss"}, "must be one of ['fixed', 'uniform', 'normal']"),
    ({"inject_delay_mode": "sum"}, "must be one of ['floor', 'add']"),
    ({"inject_delay_spread_ms": 5.0}, "a fixed injected delay has no spread"),
    ({"inject_delay_ms": 10.0, "inject_delay_dist": "uniform", "inject_delay_spread_ms": 20.0},
     "reaches below 0 ms"),
])
def test_the_delay_parameters_are_validated(fields, message):
    with pytest.raises(ValueError) as exc:
        PolicyNodeConfig(**fields)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_a_bad_delay_in_a_platform_yaml_is_a_config_error(tmp_path):
    path = derived_config(CONFIG, tmp_path / "ok.yaml", 500, delay=parse_delay("normal:60:10"))
    pc = load_config(path).policy
    assert (pc.inject_delay_ms, pc.inject_delay_dist, pc.inject_delay_spread_ms) == \
        (60.0, "normal", 10.0)
    bad = DelaySpec(10.0)
    object.__setattr__(bad, "spread_ms", 5.0)  # a fixed delay with a spread, past the checks
    with pytest.raises(ConfigError, match="inject_delay"):
        derived_config(CONFIG, tmp_path / "bad.yaml", 500, delay=bad)


@pytest.mark.parametrize("args, message", [
    (["--protocol", "stack", "--delay-ms", "60ms"], "--delay-ms item '60ms'"),
    (["--protocol", "stack", "--delay-ms", "50,50"], "more than once"),
    (["--protocol", "sync", "--delay-ms", "50"], "use --protocol stack"),
    (["--protocol", "sync", "--delay-sweep"], "use --protocol stack"),
])
def test_the_cli_refuses_bad_delays_before_any_run(args, message, tmp_path, capsys):
    from hermite_vla_ros.cli.main import main

    assert main(["eval", *args, "--out", str(tmp_path / "ev")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hermite-vla eval: error:") and message in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "ev").exists()


@pytest.mark.parametrize("done", ["delay_0", "delay_91"])
def test_a_delay_sweep_refuses_an_out_holding_any_of_its_runs(done, tmp_path, capsys):
    """--delay-sweep alone runs delay 0 and then delays measured from it: a directory that
    already holds delay 0's or a later delay's episodes is refused before any run."""
    from hermite_vla_ros.cli.main import main

    out = tmp_path / "ev"
    (out / done / "stack" / "0_ck").mkdir(parents=True)
    assert main(["eval", "--protocol", "stack", "--delay-sweep", "--checkpoint", "ck",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "already holds this evaluation's output" in err and done in err
    assert sorted(p.name for p in out.iterdir()) == [done]


def test_draws_are_seeded_per_episode_and_in_range():
    def draws(spec, seed, episodes=2, n=50):
        inj = DelayInjector(spec, seed=seed)
        out = []
        for _ in range(episodes):
            inj.new_episode()
            out.append([inj.draw_s() for _ in range(n)])
        return np.array(out)

    u = draws(DelaySpec(60.0, "uniform", 20.0), seed=3)
    assert np.array_equal(u, draws(DelaySpec(60.0, "uniform", 20.0), seed=3))  # reproducible
    assert not np.array_equal(u[0], u[1])  # each episode its own stream
    assert u.min() >= 0.040 and u.max() <= 0.080 and u.std() > 0.005
    nrm = draws(DelaySpec(5.0, "normal", 10.0), seed=0)
    assert nrm.min() == 0.0 and abs(np.median(nrm) - 0.0075) < 0.005  # clipped at 0
    assert np.all(draws(DelaySpec(60.0), seed=1) == 0.060)
    floor, add = DelayInjector(DelaySpec(60.0)), DelayInjector(DelaySpec(60.0), mode="add")
    assert floor.release_at(0.06, 10.0, 10.02) == pytest.approx(10.06) and floor.overruns == 0
    assert floor.release_at(0.06, 10.0, 10.10) == pytest.approx(10.06) and floor.overruns == 1
    assert add.release_at(0.06, 10.0, 10.02) == pytest.approx(10.08)


# ---------------------------------------------------------------- the worker holds the chunk
class _Clock:
    """A node clock that only moves when the test moves it (as sim time in lock-step)."""

    def __init__(self) -> None:
        self.t = 100.0
        self.lock = threading.Lock()

    def __call__(self) -> float:
        with self.lock:
            return self.t

    def advance(self, dt: float) -> None:
        with self.lock:
            self.t += dt


def test_the_worker_publishes_only_once_the_node_clock_passed_the_delay():
    from test_server_helpers import TinyTorchPolicy, make_obs

    clock, got, done = _Clock(), [], threading.Event()
    worker = InferenceWorker(TinyTorchPolicy(), (10, 7), lambda r: (got.append((clock(), r)),
                                                                    done.set()),
                             lambda req, exc: done.set(), None,
                             DelayInjector(DelaySpec(200.0)), clock)
    try:
        worker.submit(InferenceRequest(make_obs(TinyTorchPolicy(), 0), 99.99, 0.0, 100.0,
                                       clock()))
        assert not done.wait(1.0), "published although the node clock did not move"
        for _ in range(19):  # 190 ms of node clock: still held
            clock.advance(0.010)
        assert not done.wait(0.3)
        clock.advance(0.011)  # 201 ms
        assert done.wait(10.0), "never published after the delay"
    finally:
        worker.close()
    (t_pub, res), = got
    assert t_pub >= 100.2 and res.delay_ms == 200.0 and res.actions.shape == (10, 7)


def test_a_chunk_of_the_last_episode_neither_takes_a_draw_nor_is_published():
    """A request held across an episode start: dropped, and the new episode's first request
    gets the new episode's first draw (draws are made at submit, per episode)."""
    from test_server_helpers import TinyTorchPolicy, make_obs

    spec = DelaySpec(60.0, "uniform", 20.0)
    clock, got, done = _Clock(), [], threading.Event()
    worker = InferenceWorker(TinyTorchPolicy(), (10, 7), lambda r: (got.append(r), done.set()),
                             lambda req, exc: done.set(), None,
                             DelayInjector(spec, seed=3), clock)
    try:
        worker.submit(InferenceRequest(make_obs(TinyTorchPolicy(), 0), 99.9, 0.0, 100.0,
                                       clock()))
        time.sleep(0.5)  # inferred, now held on the node clock
        worker.new_episode()
        worker.submit(InferenceRequest(make_obs(TinyTorchPolicy(), 1), 100.0, 0.0, 100.0,
                                       clock()))
        for _ in range(30):  # 300 ms of node clock: both delays passed
            clock.advance(0.010)
        assert done.wait(10.0), "the new episode's chunk was never published"
        time.sleep(0.3)
    finally:
        worker.close()
    fresh = DelayInjector(spec, seed=3)
    fresh.new_episode()
    assert [r.request.episode for r in got] == [1], "a chunk of the last episode was published"
    assert got[0].delay_ms == pytest.approx(fresh.draw_s() * 1e3)
    assert worker.dropped_old_episode == 1


def test_a_delayed_worker_refuses_a_request_without_its_arrival_time():
    from test_server_helpers import TinyTorchPolicy, make_obs

    worker = InferenceWorker(TinyTorchPolicy(), (10, 7), lambda r: None, lambda req, exc: None,
                             None, DelayInjector(DelaySpec(200.0)), _Clock())
    try:
        with pytest.raises(ValueError, match="received_clock .* is required with an injected"):
            worker.submit(InferenceRequest(make_obs(TinyTorchPolicy(), 0), 99.9, 0.0, 100.0))
        assert not worker.busy
    finally:
        worker.close()


class _CountingClock(_Clock):
    """A still node clock that counts how often it is read."""

    def __init__(self) -> None:
        super().__init__()
        self.reads = 0

    def __call__(self) -> float:
        self.reads += 1
        return super().__call__()


def _held_worker(clock: _Clock, delay_ms: float, got: list, done: threading.Event):
    from test_server_helpers import TinyTorchPolicy, make_obs

    worker = InferenceWorker(TinyTorchPolicy(), (10, 7), lambda r: (got.append(r), done.set()),
                             lambda req, exc: done.set(), None,
                             DelayInjector(DelaySpec(delay_ms)), clock)
    worker.submit(InferenceRequest(make_obs(TinyTorchPolicy(), 0), 99.9, 0.0, 100.0, clock()))
    return worker


def test_a_held_chunk_sleeps_instead_of_polling_the_clock():
    """A 500 ms hold on a clock that does not move: the worker reads the clock about once per
    remaining-time wait, not once per wall millisecond."""
    clock, got, done = _CountingClock(), [], threading.Event()
    worker = _held_worker(clock, 500.0, got, done)
    try:
        time.sleep(0.5)  # inferred, now held
        before = clock.reads
        assert not done.wait(1.0)
        assert clock.reads - before <= 10, f"{clock.reads - before} clock reads in 1 s held"
    finally:
        worker.close()
    assert not got


def test_a_sim_clock_tick_past_the_release_ends_a_long_hold():
    clock, got, done = _Clock(), [], threading.Event()
    worker = _held_worker(clock, 60_000.0, got, done)  # 60 s: a timed wait alone would sleep 60 s
    try:
        time.sleep(0.5)
        clock.advance(30.0)
        worker.clock_advanced()
        assert not done.wait(0.5), "released before the node clock reached the delay"
        clock.advance(30.1)
        worker.clock_advanced()
        assert done.wait(10.0), "the tick past the release did not end the hold"
    finally:
        worker.close()
    assert len(got) == 1 and got[0].delay_ms == 60_000.0


def test_closing_the_worker_ends_a_hold_at_once():
    clock, got, done = _Clock(), [], threading.Event()
    worker = _held_worker(clock, 60_000.0, got, done)
    time.sleep(0.5)
    worker.close(timeout_s=10.0)  # well under the 60 s hold
    assert not worker._thread.is_alive(), "close waited out the hold"
    assert not got, "a held chunk was published after close"


# ---------------------------------------------------------------- latency from a bag
def test_latency_and_chunk_age_are_read_from_the_bag(tmp_path):
    """Two episodes of a synthetic recording with known chunk stamps, arrivals and seams."""
    period = 33 * MS
    ticks = np.arange(0, 300) * period
    chunks, seams = [], []
    for k, obs in enumerate(range(10, 280, 40)):  # a chunk every 40 ticks
        lat = (200 if obs < 150 else 400) * MS  # episode 0: 200 ms, episode 1: 400 ms
        chunks.append((int(ticks[obs]), int(ticks[obs]) + lat, np.zeros((10, 7))))
        seams.append(int(ticks[obs]) + lat + 30 * MS)  # executed 30 ms after arrival
    rec = Recording("arm", ticks, np.zeros((len(ticks), 3)), seam_ns=np.array(seams),
                    chunks=chunks, episodes=[(0, "start 0"), (int(ticks[149]), "end 0 failure"),
                                             (int(ticks[150]), "start 1"),
                                             (int(ticks[-1]), "end 1 failure")])
    notes = ReadNotes()
    lat = episode_latency(write_bag(tmp_path / "bag", rec), notes)
    assert sorted(lat) == [0, 1]
    assert any("bag" in f for f in notes.files) and notes.messages == []
    assert lat[0]["latency_sim_ms"]["p50"] == pytest.approx(200.0)
    assert lat[1]["latency_sim_ms"]["p50"] == pytest.approx(400.0)
    assert lat[0]["chunk_age_ms"]["p50"] == pytest.approx(230.0)
    assert lat[1]["chunk_age_ms"]["p99"] == pytest.approx(430.0)
    assert lat[0]["latency_sim_ms"]["n"] + lat[1]["latency_sim_ms"]["n"] == len(chunks)
    assert lat[0]["latency_wall_ms"]["n"] == 0  # no policy_node diagnostics in this bag


def test_latency_keeps_the_notes_of_unpaired_episode_events(tmp_path):
    ticks = np.arange(0, 60) * 33 * MS
    rec = Recording("arm", ticks, np.zeros((len(ticks), 3)), seam_ns=np.array([ticks[20]]),
                    chunks=[(int(ticks[10]), int(ticks[12]), np.zeros((10, 7)))],
                    episodes=[(0, "start 0"), (int(ticks[30]), "end 5 success"),
                              (int(ticks[-1]), "end 0 failure")])
    notes = ReadNotes()
    lat = episode_latency(write_bag(tmp_path / "bag", rec), notes)
    assert sorted(lat) == [0] and lat[0]["latency_sim_ms"]["n"] == 1
    assert notes.messages == ["/episode 'end 5 success' without a matching 'start 5'; ignored"]


# ---------------------------------------------------------------- the sweep table and plot
def _report(delay: str, successes: int, latency_ms: float, jerk: float) -> dict:
    eps = [EpisodeResult(seed=10000 + i, success=i < successes, stages=3 if i < successes else 1,
                         n_stages=3, length_s=5.0, chunks=8, jerk_rms_cmd=jerk, rho=1.5,
                         latency={"latency_sim_ms": {"p50": latency_ms, "p99": latency_ms + 30,
                                                     "max": latency_ms + 33, "n": 8},
                                  "chunk_age_ms": {"p50": latency_ms + 20,
                                                   "p99": latency_ms + 40,
                                                   "max": latency_ms + 40, "n": 8}})
           for i in range(4)]
    return build_report({"protocol": "stack", "config": CONFIG, "seeds": [e.seed for e in eps],
                         "duration_s": 5.0, "blend": "hermite", "delay": delay,
                         "out": f"runs/delay_{delay}"}, [("models/ck", eps)])


def test_the_delay_sweep_prints_sr_jerk_and_rho_against_delay(tmp_path):
    runs = [("0", 0.0, _report("0", 4, 90.0, 2.0)), ("100", 100.0, _report("100", 3, 120.0, 3.0)),
            ("200", 200.0, _report("200", 1, 220.0, 5.0))]
    rows = sweep_rows(runs)
    assert [(r["delay"], r["successes"], r["latency_sim_p50_ms"], r["jerk_rms_cmd"])
            for r in rows] == [("0", 4, 90.0, 2.0), ("100", 3, 120.0, 3.0), ("200", 1, 220.0, 5.0)]
    table = sweep_markdown(rows).splitlines()
    assert table[2].startswith("| 0 | `ck` | 4 | 4/4 = 100 % [")
    assert "| 120/150 | 140 | 3.0 | 1.50 |" in table[3]
    assert table[4].startswith("| 200 | `ck` | 4 | 1/4 = 25 % [")
    lo, hi = rows[1]["success_ci95"]  # the same SR cell as the single report's
    cell = f"3/4 = 75 % [{100 * lo:.0f} %, {100 * hi:.0f} %]"
    assert f"| {cell} |" in table[3] and f"| {cell} |" in markdown(runs[1][2])
    js, md, png = write_sweep(rows, {"nominal_latency_ms": 90.0}, tmp_path)
    assert json.loads(js.read_text())["rows"] == json.loads(json.dumps(rows))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert md.read_text().count("\n| ") == 5  # header, rule, three rows
    # and the single report shows the latency beside SR
    head = markdown(runs[1][2]).splitlines()
    assert "injected delay 100 ms" in head[2]
    assert "| SR | latency sim ms p50/p99 |" in head[4] and "| 120/150 |" in head[6]


# ---------------------------------------------------------------- the real stack
@pytest.mark.timeout(300)
def test_an_injected_delay_shows_in_the_recorded_latency(tmp_path, ros_domain):
    """One 4 s episode through the real ROS stack with a fixed 300 ms delay: the chunks'
    latency in the bag (observation -> chunk, sim time) sits at the delay, not at the
    natural inference latency of the small bundled checkpoint (tens of ms)."""
    _, domain = ros_domain
    job = StackJob(CONFIG, str(ROOT / "models" / "franka_sim_state_ch"), duration_s=4.0,
                   delay=DelaySpec(300.0))
    (r,) = run_stack_eval(job, [10000], tmp_path, progress=False, domain_id=domain)
    lat = r.latency
    assert lat["inject_delay_ms"]["p50"] == 300.0 and lat["latency_sim_ms"]["n"] >= 2
    period_ms = 1e3 / load_config(CONFIG).chunk.rate_hz
    # floor mode: released once the node clock is 300 ms past the request; the observation
    # is up to a tick older than the request, the recorder stamps on the last /clock tick
    assert 300.0 - period_ms <= lat["latency_sim_ms"]["p50"] <= 300.0 + 3 * period_ms, lat
    assert lat["chunk_age_ms"]["p50"] >= lat["latency_sim_ms"]["p50"] - period_ms, lat
    # the wall latency (request -> publish) holds the delay on top of the policy call
    assert lat["latency_wall_ms"]["p50"] > lat["infer_wall_ms"]["p50"] > 0, lat
