"""The ROS stack's observation-to-chunk overhead, observation age and ``policy_node`` start-up.

``policy_node`` runs as its own process (as ``hermite-vla stack`` runs it), with an untrained
image checkpoint of the platform's model at 224x224 (two cameras, ~300 KB per observation),
the ``local`` backend, or the ``remote`` one against ``hermite-vla serve`` in a third process.
This process is the rest of the stack: a bench node publishes both cameras, the EE pose and the
gripper at the chunk rate (30 Hz) and sends ``/executor/chunk_request`` a random fraction of a
camera period after each chunk arrives. From ``policy_node``'s ``/diagnostics`` per chunk:
``e2e_ms - infer_ms`` (request received -> chunk published, minus the policy call: the
stack's own share), ``obs_age_ms`` when the chunk is published, and the observation's age when
the request is served (``obs_age_ms - e2e_ms``). Start-up: process start -> the node's
``/executor/chunk_request`` subscription seen (its last step), minus the weight loading the
node logs (``policy loaded in X s``), once with the prompt's embedding not yet cached with
the checkpoint (first run; an empty user prompt cache) and, with ``local_startups=2``, once
cached. ``hermite-vla bench`` passes ``local_startups=0``: one start with the user's prompt
cache and no start-up figures here; its ``startup`` section times both starts
(:mod:`hermite_vla_ros.bench.startup`).
Targets: overhead <= 2 ms p50 / 5 ms p99 (local); ready <= 3 s apart from the weights;
observation no older than one camera period plus inference when served.
"""
from __future__ import annotations

import array
import random
import re
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from hermite_vla_ros.bench.common import Figure, at_most, stats

PROMPT = "pick up the cube"
_LOADED = re.compile(r"policy loaded in ([0-9.]+) s \(text encoder ([0-9.]+) s\)")


def _image_msg(rgb: np.ndarray, stamp, frame: str):
    from sensor_msgs.msg import Image

    msg = Image(height=rgb.shape[0], width=rgb.shape[1], encoding="rgb8",
                step=rgb.shape[1] * 3)
    msg.header.stamp, msg.header.frame_id = stamp, frame
    msg.data = array.array("B", rgb.tobytes())  # array.array: no per-element check in rclpy
    return msg


class _BenchNode:
    """Sensors at ``rate_hz``, chunk requests after each chunk, ``/diagnostics`` collected."""

    def __init__(self, ctx, spec, cameras, size: int, rate_hz: float = 30.0) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, qos_profile_sensor_data
        from sensor_msgs.msg import Image
        from std_msgs.msg import Float64, Header
        from trajectory_msgs.msg import JointTrajectory

        from vla_contracts import topics as T

        self.node = Node("bench_stack", context=ctx)
        self.spec, self.rate_hz = spec, rate_hz
        n = self.node
        rng = np.random.default_rng(0)
        self.frames = {c: rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for c in cameras}
        self.img_pubs = {c: n.create_publisher(Image, T.camera_image(c), qos_profile_sensor_data)
                         for c in cameras}
        self.pose_pubs = {a: n.create_publisher(PoseStamped, T.ee_pose(a), qos_profile_sensor_data)
                          for a in spec.arms}
        self.grip_pubs = {a: n.create_publisher(Float64, T.gripper_state(a),
                                                qos_profile_sensor_data) for a in spec.arms}
        self.req_pub = n.create_publisher(Header, T.CHUNK_REQUEST, 10)
        self.Header, self.PoseStamped, self.Float64 = Header, PoseStamped, Float64
        self.rows: list[dict[str, float]] = []
        self.chunks = 0
        self.chunk_event = threading.Event()
        n.create_subscription(JointTrajectory, T.ACTION_CHUNK, self._chunk_cb, QoSProfile(depth=10))
        n.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self._diag_cb, 100)
        n.create_timer(1.0 / rate_hz, self._sensors)

    def _sensors(self) -> None:
        stamp = self.node.get_clock().now().to_msg()
        for c, pub in self.img_pubs.items():
            pub.publish(_image_msg(self.frames[c], stamp, c))
        for a in self.spec.arms:
            msg = self.PoseStamped()
            msg.header.stamp, msg.header.frame_id = stamp, "base"
            msg.pose.position.x, msg.pose.position.z, msg.pose.orientation.w = 0.45, 0.35, 1.0
            self.pose_pubs[a].publish(msg)
            self.grip_pubs[a].publish(self.Float64(data=0.0))

    def _chunk_cb(self, _msg) -> None:
        self.chunks += 1
        self.chunk_event.set()

    def _diag_cb(self, msg) -> None:
        for st in msg.status:
            if st.name != "policy_node":
                continue
            v = {kv.key: kv.value for kv in st.values}
            if "e2e_ms" in v:
                self.rows.append({k: float(v[k]) for k in ("e2e_ms", "infer_ms", "obs_age_ms",
                                                           "queue_ms")})

    def request(self) -> None:
        self.req_pub.publish(self.Header(stamp=self.node.get_clock().now().to_msg()))

    def ready(self) -> bool:
        from vla_contracts import topics as T

        return self.node.count_subscribers(T.CHUNK_REQUEST) > 0


