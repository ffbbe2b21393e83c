"""``hermite-vla serve --ray``: the CLI's policy fleet on a real local Ray instance (2 CPU
replicas of a small checkpoint) behind the unchanged websocket front: concurrent clients,
per-replica batching, the same auth and schema refusals as the single-process server, a
replica killed (SIGKILL) while clients are mid-run and its replacement by Serve, a clean exit
on SIGTERM."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("ray.serve")

from vla_contracts.chunk_spec import ChunkSpec  # noqa: E402
from policy_server.server.client import WebsocketClientPolicy  # noqa: E402
from policy_server.server.config import ClientConfig  # noqa: E402
from policy_server.server.errors import AuthError, RemotePolicyError  # noqa: E402
from policy_server.server.ray_fleet import FleetOptions, parse_autoscale, start_ray  # noqa: E402

pytestmark = pytest.mark.timeout(300)
ROOT = Path(__file__).resolve().parent.parent
KEY = "fleet-test-key"


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    from policy_server.checkpoint import create_untrained_checkpoint
    from policy_server.models.config import ModelConfig

    path = tmp_path_factory.mktemp("ck") / "reg"
    return create_untrained_checkpoint(path, ChunkSpec(T=10, W=5, K=2),
                                       ModelConfig(variant="reg", image_size=(32, 32)), seed=3)


@pytest.fixture(scope="module")
def fleet(checkpoint):
    """``(handle, metadata, url)``: ``hermite-vla serve --ray --replicas 2`` (a subprocess:
    the CLI end to end) on a local 2-CPU Ray instance started here; the handle is the
    replicas' Serve deployment, seen from this process."""
    from ray import serve

    from policy_server.server.ray_fleet import APP_NAME

    os.environ.pop("RAY_ADDRESS", None)
    start_ray(num_cpus=2)
    proc = None
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "hermite_vla_ros.cli.main", "serve", "--checkpoint",
             str(checkpoint), "--port", "0", "--ray", "--replicas", "2",
             "--num-cpus-per-replica", "0.5", "--max-batch", "8", "--max-wait-ms", "20",
             "--ray-address", ray.get_runtime_context().gcs_address, "--log-level", "WARNING"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
            env=dict(os.environ, HERMITE_VLA_API_KEY=KEY))
        line = ""
        deadline = time.monotonic() + 240
        while "serving" not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                pytest.fail(f"serve --ray exited {proc.returncode}: {proc.stderr.read()[-3000:]}")
        assert "on Ray Serve (2 replicas, replica max_batch 8" in line, line
        url = "ws://127.0.0.1:" + line.split("127.0.0.1:")[1].split()[0]
        handle = serve.get_deployment_handle("PolicyReplica", app_name=APP_NAME)
        yield handle, _client(url).metadata, url, proc
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        ray.shutdown()


def _client(url: str, key: str | None = KEY) -> WebsocketClientPolicy:
    return WebsocketClientPolicy(ClientConfig(url=url, api_key_env="", backoff_s=0.05,
                                              request_timeout_s=60.0), api_key=key)


def _obs(meta: dict, seed: int = 0) -> dict:
    from policy_server.server.schema import example_observation

    return example_observation(meta["observation_spec"], seed=seed)


def _replica_pids(handle, want: int, timeout_s: float) -> set[int]:
    """Distinct replica pids seen over up to ``timeout_s`` seconds (stops at ``want``)."""
    pids: set[int] = set()
    deadline = time.monotonic() + timeout_s
    while len(pids) < want and time.monotonic() < deadline:
        try:
            pids.add(handle.pid.remote().result(timeout_s=30))
        except Exception:  # a replica going away while asked
            time.sleep(0.2)
    return pids


