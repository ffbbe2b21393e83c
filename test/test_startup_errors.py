"""Start-up errors: ``hermite-vla stack`` checks the checkpoint and the configuration before
starting any node and fails with one line; every node fails on a bad parameter file with
one line; when a node fails to start, the launcher stops the others cleanly and names the
failed node and its reason. Everything runs as real processes (the venv python, the ROS
environment of the fixtures, a probed-free private domain)."""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hermite_vla_ros.config import CONFIG_DIR, load_config
from hermite_vla_ros.ros_env import ros_environment

ROOT = Path(__file__).resolve().parent.parent
BUNDLED = ROOT / "models" / "franka_sim_state_ch"
QUICK_S = 45.0  # generous for a loaded 2-core CI box; starting the nodes alone takes longer
pytestmark = pytest.mark.timeout(300)


def _env(domain: int, tmp: Path) -> dict[str, str]:
    env = ros_environment(domain_id=domain, log_dir=tmp / "ros", base=dict(os.environ))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


def _stack(tmp: Path, domain: int, *args: str, timeout: float = 200.0):
    """Run ``hermite-vla stack`` in ``tmp``; returns (returncode, stdout, stderr, seconds)."""
    cmd = [sys.executable, "-m", "hermite_vla_ros.cli.main", "stack", "--no-report",
           "--bag", str(tmp / "bag"), "--log-dir", str(tmp / "logs"), *args]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, env=_env(domain, tmp), cwd=tmp, capture_output=True, text=True,
                          timeout=timeout)
    return proc.returncode, proc.stdout, proc.stderr, time.monotonic() - t0


def _assert_refused(tmp: Path, rc: int, out: str, err: str, seconds: float, *needles: str) -> None:
    assert rc != 0, out + err
    assert "Traceback" not in out + err, err
    lines = err.strip().splitlines()
    assert lines, f"nothing on stderr; stdout:\n{out}"
    for needle in needles:
        assert needle in lines[-1], f"{needle!r} not in the last stderr line {lines[-1]!r}"
    assert not (tmp / "logs").exists(), f"node logs were written: {sorted((tmp / 'logs').iterdir())}"
    assert not (tmp / "bag").exists(), "a bag was created"
    assert seconds < QUICK_S, f"took {seconds:.1f} s"


@pytest.fixture(scope="module")
def mismatched_checkpoint(tmp_path_factory) -> Path:
    """A valid checkpoint whose chunks are T=40 (the franka_sim platform needs T=50)."""
    from policy_server.checkpoint import create_untrained_checkpoint

    cfg = load_config("franka_sim")
    spec = dataclasses.replace(cfg.chunk, T=40)
    return create_untrained_checkpoint(tmp_path_factory.mktemp("ckpt") / "t40", spec, cfg.model)


def _corrupt_copy(tmp: Path, name: str, data: bytes) -> Path:
    dst = tmp / "corrupt_ckpt"
    shutil.copytree(BUNDLED, dst)
    (dst / name).write_bytes(data)
    return dst


@pytest.mark.parametrize("case", ["missing_dir", "no_model_files", "layout", "corrupt_weights",
                                  "corrupt_config"])
def test_stack_refuses_a_bad_checkpoint_before_starting_nodes(case, tmp_path, ros_domain,
                                                               mismatched_checkpoint):
    if case == "missing_dir":
        ckpt, needles = tmp_path / "no_such_ckpt", ("no_such_ckpt", "is not a directory", "config.json")
    elif case == "no_model_files":
        (tmp_path / "empty_ckpt").mkdir()
        ckpt, needles = tmp_path / "empty_ckpt", ("empty_ckpt", "lacks config.json")
    elif case == "layout":
        ckpt, needles = mismatched_checkpoint, ("'T': 40", "'T': 50", "chunk section")
    elif case == "corrupt_weights":
        data = (BUNDLED / "model.safetensors").read_bytes()[:1000]
        ckpt, needles = _corrupt_copy(tmp_path, "model.safetensors", data), ("corrupt safetensors",)
    else:
        ckpt, needles = _corrupt_copy(tmp_path, "config.json", b"{not json"), ("not valid JSON",)
    rc, out, err, s = _stack(tmp_path, ros_domain[1], "--config", "franka_sim",
                             "--checkpoint", str(ckpt))
    _assert_refused(tmp_path, rc, out, err, s, *needles)


