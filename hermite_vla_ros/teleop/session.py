"""``hermite-vla record-demos``: driver, executor, recorder and teleop_node as processes, and
a session node that turns the demonstrator's keys into recorded episodes. ROS shell.

Nodes start like ``hermite-vla stack`` starts them (:mod:`hermite_vla_ros.stack.launcher`:
same environment, params file, overrides, readiness checks, stop order), with teleop_node in
place of policy_node; teleop_node starts last, once the others are ready. The session is a
:class:`~hermite_vla_ros.stack.runner.StackRunner` (the same scene reset, services and event
publishing as ``stack``) that listens to ``/teleop/event``:

- ``start``: reset the scene (simulated: teleport to a new scene; real arm: move home), then
  ``/instruction`` (``--instruction``, else ``run.instruction``, else the scene's),
  ``/episode "start <n>"`` and ``/executor/start``;
- ``success`` / ``discard``: ``/executor/stop`` and ``/episode "end <n> success stages=<k>"`` or
  ``"end <n> discard stages=<k>"`` (a discarded episode stays in the bag but training and
  export-lerobot leave it out);
- ``quit`` (or teleop_node ending, or ``--episodes`` kept episodes recorded, or Ctrl-C): an
  open episode is discarded, the nodes are stopped.
"""
from __future__ import annotations

import queue
import time
from dataclasses import dataclass, field
from pathlib import Path

from std_msgs.msg import String

from vla_contracts import topics as T
from hermite_vla_ros.config import StackConfig
from hermite_vla_ros.stack.episode import EpisodeRecord
from hermite_vla_ros.stack.launch_session import LaunchSession
from hermite_vla_ros.stack.launcher import StackResult, _wait, _wait_ready
from hermite_vla_ros.stack.processes import node_command, node_overrides
from hermite_vla_ros.stack.runner import StackError, StackRunner
from robot_drivers import registry as driver_registry

DEMO_START_ORDER = ["recorder_node", "driver_node", "chunk_executor_node", "teleop_node"]
DEMO_STOP_ORDER = ["teleop_node", "chunk_executor_node", "driver_node", "recorder_node"]


@dataclass
class DemoOptions:
    """One ``hermite-vla record-demos`` invocation.

    Attributes:
        config_path: platform YAML (the nodes' ``--params-file``).
        bag: bag directory to create.
        teleop: ``teleop.*`` overrides for teleop_node (``device``, ``max_speed_m_s``, ...).
        instruction: the episodes' instruction ("" = ``run.instruction`` or the scene's).
        episodes: stop after this many kept (success) episodes (0 = until quit).
        execute_steps: ``chunk.W`` for the executor (steps run per teleop chunk: the
            device's latency is about this many chunk periods; 0 = the config's ``chunk.W``).
        log_dir: the children's logs ("" = ``<bag>_logs``).
        domain_id: ROS_DOMAIN_ID for the children (None = from the environment / pid).
    """

    config_path: str
    bag: str
    teleop: dict[str, object] = field(default_factory=dict)
    instruction: str = ""
    episodes: int = 0
    execute_steps: int = 5
    log_dir: str = ""
    domain_id: int | None = None