def test_concurrent_clients_batched_and_same_protocol(fleet, checkpoint):
    handle, meta, url, _ = fleet
    assert meta["fleet"]["engine"] == "ray-serve" and meta["fleet"]["replicas"] == 2
    assert meta["fleet"]["max_batch"] == 8
    assert meta["server"]["auth"] is True and meta["action_spec"]["T"] == 10
    obs = _obs(meta)
    replies: list[dict] = []
    lock = threading.Lock()

    def work(i: int) -> None:
        with _client(url) as c:
            for _ in range(6):
                r = c.infer(obs)
                with lock:
                    replies.append(r)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert len(replies) == 24
    for r in replies:
        assert r["actions"].shape == (10, meta["action_spec"]["D"])
        assert np.isfinite(r["actions"]).all()
    assert len({r["fleet"]["replica"] for r in replies}) == 2, "both replicas answered"
    assert max(r["fleet"]["batch_size"] for r in replies) > 1, "Serve batched on a replica"
    # the single-process server's refusals, unchanged
    with pytest.raises(AuthError):
        _client(url, key="wrong").infer(obs)
    bad = dict(obs, state=np.zeros(3, np.float32))
    with pytest.raises(RemotePolicyError, match="state"):
        _client(url).infer(bad)


def test_replica_killed_mid_run_same_sessions_keep_answers(fleet, checkpoint):
    handle, meta, url, _ = fleet
    pids = _replica_pids(handle, 2, 60)
    assert len(pids) == 2
    obs = _obs(meta, seed=1)
    clients = [_client(url) for _ in range(3)]
    stop = threading.Event()
    killed = threading.Event()
    answers = {i: [0, 0] for i in range(3)}  # before, after the kill
    errors: list[BaseException] = []
    resent: list[int] = []

    def work(i: int) -> None:
        try:
            while not stop.is_set():
                r = clients[i].infer(obs)
                answers[i][1 if killed.is_set() else 0] += 1
                resent.append(r["fleet"]["resent"])
        except BaseException as exc:  # recorded: the test fails on any
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 60
    while min(a[0] for a in answers.values()) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    victim = sorted(pids)[0]
    os.kill(victim, signal.SIGKILL)
    killed.set()
    deadline = time.monotonic() + 60
    while min(a[1] for a in answers.values()) < 5 and time.monotonic() < deadline and not errors:
        time.sleep(0.05)
    stop.set()
    for t in threads:
        t.join(60)
    assert not errors, errors
    assert all(a[0] >= 2 and a[1] >= 5 for a in answers.values()), answers
    # the same connections throughout; a request the dead replica held is re-sent by the
    # front (fleet.resent; how many depends on timing: Serve may learn of the death first)
    assert all(c.reconnects == 0 for c in clients), (answers, sum(resent))
    assert all(n >= 0 for n in resent) and len(resent) == sum(map(sum, answers.values()))
    for c in clients:
        c.close()
    # Serve replaces the dead replica: two live replicas again, one of them new
    new = _replica_pids(handle, 2, 120)
    assert victim not in new
    deadline = time.monotonic() + 120
    while len(new) < 2 and time.monotonic() < deadline:
        new |= _replica_pids(handle, 2, 10) - {victim}
    assert len(new) == 2 and new != pids, (pids, new)


def test_autoscale_and_cli_argument_errors(capsys):
    assert parse_autoscale("1:4") == (1, 4)
    for bad in ("4:1", "x", "2", "-1:3", "0:0"):
        with pytest.raises(ValueError, match="MIN:MAX"):
            parse_autoscale(bad)
    opts = FleetOptions(autoscale=(1, 3), num_gpus_per_replica=1).deployment_options()
    assert opts["autoscaling_config"]["max_replicas"] == 3
    assert opts["ray_actor_options"]["num_gpus"] == 1 and "num_replicas" not in opts
    from hermite_vla_ros.cli.main import main

    run = ["serve", "--checkpoint", "x"]
    assert main(run + ["--replicas", "2"]) == 2
    assert "need --ray" in capsys.readouterr().err
    assert main(run + ["--ray", "--autoscale", "3:1"]) == 2
    assert "MIN:MAX" in capsys.readouterr().err
    assert main(run + ["--ray", "--replicas", "2"]) == 2  # checked before Ray starts
    assert "cannot load checkpoint 'x'" in capsys.readouterr().err


def test_cli_fleet_exits_cleanly_on_sigterm(fleet):
    """Last in the module: SIGTERM closes the front, deletes the Serve application (the Ray
    instance it joined stays up) and exits 0."""
    from ray import serve

    handle, meta, url, proc = fleet
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) == 0, proc.stderr.read()[-2000:]
    assert "hermite_vla_fleet" not in serve.status().applications