def _params(tmp: Path, body: str) -> Path:
    path = tmp / "platform.yaml"
    path.write_text("/**:\n  ros__parameters:\n" + body)
    return path


@pytest.fixture(scope="module")
def nan_checkpoint(tmp_path_factory) -> Path:
    """The bundled checkpoint with one NaN in one weight tensor."""
    import torch
    from safetensors.torch import load_file, save_file

    dst = tmp_path_factory.mktemp("nan") / "nan_ckpt"
    shutil.copytree(BUNDLED, dst)
    weights = load_file(dst / "model.safetensors")
    weights["encoder.state_mlp.mlp.0.weight"][0, 0] = torch.nan
    save_file(weights, dst / "model.safetensors", metadata={"format": "hermite-vla-checkpoint"})
    return dst


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("case", ["nan_weights", "chunk_K", "chunk_rate", "franka_state",
                                  "ros2_control_state", "unpublished_object"])
def test_stack_refuses_a_policy_that_does_not_fit_the_platform(case, tmp_path, ros_domain,
                                                               nan_checkpoint):
    """NaN weights are named as such; a chunk field the config and the checkpoint disagree
    on is named with both values; a state checkpoint (privileged simulator object poses)
    on a driver that does not publish them is refused naming the topics."""
    ckpt, body = BUNDLED, ""
    if case == "nan_weights":
        ckpt = nan_checkpoint
        needles = ("model.safetensors", "'encoder.state_mlp.mlp.0.weight'", "NaN")
    elif case == "chunk_K":
        body, needles = "    chunk: {K: 7}\n", ("chunk.K = 2 in the policy but 7 in the config",)
    elif case == "chunk_rate":
        body = "    chunk: {rate_hz: 15.0}\n    driver: {mujoco: {control_hz: 15.0}}\n"
        needles = ("chunk.rate_hz = 30.0 in the policy but 15.0 in the config",)
    elif case in ("franka_state", "ros2_control_state"):
        backend = case.removesuffix("_state")
        body = f"    driver: {{backend: {backend}}}\n"
        needles = ("/sim/objects/pot/pose", "/sim/objects/block/pose", f"{backend!r}",
                   "does not publish")
    else:
        body = "    policy: {objects: [pot, lid, mug]}\n"
        needles = ("/sim/objects/mug/pose", "never publishes")
    cfg = _params(tmp_path, body) if body else "franka_sim"
    rc, out, err, s = _stack(tmp_path, ros_domain[1], "--config", str(cfg), "--checkpoint",
                             str(ckpt))
    _assert_refused(tmp_path, rc, out, err, s, *needles)


def _remote_params(tmp: Path, url: str) -> Path:
    return _params(tmp, f"    policy: {{backend: remote, url: '{url}'}}\n"
                        "    server: {client: {connect_retries: 1, api_key_env: HVR_TEST_KEY}}\n")


def test_stack_refuses_an_unreachable_policy_server(tmp_path, ros_domain):
    url = f"ws://127.0.0.1:{_free_port()}"
    params = _remote_params(tmp_path, url)
    rc, out, err, s = _stack(tmp_path, ros_domain[1], "--config", str(params))
    _assert_refused(tmp_path, rc, out, err, s, f"policy server {url}", "no policy server")


def test_stack_refuses_a_wrong_api_key_before_starting_nodes(tmp_path, ros_domain, monkeypatch):
    from policy_server.local_policy import LocalPolicy
    from policy_server.server.config import ServerConfig
    from policy_server.server.server import ServerThread

    policy = LocalPolicy.from_checkpoint(BUNDLED, warmup=False)
    with ServerThread(policy, ServerConfig(port=0), api_key="the-right-key") as srv:
        monkeypatch.setenv("HVR_TEST_KEY", "a-wrong-key")
        rc, out, err, s = _stack(tmp_path, ros_domain[1], "--config",
                                 str(_remote_params(tmp_path, srv.url)))
    _assert_refused(tmp_path, rc, out, err, s, f"policy server {srv.url}", "API key refused",
                    "$HVR_TEST_KEY")