class DemoSession(StackRunner):
    """The launcher's runner node driven by ``/teleop/event`` instead of a timer."""

    def __init__(self, cfg: StackConfig, use_sim_time: bool, instruction: str, context=None) -> None:
        super().__init__(cfg, use_sim_time, context=context)
        self.instruction = instruction
        self.events: queue.Queue[str] = queue.Queue()
        self.create_subscription(String, T.TELEOP_EVENT, lambda m: self.events.put(m.data), 10)
        self.records: list[EpisodeRecord] = []

    def begin(self, index: int, log) -> EpisodeRecord:
        """Reset the scene and open episode ``index``."""
        scene = self.reset_scene()
        instruction = self.instruction or self.cfg.run.instruction or scene
        if not instruction:
            raise StackError("no instruction: pass --instruction (real hardware has no scene "
                             "to give one) or set run.instruction")
        self.publish(T.INSTRUCTION, instruction)
        with self._lock:
            self.episode = rec = EpisodeRecord(index, instruction, self.now())
        self.publish(T.EPISODE, f"start {index}")
        self.call(T.EXECUTOR_START)
        log(f"[record-demos] episode {index} started: {instruction!r}")
        return rec

    def end(self, rec: EpisodeRecord, outcome: str, log) -> None:
        """Close ``rec`` with ``outcome`` ``success`` or ``discard``."""
        self.call(T.EXECUTOR_STOP)
        with self._lock:
            rec.end_s = self.now()
            rec.reason = f"demonstrator: {outcome}"
            self.episode = None
        self.publish(T.EPISODE, f"end {rec.index} {outcome} stages={rec.stages}", confirm=True)
        self.records.append(rec)
        log(f"[record-demos] episode {rec.index}: {outcome} ({rec.end_s - rec.start_s:.1f} s, "
            f"{rec.chunks} chunks, task stages {rec.stages}/{rec.n_stages or '?'})")

    def run(self, episodes: int, should_stop, log) -> None:
        """Handle events until ``quit``, ``should_stop()`` or ``episodes`` kept episodes."""
        rec: EpisodeRecord | None = None
        index = 0
        try:
            while not should_stop():
                if episodes and sum(r.reason.endswith("success") for r in self.records) >= episodes:
                    break
                try:
                    event = self.events.get(timeout=0.05)
                except queue.Empty:
                    continue
                if event == "quit":
                    break
                if event == "start":
                    if rec is not None:
                        log(f"[record-demos] 'start' ignored: episode {rec.index} is open "
                            "(end it with success or discard)")
                        continue
                    rec = self.begin(index, log)
                    index += 1
                elif event in ("success", "discard"):
                    if rec is None:
                        log(f"[record-demos] {event!r} ignored: no episode is open (press start)")
                        continue
                    self.end(rec, event, log)
                    rec = None
        finally:
            if rec is not None:
                self.end(rec, "discard", log)


def run_demos(cfg: StackConfig, opts: DemoOptions, log=print) -> StackResult:
    """Run a demonstration session; returns a StackResult (never leaves children behind)."""
    sim = driver_registry.entry(cfg.driver.backend).simulated
    log_dir = Path(opts.log_dir or (Path(opts.bag).parent / f"{Path(opts.bag).name}_logs"))
    result = StackResult(bag=opts.bag)
    launch = LaunchSession(opts.domain_id, log_dir, "record-demos", log)
    env, group = launch.env, launch.group
    session = DemoSession(cfg, use_sim_time=sim, instruction=opts.instruction, context=launch.ctx)
    keyboard = str(opts.teleop.get("device", "")) == "keyboard"
    try:
        time.sleep(cfg.run.discovery_wait_s)
        clash = [n for n in session.get_node_names() if n in DEMO_START_ORDER]
        if clash:
            raise StackError(f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} already runs {clash}; choose "
                             "another domain with --domain-id")
        for name in DEMO_START_ORDER:
            overrides = node_overrides(name, sim=sim, bag=opts.bag)
            if name == "chunk_executor_node" and opts.execute_steps:
                overrides["chunk.W"] = opts.execute_steps
            if name == "teleop_node":
                missing = _wait_ready(session, group, DEMO_START_ORDER[:3], True,
                                      cfg.run.ready_timeout_s, launch)
                if missing:
                    raise StackError(f"stack not ready after {cfg.run.ready_timeout_s:g} s; "
                                     f"still missing: {missing}")
                overrides.update({f"teleop.{k}": v for k, v in opts.teleop.items()})
                overrides["teleop.wait_subscribers"] = 1
            group.start(name, node_command(name, opts.config_path, overrides),
                        new_session=not (name == "teleop_node" and keyboard))
            if name == "recorder_node":
                _wait(lambda: "recorder_node" in session.get_node_names(), group, 30.0, "recorder_node")
        _wait(lambda: "teleop_node" in session.get_node_names(), group, 30.0, "teleop_node")
        log(f"[record-demos] ready (ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, logs in {log_dir}); "
            f"device {opts.teleop.get('device')}: press start to begin an episode")

        def should_stop() -> bool:
            died = group.exited()
            if died and "teleop_node" not in died:
                raise StackError(f"node(s) exited: {died}; "
                                 + "; ".join(f"{n}: {group.last_line(n)}" for n in died))
            if died.get("teleop_node", 0) != 0:
                raise StackError(f"teleop_node exited ({died['teleop_node']}): "
                                 f"{group.last_line('teleop_node')}")
            return launch.stopped or bool(died)

        session.run(opts.episodes, should_stop, log)
    except StackError as exc:
        result.error = str(exc)
        log(f"[record-demos] error: {exc}")
    finally:
        result.episodes = list(session.records)
        result.interrupted = launch.stopped
        result.published = dict(session.published)
        launch.close(session, result, DEMO_STOP_ORDER, cfg.run.shutdown_timeout_s, True)
    return result
