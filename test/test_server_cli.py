"""``hermite-vla serve`` error paths and a tiny ``hermite-vla bench-server`` run (JSON)."""
from __future__ import annotations

import json

import pytest

from hermite_vla_ros.cli.main import main

pytestmark = pytest.mark.timeout(120)


def test_serve_refuses_missing_checkpoint(tmp_path, capsys):
    assert main(["serve", "--checkpoint", str(tmp_path / "nope"), "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "cannot load checkpoint" in err and "nope" in err


def test_serve_refuses_bad_server_setting(tmp_path, capsys):
    assert main(["serve", "--checkpoint", str(tmp_path), "--max-batch", "0"]) == 2
    assert "max_batch must be >= 1" in capsys.readouterr().err


def test_bench_server_reports_latency_and_throughput(capsys):
    rc = main(["bench-server", "--image-size", "32", "--requests", "4", "--per-client", "2",
               "--clients", "1,2", "--rounds", "1", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["images"] == {"scene": [32, 32, 3], "wrist": [32, 32, 3]}
    lat = out["latency"]
    for key in ("bare", "round_trip"):
        assert lat[key]["n"] == 4 and 0 < lat[key]["p50_ms"] <= lat[key]["p99_ms"]
    assert lat["paired_overhead"]["n"] == 4 and lat["paired_overhead"]["p50_ms"] > 0
    assert lat["ratio_p50"] == pytest.approx(lat["round_trip"]["p50_ms"] / lat["bare"]["p50_ms"])
    runs = {(t["clients"], t["max_batch"]): t for t in out["throughput"]}
    assert sorted(runs) == [(1, 1), (1, 2), (2, 1), (2, 2)]
    for (clients, _), t in runs.items():
        assert t["requests"] == 2 * clients and t["throughput_rps"] > 0
        assert 1 <= t["mean_batch"] <= clients


@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.10", "robot-gpu.lan", "::"])
def test_plaintext_warning_for_non_loopback_without_tls(host):
    from hermite_vla_ros.cli.serve import plaintext_warnings

    warnings = plaintext_warnings(host, tls=False, auth=True, api_key_env="HERMITE_VLA_API_KEY")
    assert len(warnings) == 1, warnings
    assert host in warnings[0] and "without TLS" in warnings[0] and "--tls-cert" in warnings[0]
    both = plaintext_warnings(host, tls=False, auth=False, api_key_env="HERMITE_VLA_API_KEY")
    assert len(both) == 2 and any("HERMITE_VLA_API_KEY" in w for w in both), both


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "::1", "127.0.0.2"])
def test_no_plaintext_warning_on_loopback(host):
    from hermite_vla_ros.cli.serve import plaintext_warnings

    assert plaintext_warnings(host, tls=False, auth=False, api_key_env="K") == []


def test_serve_refuses_bad_device_in_one_line(tmp_path, capsys):
    from policy_server.checkpoint import create_untrained_checkpoint
    from policy_server.models.config import ModelConfig
    from vla_contracts.chunk_spec import ChunkSpec

    ckpt = create_untrained_checkpoint(tmp_path / "ck", ChunkSpec(), ModelConfig())
    assert main(["serve", "--checkpoint", str(ckpt), "--device", "tpu", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tpu" in err[0] and "cpu" in err[0], err


def test_serve_refuses_bad_idle_timeout(tmp_path, capsys):
    assert main(["serve", "--checkpoint", str(tmp_path), "--idle-timeout", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "idle_timeout_s must be > 0" in err[0], err


@pytest.mark.parametrize("flags, expected", [
    (["--max-prompt-chars", "0"], "max_prompt_chars must be >= 1"),
    (["--evict-idle-after", "0"], "evict_idle_after_s must be > 0"),
    (["--evict-idle-after", "inf"], "evict_idle_after_s must be > 0 s and finite"),
    (["--prompt-cache-entries", "0"], "prompt_cache_entries must be >= 1"),
    (["--prompt-cache-bytes", "100"], "prompt_cache_bytes must be >= 4096"),
    (["--prompt-cache-bytes", "8000"],  # below one 2,048-character prompt's entry
     "prompt_cache_bytes must be >= 9804 bytes (one cached prompt of max_prompt_chars=2048"),
    (["--persist-prompt", ""], "persist_prompts[0] must be a non-empty string"),
    (["--max-prompt-chars", "4", "--persist-prompt", "pick up"],
     "persist_prompts[0] must be a non-empty string of at most max_prompt_chars=4"),
])
def test_serve_refuses_bad_prompt_and_slot_settings_in_one_line(tmp_path, capsys, flags,
                                                                  expected):
    assert main(["serve", "--checkpoint", str(tmp_path), *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err


def test_serve_refuses_a_robot_key_equal_to_the_api_key(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HERMITE_VLA_API_KEY", "same-key")
    monkeypatch.setenv("HERMITE_VLA_ROBOT_KEY", "same-key")
    assert main(["serve", "--checkpoint", str(tmp_path / "not-loaded-yet")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "HERMITE_VLA_ROBOT_KEY equals the API key" in err[0], err


def test_serve_flags_set_the_prompt_and_slot_settings():
    import argparse

    from hermite_vla_ros.cli.serve import _server_config, configure

    parser = argparse.ArgumentParser()
    configure(parser)
    args = parser.parse_args(["--checkpoint", "x", "--max-prompt-chars", "512",
                              "--evict-idle-after", "4", "--reserved-key-env", "ARM_KEY",
                              "--prompt-cache-entries", "50", "--prompt-cache-bytes", "65536",
                              "--persist-prompt", "open the pot", "--persist-prompt", "pour"])
    cfg = _server_config(args)
    assert (cfg.max_prompt_chars, cfg.evict_idle_after_s, cfg.reserved_key_env) == \
        (512, 4.0, "ARM_KEY")
    assert (cfg.prompt_cache_entries, cfg.prompt_cache_bytes) == (50, 65536)
    assert cfg.persist_prompts == ("open the pot", "pour")
    default = _server_config(parser.parse_args(["--checkpoint", "x"]))
    assert (default.max_prompt_chars, default.evict_idle_after_s) == (2048, 10.0)
    assert (default.prompt_cache_entries, default.prompt_cache_bytes) == (1000, 10_000_000)
