"""``hermite-vla demos --config config/franka_sim.yaml --episodes N --out DIR``: record
scripted-expert demonstrations in the MuJoCo stand-in as ``policy_server.data.episodes`` files.

Single-arm configs use one arm for every phase; dual-arm configs (``arms: [left, right]``)
use the right arm for the lid and the left arm for the block. Episodes use seeds ``--seed``,
``--seed + 1``, ...; failed rollouts are skipped (or kept with ``--keep-failed``) and more
seeds are tried, up to ``2 N`` attempts. Cameras render at the configured ``camera_hz`` and
the last frame is held in between, as at deployment (``--no-cameras``: none, for the ``state``
observation mode). Every episode also records the objects' poses (privileged simulator state).
``--human`` gives the expert seeded teleoperation-like variability (speed changes, corrective
sub-movements, hesitations, tremor); ``--dart-noise M`` injects Gaussian translation noise of
std M (m per axis and step) into the executed actions while the labels are the expert's clean
actions in the visited states (DART-style noise injection).
``--tasks open_pot,block_on_lid,block_in_pot`` records a mix of tasks (default: the config's
``driver.mujoco.tasks``): the episode with scene seed s does the s mod N-th, and stores its
instruction as the episode's ``prompt`` and the task name in ``meta.task``.
Prints one line per episode and a summary: median / p99 wall time of a control step (IK +
physics) and of rendering the cameras, and the real-time factor of the median step.
"""
from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
from hermite_vla_ros.cli.json_output import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True,
                        help="platform YAML (e.g. config/franka_sim.yaml)")
    parser.add_argument("--episodes", type=int, required=True, help="successful episodes to write")
    parser.add_argument("--out", required=True, help="output directory (created if missing)")
    parser.add_argument("--seed", type=int, default=None,
                        help="first scene seed (default: driver.mujoco.seed)")
    parser.add_argument("--tasks", default="",
                        help="comma-separated task names to cycle through by scene seed, e.g. "
                             "open_pot,block_on_lid,block_in_pot (default: driver.mujoco.tasks)")
    parser.add_argument("--keep-failed", action="store_true",
                        help="also write episodes whose task did not succeed (meta.success=false)")
    parser.add_argument("--human", action="store_true",
                        help="teleoperation-like variability of the expert (seeded by the scene)")
    parser.add_argument("--dart-noise", type=float, default=0.0, metavar="M",
                        help="noise injection: translation noise std M (m per axis and step) "
                             "on executed actions, clean expert labels (default 0: off)")
    parser.add_argument("--no-cameras", action="store_true",
                        help="record no camera frames (state observation mode)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def run(args: argparse.Namespace) -> int:
    from hermite_vla_ros.config import ConfigError, load_config
    from policy_server.data.episodes import Episode, save_episode
    from robot_drivers.base import DriverError
    from robot_drivers.registry import create_driver
    from hermite_vla_ros.demos.human import HumanLike
    from hermite_vla_ros.demos.rollout import run_expert_episode

    if args.episodes < 1:
        print(f"error: --episodes must be >= 1, got {args.episodes}")
        return 2
    if not args.dart_noise >= 0:
        print(f"error: --dart-noise must be >= 0 m, got {args.dart_noise}")
        return 2
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"error: {exc}")
        return 2
    if cfg.driver.backend != "mujoco":
        print(f"error: demos run in the MuJoCo stand-in; {args.config} has driver.backend = "
              f"{cfg.driver.backend!r} (use a *_sim config with backend: mujoco)")
        return 2
    mj = dataclasses.replace(cfg.driver.mujoco, clock="lockstep")
    if args.tasks:
        names = tuple(t.strip() for t in args.tasks.split(","))
        try:
            mj = dataclasses.replace(mj, tasks=names)  # the config's own check of the names
        except ValueError as exc:
            print(f"error: --tasks: {exc}")
            return 2
    cameras = bool(mj.cameras) and not args.no_cameras
    human = HumanLike() if args.human else None
    driver = create_driver(dataclasses.replace(cfg.driver, mujoco=mj), cfg.chunk.arms)
    try:
        driver.connect()
        if abs(driver.control_period - cfg.chunk.dt) > 1e-9:
            print(f"error: chunk.rate_hz ({cfg.chunk.rate_hz}) must equal "
                  f"driver.mujoco.control_hz ({mj.control_hz})")
            return 2
        seed0 = mj.seed if args.seed is None else args.seed
        written, tried, step_ms, render_ms, oks = 0, 0, [], [], []
        while written < args.episodes and tried < 2 * args.episodes:
            seed = seed0 + tried
            tried += 1
            rec = run_expert_episode(driver, cfg.chunk, seed, cameras=cameras, human=human,
                                     dart_noise_m=args.dart_noise)
            step_ms.append(rec.step_ms)
            render_ms.append(rec.render_ms)
            ok = rec.status.success
            oks.append(ok)
            line = (f"seed {seed} {driver.task.name}: {'success' if ok else 'FAILED'} "
                    f"stages={rec.status.stages_done}/{rec.status.n_stages} "
                    f"steps={len(rec.actions)}")
            if ok or args.keep_failed:
                ep = Episode(images=rec.images, state=rec.state, actions=rec.actions,
                             prompt=rec.prompt, dt=rec.dt, objects=rec.objects,
                             chunks=rec.chunks, frame_index=rec.frame_index,
                             frame_age=rec.frame_age,
                             meta={"source": "scripted_expert", "seed": seed, "success": ok,
                                   "task": driver.task.name,
                                   "human": args.human, "dart_noise_m": args.dart_noise,
                                   "camera_hz": mj.camera_hz if cameras else None,
                                   "stages_done": rec.status.stages_done,
                                   "robot": mj.robot, "grasp_assist": mj.grasp_assist,
                                   "config": str(args.config), "arms": list(cfg.chunk.arms)})
                path = save_episode(args.out, ep)
                written += 1
                line += f" -> {path}"
            if not args.json:
                print(line)
    except DriverError as exc:
        print(f"error: {exc}")
        return 1
    finally:
        driver.close()
    steps = np.concatenate(step_ms)
    renders = np.concatenate(render_ms) if any(len(r) for r in render_ms) else np.zeros(1)
    summary = {"written": written, "tried": tried, "successes": int(sum(oks)),
               "steps": int(steps.size),
               "step_ms_median": float(np.median(steps)),
               "step_ms_p99": float(np.percentile(steps, 99)),
               "render_ms_median": float(np.median(renders)),
               "render_ms_p99": float(np.percentile(renders, 99)),
               "realtime_factor": float(cfg.chunk.dt * 1e3 / np.median(steps)),
               "out": str(args.out)}
    if args.json:
        print_json(summary)
    else:
        print(f"{written} episode(s) written to {args.out} ({summary['successes']}/{tried} "
              f"succeeded)")
        print(f"control step (IK + physics): median {summary['step_ms_median']:.3f} ms, p99 "
              f"{summary['step_ms_p99']:.3f} ms over {summary['steps']} steps = "
              f"{summary['realtime_factor']:.0f}x real time; cameras: median "
              f"{summary['render_ms_median']:.2f} ms, p99 {summary['render_ms_p99']:.2f} ms")
    return 0 if written == args.episodes else 1