def test_checkpoint_lookup_never_raises_without_a_ros_environment(tmp_path, monkeypatch):
    """Outside the checkout and without a sourced install (no AMENT_PREFIX_PATH), a bundled
    relative checkpoint is found in the source tree and a missing one is returned as given
    (for the loader's one-line error); ament's OSError never escapes."""
    from hermite_vla_ros.policy.backend import resolve_checkpoint

    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    monkeypatch.chdir(tmp_path)
    assert resolve_checkpoint("models/franka_sim_state_ch") == BUNDLED
    assert resolve_checkpoint("models/no_such_ckpt") == Path("models/no_such_ckpt")


def test_stack_outside_the_checkout_without_ament_fails_in_one_line(tmp_path, ros_domain):
    env = _env(ros_domain[1], tmp_path)
    env.pop("AMENT_PREFIX_PATH", None)
    cmd = [sys.executable, "-m", "hermite_vla_ros.cli.main", "stack", "--no-report",
           "--bag", str(tmp_path / "bag"), "--log-dir", str(tmp_path / "logs"),
           "--config", "franka_sim", "--checkpoint", "models/no_such_ckpt"]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=200)
    _assert_refused(tmp_path, proc.returncode, proc.stdout, proc.stderr, time.monotonic() - t0,
                    "models/no_such_ckpt", "is not a directory")


@pytest.mark.parametrize("case", ["unknown_key", "bad_value", "missing_file", "not_yaml",
                                  "ros_mixed_list", "box"])
def test_stack_refuses_a_bad_config_before_starting_nodes(case, tmp_path, ros_domain):
    if case == "unknown_key":
        cfg, needles = _params(tmp_path, "    executor: {no_such_key: 1}\n"), ("unknown key(s) ['no_such_key']", "known keys")
    elif case == "bad_value":
        cfg, needles = _params(tmp_path, "    chunk: {T: -5}\n"), ("chunk.T must be >= 2",)
    elif case == "missing_file":
        cfg, needles = tmp_path / "nowhere.yaml", ("nowhere.yaml", "not found", "bundled platforms")
    elif case == "not_yaml":
        cfg, needles = _params(tmp_path, "    chunk: {T: [1\n"), ("not valid YAML",)
    elif case == "ros_mixed_list":  # YAML and our schema accept it; the ROS parser does not
        src = (CONFIG_DIR / "franka_sim.yaml").read_text()
        text = src.replace("max_velocity: [1.0, 1.0,", "max_velocity: [1, 1.0,")
        assert text != src
        cfg = tmp_path / "platform.yaml"
        cfg.write_text(text)
        needles = ("platform.yaml", "Sequence should be of same type")
    else:
        cfg = _params(tmp_path, "    executor: {workspace_max: [0.9, 0.9, 1.2]}\n")
        needles = ("executor.workspace_max.z", "driver.workspace_max.z")
    rc, out, err, s = _stack(tmp_path, ros_domain[1], "--config", str(cfg),
                             "--checkpoint", str(BUNDLED))
    _assert_refused(tmp_path, rc, out, err, s, *needles)


NODES = ["driver_node", "policy_node", "chunk_executor_node", "recorder_node"]


def _node(name: str, params: Path, tmp: Path, domain: int) -> tuple[int, str]:
    cmd = [sys.executable, "-m", f"hermite_vla_ros.nodes.{name}", "--ros-args",
           "--params-file", str(params)]
    proc = subprocess.run(cmd, env=_env(domain, tmp), cwd=tmp, capture_output=True, text=True,
                          timeout=120)
    return proc.returncode, (proc.stdout + proc.stderr).strip()


@pytest.mark.parametrize("name", NODES)
def test_every_node_fails_on_a_bad_parameter_file_with_one_line(name, tmp_path, ros_domain):
    params = _params(tmp_path, "    executor: {no_such_key: 1}\n")
    rc, out = _node(name, params, tmp_path, ros_domain[1])
    assert rc != 0, out
    assert "Traceback" not in out, out
    assert len(out.splitlines()) == 1, out
    assert out.startswith(f"{name}: ") and "unknown key(s) ['no_such_key']" in out, out


