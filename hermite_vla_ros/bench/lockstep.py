"""Lock-step tick rate: driver_node (MuJoCo stand-in, unpaced) and chunk_executor_node, as
separate processes (as ``hermite-vla stack`` runs them) and in one process (as the in-process
node tests run them: one ``MultiThreadedExecutor`` with 2 threads; also a single-threaded
executor, and one executor thread per node).

Every mode: the platform YAML with ``driver.real_time_factor: 0`` (as fast as commands
arrive), ``driver.lockstep_wait_s: 2`` (a tick steps on its command, never on the timeout)
and the cameras as in the test configs (one 32x24 camera at 2 Hz). Measured: lock-step ticks
released per wall second over ``seconds`` after a warm-up, from the driver's
``lockstep_released`` (its ``/diagnostics`` for processes, the node attribute in-process).
The executor holds the measured pose (never started): the per-tick work is the executor's
tick, the command round trip and one physics step.
"""
from __future__ import annotations

import dataclasses
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from hermite_vla_ros.bench.common import Figure

WARMUP_S = 3.0


def _cfg(config: str):
    from hermite_vla_ros.config import load_config

    cfg = load_config(config)
    mj = dataclasses.replace(cfg.driver.mujoco, cameras=cfg.driver.mujoco.cameras[:1],
                             camera_width=32, camera_height=24, camera_hz=2.0)
    drv = dataclasses.replace(cfg.driver, mujoco=mj, real_time_factor=0.0, lockstep_wait_s=2.0)
    ex = dataclasses.replace(cfg.executor, autostart=False)
    return dataclasses.replace(cfg, driver=drv, executor=ex)


def _rate(released, seconds: float, timeout_s: float = 120.0) -> float:
    """Ticks per wall second of the counter ``released()`` over ``seconds`` once it moves."""
    end = time.monotonic() + timeout_s
    while released() < 5:
        if time.monotonic() > end:
            raise TimeoutError("lock-step ticks did not start")
        time.sleep(0.05)
    time.sleep(WARMUP_S)
    n0, t0 = released(), time.monotonic()
    time.sleep(seconds)
    return (released() - n0) / (time.monotonic() - t0)


def in_process(config: str, seconds: float, mode: str) -> float:
    """Ticks/s with both nodes in this process; ``mode``: ``multi2`` (one
    MultiThreadedExecutor, 2 threads: the test fixture's default), ``single`` (one
    SingleThreadedExecutor), ``per_node`` (a SingleThreadedExecutor thread per node)."""
    import rclpy
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from hermite_vla_ros.config import flat_parameters
    from hermite_vla_ros.nodes.chunk_executor_node import ChunkExecutorNode
    from hermite_vla_ros.nodes.driver_node import DriverNode
    from hermite_vla_ros.stack.domain import claim_free_domain

    cfg = _cfg(config)
    params = [Parameter(k, value=list(v) if isinstance(v, tuple) else v)
              for k, v in flat_parameters(cfg).items()]
    ctx, _ = claim_free_domain(range(120, 200), wait_s=0.5)
    driver = DriverNode(context=ctx, parameter_overrides=params)
    executor_node = ChunkExecutorNode(context=ctx, parameter_overrides=params + [
        Parameter("use_sim_time", value=True)])
    nodes = [driver, executor_node]
    if mode == "multi2":
        executors = [MultiThreadedExecutor(num_threads=2, context=ctx)]
        groups = [nodes]
    elif mode == "single":
        executors, groups = [SingleThreadedExecutor(context=ctx)], [nodes]
    elif mode == "per_node":
        executors = [SingleThreadedExecutor(context=ctx) for _ in nodes]
        groups = [[n] for n in nodes]
    else:
        raise ValueError(f"unknown mode {mode!r}; choose multi2, single or per_node")
    threads = []
    for ex, group in zip(executors, groups):
        for n in group:
            ex.add_node(n)
        threads.append(threading.Thread(target=ex.spin, daemon=True))
        threads[-1].start()
    try:
        return _rate(lambda: driver.gate_released, seconds)
    finally:
        driver.close()
        for ex in executors:
            ex.shutdown()
        for t in threads:
            t.join(timeout=5.0)
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def separate_processes(config: str, seconds: float) -> float:
    """Ticks/s with driver_node and chunk_executor_node as two processes (the stack's argv)."""
    import rclpy
    import yaml
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from hermite_vla_ros.config import flat_parameters
    from hermite_vla_ros.ros_env import ros_environment
    from hermite_vla_ros.stack.domain import claim_free_domain
    from hermite_vla_ros.stack.processes import ProcessGroup, node_command, node_overrides
    from vla_contracts import topics as T

    tmp = Path(tempfile.mkdtemp(prefix="hvr_bench_lockstep_"))
    params = {k: list(v) if isinstance(v, tuple) else v
              for k, v in flat_parameters(_cfg(config)).items()}
    yaml_path = tmp / "params.yaml"
    yaml_path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    ctx, domain = claim_free_domain(range(120, 200), wait_s=0.5)
    group = ProcessGroup(ros_environment(domain_id=domain, log_dir=tmp / "ros"), tmp / "logs")
    node = rclpy.create_node("bench_lockstep", context=ctx)
    released = [0]

    def on_diag(msg) -> None:
        for st in msg.status:
            for kv in st.values:
                if kv.key == "lockstep_released":
                    released[0] = int(kv.value)

    node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, on_diag, 50)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    try:
        for name in ("driver_node", "chunk_executor_node"):
            group.start(name, node_command(name, yaml_path,
                                           node_overrides(name, sim=True, bag="")))
        return _rate(lambda: released[0], seconds)
    finally:
        group.stop_all(["chunk_executor_node", "driver_node"], 10.0)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        shutil.rmtree(tmp, ignore_errors=True)


def measure(config: str = "franka_sim", seconds: float = 10.0,
            modes: tuple[str, ...] = ("processes", "multi2", "single", "per_node")
            ) -> tuple[dict[str, Any], list[Figure]]:
    """Lock-step ticks per second per mode; (raw, figures)."""
    raw: dict[str, Any] = {}
    figs: list[Figure] = []
    names = {"processes": "separate processes", "multi2": "in-process, MultiThreadedExecutor(2)",
             "single": "in-process, SingleThreadedExecutor",
             "per_node": "in-process, one executor thread per node"}
    for mode in modes:
        try:
            rate = (separate_processes(config, seconds) if mode == "processes"
                    else in_process(config, seconds, mode))
        except (RuntimeError, TimeoutError, OSError) as exc:
            figs.append(Figure("lockstep", f"{names[mode]}: not measured", float("nan"),
                               "ticks/s", note=str(exc)[:200]))
            continue
        raw[mode] = rate
        figs.append(Figure("lockstep", f"driver + executor, {names[mode]}", rate, "ticks/s",
                           note="unpaced lock-step, 30 Hz control period"))
    return raw, figs
