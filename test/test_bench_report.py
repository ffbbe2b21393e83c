"""``hermite-vla bench``: the report (table, JSON, Markdown with plots) from real measurements
of the cheap sections, targets judged, bad arguments refused; and the prompt-embedding cache
kept with the checkpoint (the text encoder is not loaded for a prompt it holds)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hermite_vla_ros.bench import report
from hermite_vla_ros.bench.common import Figure, at_least, at_most, stats
from hermite_vla_ros.cli.main import main
from policy_server.models import text_cache

ROOT = Path(__file__).resolve().parents[1]


def test_targets_and_stats():
    assert at_most(0.9, 1.0) and not at_most(1.1, 1.0) and at_most(float("nan"), 1.0) is None
    assert at_least(250.0, 200.0) and not at_least(10.0, 200.0)
    s = stats([1.0, 2.0, 3.0, 100.0])
    assert s["p50"] == 2.5 and s["n"] == 4 and 90 < s["p99"] <= 100
    assert stats([])["n"] == 0 and np.isnan(stats([])["p50"])


def test_every_percentile_summary_gives_the_same_numbers_under_its_own_keys():
    from hermite_vla_ros.bench import server_timing
    from hermite_vla_ros.evaluation.latency import percentiles

    ms = [1.0, 2.0, 3.0, 100.0]  # p99 by linear interpolation: 3 + 0.97 * 97
    assert stats(ms) == {"p50": 2.5, "p99": pytest.approx(97.09), "mean": 26.5, "n": 4}
    assert server_timing.stats(ms) == {"p50_ms": 2.5, "p99_ms": pytest.approx(97.09), "n": 4}
    assert percentiles(ms + [None, float("nan")]) == {"p50": 2.5, "p99": pytest.approx(97.09),
                                                      "max": 100.0, "n": 4}
    assert percentiles([None]) == {"p50": None, "p99": None, "max": None, "n": 0}


def test_table_marks_missed_targets_and_missing_values(tmp_path):
    figs = [Figure("server", "round trip - infer, p50", 2.4, "ms", "openpi: ~1.2 ms", "<= 1.0 ms",
                   at_most(2.4, 1.0)),
            Figure("analysis", "speed", 540.0, "x real time", "", ">= 200x", at_least(540, 200)),
            Figure("inference", "CUDA", float("nan"), "ms", note="no CUDA device")]
    text = report.table(figs)
    lines = text.splitlines()
    assert "MISSED" in next(line for line in lines if "round trip" in line)
    assert " ok " in next(line for line in lines if "speed" in line) + " "
    assert "n/a" in next(line for line in lines if "CUDA" in line)
    out = report.write(tmp_path, figs, {}, {"machine": {"cpu": "x", "cores": 2},
                                            "load_at_end": (1.0, 1.0, 1.0)})
    obj = json.loads(out["json"].read_text())
    assert [f["name"] for f in obj["figures"]] == [f.name for f in figs]
    assert obj["figures"][2]["value"] is None  # nan is not valid JSON: null
    md = out["markdown"].read_text()
    assert "| server | round trip - infer, p50 | 2.4 | ms | <= 1.0 ms | MISSED |" in md


def test_bench_cli_quick_section_json_and_markdown(tmp_path):
    """stdout is exactly one JSON object (the ``--json`` convention), the files are written."""
    proc = subprocess.run([sys.executable, "-m", "hermite_vla_ros.cli.main", "bench", "--quick",
                           "--sections", "analysis", "--json", "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    assert len(lines) == 1, proc.stdout[:2000]
    obj = json.loads(lines[0])
    names = {f["name"]: f for f in obj["figures"]}
    assert names["analysis speed, median"]["unit"] == "x real time"
    assert names["analysis speed, median"]["value"] > 1.0  # a real measurement
    assert names["analysis speed, median"]["met"] in (True, False)
    assert obj["meta"]["machine"]["cores"] >= 1 and obj["meta"]["sections"]["analysis"]
    assert (tmp_path / "report.md").read_text().count("\n|") >= 3
    assert json.loads((tmp_path / "report.json").read_text())["figures"]


def test_recorder_section_counts_what_it_fed():
    from hermite_vla_ros.bench import recorder

    raw, figs = recorder.measure(seconds=1.0, burst_messages=300)
    assert raw["topics"] >= 15 and raw["sent"] > 60  # 1 s of every topic at its rate
    drops = next(f for f in figs if f.name == "drops at stack rates")
    assert drops.value == raw["dropped"] and drops.met == (raw["dropped"] == 0)
    assert next(f for f in figs if f.name == "sustained throughput").value > 0


def test_bench_cli_refuses_unknown_section(capsys):
    assert main(["bench", "--sections", "inference,warp-drive"]) == 2
    assert "warp-drive" in capsys.readouterr().out


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("HERMITE_PROMPT_CACHE", str(tmp_path / "user"))
    text_cache.clear_memory()
    yield
    text_cache.clear_memory()


def test_embedding_cache_round_trip_with_the_checkpoint(tmp_path, fresh_cache):
    emb = np.random.default_rng(0).normal(size=384).astype(np.float32)
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    assert text_cache.use_checkpoint(ckpt) == 0
    text_cache.persist_prompts(["stack the blocks"])  # only the operator's reach the disk
    text_cache.store("stack the blocks", emb)
    assert (tmp_path / "user" / text_cache.CACHE_FILE).exists()
    assert not (ckpt / text_cache.CACHE_FILE).exists()  # serving never writes a checkpoint
    text_cache.clear_memory()
    assert text_cache.lookup("stack the blocks") is None
    assert text_cache.use_checkpoint(ckpt) == 1  # from the user's cache
    np.testing.assert_array_equal(text_cache.lookup("stack the blocks"), emb)
    assert text_cache.save_checkpoint_cache(ckpt) == 1  # the author ships it
    (tmp_path / "user" / text_cache.CACHE_FILE).unlink()
    text_cache.clear_memory()
    assert text_cache.use_checkpoint(ckpt) == 1
    np.testing.assert_array_equal(text_cache.lookup("stack the blocks"), emb)
    other = tmp_path / "other"
    other.mkdir()
    np.savez(other / text_cache.CACHE_FILE, prompts=np.array(["a"]),
             embeddings=np.zeros((1, 384), np.float32), encoder=np.array("another-encoder"))
    assert text_cache.use_checkpoint(other) == 0  # another encoder's file is ignored
    (other / text_cache.CACHE_FILE).write_bytes(b"not an npz")
    assert text_cache.use_checkpoint(other) == 0  # a broken file only costs speed


def test_cached_prompt_does_not_load_the_text_encoder(tmp_path, fresh_cache):
    emb = np.random.default_rng(1).normal(size=384).astype(np.float32)
    np.savez(tmp_path / text_cache.CACHE_FILE, prompts=np.array(["pick up the cube"]),
             embeddings=emb[None], encoder=np.array(text_cache.ENCODER_NAME))
    code = (
        "import sys, numpy as np\n"
        "from policy_server.models import text, text_cache\n"
        f"text_cache.use_checkpoint({str(tmp_path)!r})\n"
        "e = text.minilm_embedding('pick up the cube')\n"
        "print(text._MINILM is None, 'sentence_transformers' in sys.modules, "
        "text_cache.text_encoder_seconds(), float(e[0]))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT)))  # (user cache: tmp)
    assert out.returncode == 0, out.stderr
    not_loaded, imported, seconds, first = out.stdout.split()
    assert not_loaded == "True" and imported == "False" and float(seconds) == 0.0
    assert float(first) == pytest.approx(float(emb[0]))


def test_a_started_server_is_waited_for_with_a_deadline_even_when_silent():
    """bench.common.listening: the URL line is found among others; a child that prints
    nothing times out on time; one that exits is named with its last stderr line."""
    import sys
    import time

    from hermite_vla_ros.bench.common import listening

    talk = ("import time\nprint('loading', flush=True)\n"
            "print('serving on ws://127.0.0.1:5', flush=True)\ntime.sleep(20)")
    with listening([sys.executable, "-c", talk], r"^serving.*on (ws://\S+)", "talker",
                   20.0) as url:
        assert url == "ws://127.0.0.1:5"
    t0 = time.monotonic()
    with pytest.raises(TimeoutError, match="silent not listening within 1 s"):
        with listening([sys.executable, "-c", "import time; time.sleep(20)"], "on (ws://\\S+)",
                       "silent", 1.0):
            pass
    assert time.monotonic() - t0 < 15  # the deadline, then at most the SIGTERM wait
    die = "import sys; print('bad config', file=sys.stderr); sys.exit(3)"
    with pytest.raises(RuntimeError, match="dies exited with code 3: bad config"):
        with listening([sys.executable, "-c", die], "on (ws://\\S+)", "dies", 20.0):
            pass