def _checkpoint(config: str, root: Path, size: int) -> tuple[Any, Path]:
    from hermite_vla_ros.config import load_config
    from policy_server.checkpoint import create_untrained_checkpoint

    cfg = load_config(config)
    model = cfg.model.replace(image_size=(size, size), observation="images")
    return cfg, create_untrained_checkpoint(root / "ckpt", cfg.chunk, model, seed=0)


def _wait(pred, timeout_s: float, what: str, proc=None) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"{what}: the process exited with code {proc.returncode}")
        if time.monotonic() > end:
            raise TimeoutError(f"{what}: not within {timeout_s:g} s")
        time.sleep(0.005)


def _serve(group, ckpt: Path, config: str, port: int):
    import sys

    argv = [sys.executable, "-m", "hermite_vla_ros.cli.main", "serve", "--checkpoint",
            str(ckpt), "--config", config, "--port", str(port), "--api-key-env", ""]
    return group.start("policy_server", argv)


def run_backend(config: str, backend: str, requests: int, size: int = 224,
                timeout_s: float = 120.0, startups: int = 1,
                fresh_prompt_cache: bool = True) -> dict[str, Any]:
    """Start ``policy_node`` (``startups`` times, each a fresh process) with ``backend`` and
    serve ``requests`` chunk requests on the last; returns start-ups and per-chunk rows.
    ``fresh_prompt_cache``: an empty user prompt cache (the first start embeds the prompt)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from hermite_vla_ros.stack.domain import claim_free_domain
    from hermite_vla_ros.stack.processes import ProcessGroup, node_command
    from hermite_vla_ros.ros_env import ros_environment

    tmp = Path(tempfile.mkdtemp(prefix=f"hvr_bench_stack_{backend}_"))
    cfg, ckpt = _checkpoint(config, tmp, size)
    ctx, domain = claim_free_domain(range(120, 200), wait_s=0.5)
    env = ros_environment(domain_id=domain, log_dir=tmp / "ros")
    if fresh_prompt_cache:  # the first start embeds the prompt (what its label says)
        env["HERMITE_PROMPT_CACHE"] = str(tmp / "prompt_cache")
    group = ProcessGroup(env, tmp / "logs")
    bench = _BenchNode(ctx, cfg.chunk, tuple(cfg.model.cameras), size, cfg.chunk.rate_hz)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(bench.node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    overrides = {"policy.checkpoint": str(ckpt), "policy.default_instruction": PROMPT,
                 "policy.max_obs_age_s": 0.5, "policy.backend": backend}
    out: dict[str, Any] = {"backend": backend, "startups": [], "rows": []}
    try:
        if backend == "remote":
            port = random.randint(20000, 40000)
            srv = _serve(group, ckpt, config, port)
            overrides["policy.url"] = f"ws://127.0.0.1:{port}"
            _wait(lambda: "policy server on" in group.log_tail("policy_server", 50), timeout_s,
                  "hermite-vla serve", srv.proc)
        for i in range(startups):
            name = f"policy_node_{i}"
            t0 = time.perf_counter()
            child = group.start(name, node_command("policy_node", Path("config") / f"{config}.yaml"
                                                   if not Path(config).exists() else config,
                                                   overrides))
            _wait(bench.ready, timeout_s, "policy_node ready", child.proc)
            ready_s = time.perf_counter() - t0
            time.sleep(0.2)
            m = _LOADED.search(group.log_tail(name, 200))
            out["startups"].append({"ready_s": ready_s,
                                    "policy_s": float(m.group(1)) if m else float("nan"),
                                    "text_s": float(m.group(2)) if m else float("nan")})
            if i + 1 < startups:
                group.stop(name, 10.0)
                _wait(lambda: not bench.ready(), 10.0, "policy_node gone")
        rng = np.random.default_rng(1)
        period = 1.0 / cfg.chunk.rate_hz
        bench.rows.clear()
        for k in range(requests + 2):  # the first two are warm-up
            bench.chunk_event.clear()
            bench.request()
            if not bench.chunk_event.wait(30.0):
                raise TimeoutError(f"{backend}: no chunk within 30 s of request {k}")
            time.sleep(rng.uniform(0.0, period))
        time.sleep(0.3)
        out["rows"] = bench.rows[2:]
    finally:
        group.stop_all([n for n in group.children], 10.0)
        ex.shutdown()
        bench.node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def measure(config: str = "franka_sim", requests: int = 40, backends=("local", "remote"),
            size: int = 224, local_startups: int = 2) -> tuple[dict[str, Any], list[Figure]]:
    """Overhead, observation age and start-up per backend (``local_startups`` fresh
    ``policy_node`` processes for the local one, the last serving; 0: one start, no start-up
    figures); (raw, figures)."""
    raw: dict[str, Any] = {}
    figs: list[Figure] = []
    period_ms = 1e3 / 30.0
    for backend in backends:
        try:
            r = run_backend(config, backend, requests, size,
                            startups=max(local_startups, 1) if backend == "local" else 1,
                            fresh_prompt_cache=local_startups > 0)
        except (RuntimeError, TimeoutError, OSError) as exc:
            figs.append(Figure("stack", f"{backend}: not measured", float("nan"), "ms",
                               note=str(exc)[:200]))
            continue
        raw[backend] = r
        rows = r["rows"]
        over = stats([x["e2e_ms"] - x["infer_ms"] for x in rows])
        infer = stats([x["infer_ms"] for x in rows])
        served_age = stats([x["obs_age_ms"] - x["e2e_ms"] for x in rows])
        age = stats([x["obs_age_ms"] for x in rows])
        local = backend == "local"
        figs += [
            Figure("stack", f"{backend}: request-to-publish - infer, p50", over["p50"], "ms",
                   "floor: copy of 300 KB (tens of us)", "<= 2 ms" if local else "",
                   at_most(over["p50"], 2.0) if local else None, f"n={over['n']}"),
            Figure("stack", f"{backend}: request-to-publish - infer, p99", over["p99"], "ms", "",
                   "<= 5 ms" if local else "", at_most(over["p99"], 5.0) if local else None),
            Figure("stack", f"{backend}: infer (policy call), p50", infer["p50"], "ms",
                   note="remote: the whole client call" if not local else ""),
            Figure("stack", f"{backend}: observation age when served, p99", served_age["p99"],
                   "ms", f"camera period {period_ms:.1f} ms",
                   f"<= {period_ms:.1f} ms + inference" if local else "",
                   at_most(served_age["p99"], period_ms) if local else None,
                   f"median {served_age['p50']:.1f} ms"),
            Figure("stack", f"{backend}: observation age at publish, p50", age["p50"], "ms"),
        ]
        if local_startups > 0 or backend != "local":
            figs += startup_figures(backend, r["startups"])
    return raw, figs


def startup_figures(backend: str, startups: list[dict[str, float]]) -> list[Figure]:
    """``ready`` and ``ready - weights`` (s) per start-up of :func:`run_backend`; the first of
    several local ones ran with the prompt not yet cached with the checkpoint."""
    figs = []
    for i, s in enumerate(startups):
        label = "first start (prompt not cached)" if i == 0 and len(startups) > 1 \
            else "start (prompt cached)" if backend == "local" else "start"
        # create_policy minus the text encoder: torch import, checkpoint load, warm-up
        weights = s["policy_s"] - s["text_s"]
        rest = s["ready_s"] - weights
        figs.append(Figure("startup", f"policy_node {backend} {label}: ready", s["ready_s"],
                           "s", "11-16 s before the start-up work (docs/performance.md)"))
        figs.append(Figure("startup", f"policy_node {backend} {label}: ready - weights",
                           rest, "s", "", "<= 3 s", at_most(rest, 3.0),
                           f"weights (torch import + load + warm-up) {weights:.2f} s; text encoder "
                           f"{s['text_s']:.2f} s"))
    return figs
