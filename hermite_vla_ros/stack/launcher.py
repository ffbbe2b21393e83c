"""``hermite-vla stack``: start the nodes as processes (the way a launch file would), wait
until they are ready, run episodes, stop everything cleanly, return a summary.

Start order: recorder (so it is subscribed before anything is published), driver, policy,
executor. Stop order: executor, policy, driver, recorder (last, after the others' final
messages arrived). Every child gets ``ros_environment()`` (localhost discovery, the private
domain id, ROS_LOG_DIR) and runs in its own session; Ctrl-C (SIGINT) or SIGTERM reaches only
the launcher, which ends the running episode and stops the children (SIGINT, then SIGTERM,
then SIGKILL after ``run.shutdown_timeout_s`` each). :func:`preflight` checks what the nodes
will load before any is started; a node that still fails to start is named with its one-line
reason, and the others are stopped in order.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from hermite_vla_ros.config import ConfigError, StackConfig
from hermite_vla_ros.config_schema import error_line
from hermite_vla_ros.stack.episode import EpisodeRecord
from hermite_vla_ros.stack.launch_session import LaunchSession
from hermite_vla_ros.stack.processes import (
    START_ORDER, STOP_ORDER, ProcessGroup, node_command, node_overrides)
from hermite_vla_ros.stack.runner import StackError
from robot_drivers import registry as driver_registry


@dataclass
class StackOptions:
    """One ``hermite-vla stack`` invocation.

    Attributes:
        config_path: platform YAML (also the nodes' ``--params-file``).
        episodes: episodes to run (overrides ``run.episodes`` when set).
        duration_s: sim-time budget per episode (overrides ``run.episode_timeout_s``).
        bag: bag directory to create ("" = ``<recorder.bag_dir>/run_<UTC time>``; None with
            ``record=False`` = no recorder).
        record: start the recorder (``recorder.enabled`` unless overridden).
        log_dir: where the children's logs go.
        checkpoint: ``policy.checkpoint`` override passed to policy_node ("" = keep).
        stop_on_success: overrides ``run.stop_on_success`` when not None.
        domain_id: ROS_DOMAIN_ID for the children (None = from the environment / pid).
        foxglove_port: start ``foxglove_bridge_node`` serving the live topics on this port
            (None = no live view; 0 = any free port, named in its log).
        foxglove_host: the interface the live view binds.
    """

    config_path: str
    episodes: int | None = None
    duration_s: float | None = None
    bag: str = ""
    record: bool = True
    log_dir: str = ""
    checkpoint: str = ""
    stop_on_success: bool | None = None
    domain_id: int | None = None
    foxglove_port: int | None = None
    foxglove_host: str = "127.0.0.1"


@dataclass
class StackResult:
    """What a run produced."""

    episodes: list[EpisodeRecord] = field(default_factory=list)
    exit_codes: dict[str, int] = field(default_factory=dict)
    bag: str | None = None
    recorder: dict | None = None  # the recorder's final per-topic counts
    published: dict[str, int] = field(default_factory=dict)  # by the runner, per topic
    interrupted: bool = False
    error: str = ""
    escalated: dict[str, list[str]] = field(default_factory=dict)

    @property
    def clean_exit(self) -> bool:
        return bool(self.exit_codes) and all(c == 0 for c in self.exit_codes.values())

    def as_dict(self) -> dict:
        return {"episodes": [e.as_dict() for e in self.episodes], "exit_codes": self.exit_codes,
                "bag": self.bag, "recorder": self.recorder, "published": self.published,
                "interrupted": self.interrupted, "error": self.error, "escalated": self.escalated}


def preflight(cfg: StackConfig, opts: StackOptions, policy: bool = True) -> None:
    """Check, before any node starts, what the nodes will load: the params file through rcl's
    own parser (what each node's ``rclpy.init`` runs) and, when ``policy`` (a policy_node will
    run), the policy: with the ``local`` backend the checkpoint (``opts.checkpoint`` or
    ``policy.checkpoint``; "" = an untrained one created by policy_node, nothing to check),
    with the ``remote`` backend the server and its API key
    (:func:`~hermite_vla_ros.stack.policy_checks.check_remote_policy`); then the policy's
    chunk layout, cameras and object poses against ``cfg``. ``cfg`` is the params file
    already validated by :func:`hermite_vla_ros.config.load_config`.

    Raises:
        ConfigError: rcl cannot parse the params file.
        policy_server.checkpoint.CheckpointError: missing, incomplete or corrupt checkpoint.
        ValueError: a bad ``policy.device``, a policy whose chunk layout differs from
            ``cfg.chunk`` (both values named), a ``state`` policy on a driver without
            simulator object poses, or an unreachable / refusing policy server
            (``StartupError``).
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    ctx = rclpy.Context()
    try:
        rclpy.init(args=["--ros-args", "--params-file", str(opts.config_path)], context=ctx,
                   signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:  # rclpy's RCLError
        raise ConfigError(f"{opts.config_path}: not a valid ROS parameter file: {exc}") from None
    finally:
        rclpy.try_shutdown(context=ctx)
    if not policy:
        return
    from hermite_vla_ros.policy.backend import (check_checkpoint, check_policy_metadata,
                                                remote_client_config)
    from hermite_vla_ros.stack.policy_checks import check_object_poses, check_remote_policy

    checkpoint = opts.checkpoint or cfg.policy.checkpoint
    if cfg.policy.backend == "local" and checkpoint:
        metadata, where = check_checkpoint(cfg, checkpoint), f"checkpoint {checkpoint}"
    elif cfg.policy.backend == "remote":
        metadata = check_remote_policy(cfg)
        where = f"policy server {remote_client_config(cfg).url}"
        check_policy_metadata(metadata, cfg, where)
    else:
        return
    check_object_poses(cfg, metadata, where)


def run_stack(cfg: StackConfig, opts: StackOptions, log=print) -> StackResult:
    """Run the whole stack; returns a :class:`StackResult` (never leaves children behind)."""
    from hermite_vla_ros.stack.runner import StackRunner  # rclpy: imported on use (light --help)

    sim = driver_registry.entry(cfg.driver.backend).simulated
    episodes = opts.episodes or cfg.run.episodes
    duration = opts.duration_s or cfg.run.episode_timeout_s
    stop_on_success = cfg.run.stop_on_success if opts.stop_on_success is None else opts.stop_on_success
    record = opts.record and cfg.recorder.enabled
    stamp = time.strftime("%Y%m%d_%H%M%S", time.gmtime())
    bag = opts.bag or str(Path(cfg.recorder.bag_dir) / f"run_{stamp}")
    log_dir = Path(opts.log_dir or (Path(bag).parent / f"{Path(bag).name}_logs"))
    result = StackResult(bag=bag if record else None)
    launch = LaunchSession(opts.domain_id, log_dir, "stack", log,
                           "ending the episode and stopping nodes")
    env, group = launch.env, launch.group
    runner = StackRunner(cfg, use_sim_time=sim, context=launch.ctx)
    try:
        time.sleep(cfg.run.discovery_wait_s)
        others = sorted(set(runner.get_node_names()) - {"stack_runner"})
        clash = [n for n in others if n in START_ORDER]
        if clash:
            raise StackError(f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} already runs {clash} (another "
                             "stack on this machine shares the domain); choose another domain "
                             "with ROS_DOMAIN_ID=<1..100> or --domain-id auto")
        if others:
            log(f"[stack] note: other nodes on ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}: {others}")
        nodes = [n for n in START_ORDER if record or n != "recorder_node"]
        if opts.foxglove_port is not None:  # after the recorder, before anything publishes
            nodes.insert(int(record), "foxglove_bridge_node")
        for name in nodes:
            overrides = node_overrides(name, sim=sim, bag=bag, checkpoint=opts.checkpoint)
            if name == "foxglove_bridge_node":
                overrides.update(foxglove_host=opts.foxglove_host, foxglove_port=opts.foxglove_port)
                log(f"[stack] Foxglove live view: ws://{opts.foxglove_host}:{opts.foxglove_port}")
            group.start(name, node_command(name, opts.config_path, overrides))
            if name == "recorder_node":  # subscribed before anything else publishes
                _wait(lambda: "recorder_node" in runner.get_node_names(), group, 30.0, "recorder_node")
        log(f"[stack] started {', '.join(nodes)} (ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, logs in {log_dir})")
        missing = _wait_ready(runner, group, nodes, record, cfg.run.ready_timeout_s, launch)
        if missing:
            raise StackError("stack not ready after "
                             f"{cfg.run.ready_timeout_s:g} s; still missing: {missing}")
        time.sleep(cfg.run.settle_s)
        log(f"[stack] ready; running {episodes} episode(s) of up to {duration:g} s sim time")
        for i in range(episodes):
            if launch.stopped:
                break
            rec = runner.run_episode(i, duration, stop_on_success, lambda: launch.stopped or bool(group.exited()))
            result.episodes.append(rec)
            log(f"[stack] episode {i}: {'success' if rec.success else 'failure'}, "
                f"stages {rec.stages}/{rec.n_stages or '?'}, {rec.duration_s:.1f} s, {rec.chunks} chunks, "
                f"{len(rec.seam_stamps)} seams ({rec.reason})")
            died = group.exited()
            if died:
                raise StackError(f"node(s) exited during the episode: {died}; "
                                 + "; ".join(f"{n}: {group.last_line(n)}" for n in died))
            if rec.chunks == 0 and rec.reason != "interrupted":
                raise StackError(no_chunk_reason(i, rec.duration_s, runner.policy_problem))
    except StackError as exc:
        result.error = str(exc)
        log(f"[stack] error: {exc}")
    finally:
        result.interrupted = launch.stopped
        result.published = dict(runner.published)
        launch.close(runner, result, STOP_ORDER, cfg.run.shutdown_timeout_s, record)
    bad = {n: c for n, c in result.exit_codes.items() if c != 0}
    if bad:
        log(f"[stack] non-zero exit codes: {bad}; see {log_dir}/<node>.log")
    return result


def no_chunk_reason(index: int, duration_s: float, problem: str) -> str:
    """One line: episode ``index`` ran ``duration_s`` (s, stack clock) without a chunk, with
    policy_node's last warning or error on ``/diagnostics`` (e.g. an object pose that is
    never published) as the reason."""
    why = (f"policy_node reported: {error_line(problem)}" if problem
           else "policy_node reported no problem (check its log)")
    return (f"episode {index}: policy_node published no action chunk in {duration_s:.1f} s; "
            f"{why}")


def _raise_if_died(group: ProcessGroup) -> None:
    """StackError naming the first child that exited while the stack starts, with its exit
    code and its one-line reason (the last line of its log)."""
    died = group.exited()
    if died:
        name = next(iter(died))
        raise StackError(f"{name} failed to start (exit code {died[name]}): "
                         f"{error_line(group.last_line(name))}")


def _wait(pred, group: ProcessGroup, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        _raise_if_died(group)
        if time.monotonic() > end:
            raise StackError(f"{what} did not come up within {timeout_s:g} s")
        time.sleep(0.05)


def _wait_ready(runner, group: ProcessGroup, nodes: list[str], record: bool, timeout_s: float,
                launch: LaunchSession) -> list[str]:
    """Nodes still not ready after ``timeout_s`` (s) (empty: all ready); stops waiting when
    the launch is stopped, raises StackError when a child dies meanwhile."""
    end = time.monotonic() + timeout_s
    missing = runner.readiness(nodes, record)
    while missing and time.monotonic() < end and not launch.stopped:
        _raise_if_died(group)
        time.sleep(0.1)
        missing = runner.readiness(nodes, record)
    return missing