@pytest.mark.parametrize("body, needle", [
    (None, "Error opening YAML file"),                              # no such file
    ("    chunk: {arms: [arm, 1]}\n", "Sequence should be of same type"),  # the ROS parser
])
def test_a_node_fails_on_an_unparsable_parameter_file_with_one_line(body, needle, tmp_path,
                                                                    ros_domain):
    params = tmp_path / "absent.yaml" if body is None else _params(tmp_path, body)
    rc, out = _node("chunk_executor_node", params, tmp_path, ros_domain[1])
    assert rc != 0, out
    assert "Traceback" not in out, out
    # rcl logs its own "[ERROR] [...] [rcl]: Failed to parse global arguments" first; ours is
    # the one line after it
    *rcl_log, last = out.splitlines()
    assert all(line.startswith("[ERROR] ") and "[rcl]" in line for line in rcl_log), out
    assert last.startswith("chunk_executor_node: bad ROS arguments: ") and needle in last, out


LAUNCH = """
import json, sys
from hermite_vla_ros.config import load_config
from hermite_vla_ros.stack.launcher import StackOptions, run_stack
path, ckpt, bag, logs, extra = sys.argv[1:6]
opts = StackOptions(config_path=path, checkpoint=ckpt, bag=bag, log_dir=logs, episodes=1,
                    **json.loads(extra))
result = run_stack(load_config(path), opts, log=lambda line: None)
print("RESULT " + json.dumps(result.as_dict()))
"""


def _launch(tmp_path: Path, domain: int, config: Path, checkpoint: Path, **options) -> dict:
    """Run the stack launcher alone (no CLI pre-check) in a child process for one episode
    (``options``: more :class:`StackOptions` fields); returns its result as a dict."""
    cmd = [sys.executable, "-c", LAUNCH, str(config), str(checkpoint), str(tmp_path / "bag"),
           str(tmp_path / "logs"), json.dumps(options)]
    proc = subprocess.run(cmd, env=_env(domain, tmp_path), cwd=tmp_path,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line.removeprefix("RESULT "))


def _live_children(ros_log_dir: Path) -> list[int]:
    """pids of live processes started with ``ROS_LOG_DIR=<ros_log_dir>`` (the stack's nodes)."""
    want = f"ROS_LOG_DIR={ros_log_dir}".encode()
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            if want in (proc / "environ").read_bytes().split(b"\0"):
                pids.append(int(proc.name))
        except OSError:
            continue
    return pids


def test_a_node_that_fails_to_start_stops_the_others_cleanly(tmp_path, ros_domain):
    """The launcher itself (no CLI pre-check): policy_node cannot load its checkpoint."""
    logs = tmp_path / "logs"
    result = _launch(tmp_path, ros_domain[1], CONFIG_DIR / "franka_sim.yaml",
                     tmp_path / "no_such_ckpt")
    error = result["error"]
    assert "\n" not in error and "Traceback" not in error, error
    assert error.startswith("policy_node failed to start (exit code 1): "), error
    assert "no_such_ckpt is not a directory" in error, error
    codes = result["exit_codes"]
    assert codes.pop("policy_node") == 1, result
    assert codes and all(c == 0 for c in codes.values()), result  # the others stopped cleanly
    assert result["escalated"] == {}, result  # SIGINT sufficed: no SIGTERM / SIGKILL
    assert _live_children(tmp_path / "ros") == []
    for name in codes:  # a clean stop: no traceback in any other node (e.g. take_message)
        text = (logs / f"{name}.log").read_text(errors="replace")
        assert "Traceback" not in text, f"{name}:\n{text}"


def test_an_object_pose_never_published_is_an_error_not_a_quiet_failure(tmp_path, ros_domain):
    """The launcher itself (no CLI pre-check, which refuses this config): policy_node waits
    for /sim/objects/mug/pose, which nobody publishes. The run must end with one line naming
    the reason, not as an ordinary failed episode with 0 chunks."""
    params = _params(tmp_path, "    policy: {objects: [pot, lid, mug]}\n"
                               "    run: {episode_timeout_s: 3.0}\n")
    result = _launch(tmp_path, ros_domain[1], params, BUNDLED, duration_s=3.0, record=False)
    error = result["error"]
    assert "\n" not in error, error
    assert error.startswith("episode 0: policy_node published no action chunk"), result
    assert "object mug pose: nothing received yet" in error, error
    assert [e["chunks"] for e in result["episodes"]] == [0], result
