"""Lean installs (setup.py's extras): a fresh virtual environment holding only what
``pip install .[server]`` would install serves a model with ``hermite-vla serve`` without ROS or
MuJoCo, and one holding only ``.[client]`` gets an answer from it without torch or ROS.

Offline and in seconds: each environment is ``python -m venv --without-pip`` plus the
distributions pip would resolve for the extra (its requirements and theirs, read from the
installed metadata), linked from this environment's site-packages, and the project source on
its path (as ``pip install -e . --no-deps`` would). A real ``pip install`` from the index would
download torch (hundreds of MB) for the server, so it is not run here.
"""
from __future__ import annotations

import importlib.metadata as md
import os
import re
import runpy
import socket
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parent.parent
pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]
ABSENT = {"client": ("torch", "rclpy", "mujoco", "yaml"), "server": ("rclpy", "mujoco", "ray")}
"""Extra -> modules its environment must not import."""


def extras() -> dict[str, list[str]]:
    """setup.py's ``extras_require`` (setup.py run with ``setup`` captured)."""
    import setuptools

    got: dict = {}
    real = setuptools.setup
    setuptools.setup = lambda **kw: got.update(kw)
    try:
        runpy.run_path(str(ROOT / "setup.py"), run_name="__main__")
    finally:
        setuptools.setup = real
    return got["extras_require"]


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def resolve(requirements: list[str]) -> dict[str, md.Distribution]:
    """The installed distributions ``requirements`` need, transitively (markers evaluated,
    requested extras followed), by normalised name."""
    out: dict[str, md.Distribution] = {}
    todo = [(Requirement(r), "") for r in requirements]
    while todo:
        req, extra = todo.pop()
        if req.marker and not req.marker.evaluate({"extra": extra}):
            continue
        dist = md.distribution(req.name)  # PackageNotFoundError: the extra names a missing one
        key = _norm(dist.metadata["Name"])
        wanted = [(key, e) for e in req.extras]
        if key in out and not wanted:
            continue
        out[key] = dist
        for r in dist.requires or []:
            for e in [""] + list(req.extras):
                todo.append((Requirement(r), e))
    return out


def make_env(tmp: Path, extra: str) -> Path:
    """A fresh venv with the distributions of ``extra`` linked in; returns its python."""
    env = tmp / f"venv_{extra}"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True)
    site = Path(subprocess.run([str(env / "bin" / "python"), "-c",
                                "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    ours = Path(sysconfig.get_paths()["purelib"])
    for dist in resolve(extras()[extra]).values():
        tops = {Path(str(f)).parts[0] for f in dist.files or [] if not str(f).startswith("..")}
        for top in tops:
            src = ours / top
            if src.exists() and not (site / top).exists():
                (site / top).symlink_to(src)
    (site / "hermite_vla_ros_source.pth").write_text(f"{ROOT}\n")
    return env / "bin" / "python"


def _absent(python: Path, modules: tuple[str, ...]) -> list[str]:
    code = ("import importlib.util, sys\n"
            f"print(','.join(m for m in {modules!r} if importlib.util.find_spec(m)))")
    out = subprocess.run([str(python), "-I", "-c", code], capture_output=True, text=True,
                         check=True, env={"PATH": os.environ["PATH"]}).stdout.strip()
    return [m for m in out.split(",") if m]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


CLIENT = """
import sys
import numpy as np
from policy_server.server.client import WebsocketClientPolicy
from policy_server.server.config import ClientConfig

client = WebsocketClientPolicy(ClientConfig(url=sys.argv[1], api_key_env=""))
spec = client.metadata["observation_spec"]  # shaped like the observation itself
obs = {"state": np.zeros(spec["state"]["shape"], np.float32),
       "images": {k: np.full(v["shape"], 127, np.uint8) for k, v in spec["images"].items()},
       "prompt": "pick up the cube"}
obs["state"][6::8] = 1.0  # identity quaternions
out = client.infer(obs)
print("ACTIONS", np.asarray(out["actions"]).shape)
client.close()
"""


def test_the_server_install_serves_a_client_install(tmp_path):
    from hermite_vla_ros.config import load_config
    from policy_server.checkpoint import create_untrained_checkpoint

    cfg = load_config("franka_sim")
    model = cfg.model.replace(image_size=(32, 32), d_model=32, expert_layers=1)
    ckpt = create_untrained_checkpoint(tmp_path / "ckpt", cfg.chunk, model, seed=0)
    t0 = time.monotonic()
    server_py, client_py = make_env(tmp_path, "server"), make_env(tmp_path, "client")
    build_s = time.monotonic() - t0
    assert _absent(server_py, ABSENT["server"]) == []
    assert _absent(client_py, ABSENT["client"]) == []
    port = _free_port()
    env = {"PATH": os.environ["PATH"], "HOME": str(tmp_path), "HERMITE_PROMPT_CACHE":
           os.environ.get("HERMITE_PROMPT_CACHE", str(tmp_path / "prompts"))}
    server = subprocess.Popen([str(server_py), "-m", "hermite_vla_ros.cli.main", "serve",
                               "--checkpoint", str(ckpt), "--port", str(port), "--host",
                               "127.0.0.1", "--device", "cpu"], cwd=tmp_path, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and server.poll() is None:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.5)
        assert server.poll() is None, f"serve exited {server.returncode}:\n{server.stdout.read()}"
        (tmp_path / "client.py").write_text(CLIENT)
        proc = subprocess.run([str(client_py), str(tmp_path / "client.py"),
                               f"ws://127.0.0.1:{port}"], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
        assert f"ACTIONS ({cfg.chunk.T}, {cfg.chunk.D})" in proc.stdout
    finally:
        server.terminate()
        server.wait(20)
    print(f"lean environments built in {build_s:.1f} s")
