"""``hermite-vla record-demos --config franka_sim --device keyboard|spacemouse|gamepad|fake:FILE
--out DIR [--instruction TEXT]``: teleoperated demonstrations recorded as a bag.

Starts driver, chunk executor, recorder and teleop_node (the device drives the arm through the
executor's limits and workspace box), turns the device's episode keys into ``/episode``
events (:mod:`hermite_vla_ros.teleop.session`) and stops everything on quit. The bag at
``--out`` is ready for ``hermite-vla train --data DIR`` and ``hermite-vla export-lerobot DIR``
(discarded episodes are left out of both). On the stand-in, ``driver.mujoco.tasks`` in the
YAML picks each episode's task by its scene seed; its instruction (logged at the episode's
start) is published on ``/instruction`` and recorded in the bag. Progress goes to stderr;
stdout carries the summary (one JSON object with ``--json``). Exit code 0 only if every node
exited 0; bad arguments are one ``error:`` line and exit code 2.
"""
from __future__ import annotations

import argparse
import sys

from hermite_vla_ros.config_schema import error_line


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="config/franka_sim.yaml",
                        help="platform YAML (or a bundled platform name, e.g. franka_sim)")
    parser.add_argument("--device", default="keyboard",
                        help="keyboard (a terminal, no device needed), spacemouse (pyspacemouse), "
                             "gamepad (evdev) or fake:FILE (a scripted device, JSON Lines)")
    parser.add_argument("--device-path", default="", help="gamepad event device (/dev/input/eventN)")
    parser.add_argument("--out", required=True, help="bag directory to create")
    parser.add_argument("--instruction", default="",
                        help="instruction of every episode (default: run.instruction, else the "
                             "simulated scene's)")
    parser.add_argument("--episodes", type=int, default=0,
                        help="stop after this many successful episodes (default 0: until quit)")
    parser.add_argument("--max-speed", type=float, default=0.1,
                        help="EE speed at full deflection, m/s (default 0.1)")
    parser.add_argument("--max-rot-speed", type=float, default=0.5,
                        help="rotation speed at full deflection, rad/s (default 0.5)")
    parser.add_argument("--deadband", type=float, default=0.1,
                        help="deflection fraction treated as zero (default 0.1)")
    parser.add_argument("--buttons", default="",
                        help="role=button bindings, e.g. 'deadman=0,gripper=1' (SpaceMouse button "
                             "index) or 'deadman=BTN_TL' (gamepad evdev name)")
    parser.add_argument("--execute-steps", type=int, default=5,
                        help="chunk steps the executor runs per teleop chunk (chunk.W; the "
                             "device's latency is about this many chunk periods; 0 = the config's)")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (1..100)")
    parser.add_argument("--log-dir", default="", help="node logs (default: <out>_logs)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _fail(message: object, code: int = 2) -> int:
    print(f"hermite-vla record-demos: error: {error_line(message)}", file=sys.stderr, flush=True)
    return code


def _log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from hermite_vla_ros.cli.json_output import print_json
    from hermite_vla_ros.config import load_config, resolve_config_path
    from hermite_vla_ros.stack.launcher import StackOptions, preflight
    from hermite_vla_ros.teleop.config import TeleopConfig, parse_buttons
    from hermite_vla_ros.teleop.session import DemoOptions, run_demos

    if args.episodes < 0:
        return _fail(f"--episodes must be >= 0, got {args.episodes}")
    if args.domain_id is not None and not 0 <= args.domain_id <= 101:
        return _fail(f"--domain-id must be in 0..101, got {args.domain_id}")
    if Path(args.out).exists():
        return _fail(f"--out {args.out} exists already; give a new bag directory")
    try:
        path = resolve_config_path(args.config)
        cfg = load_config(path)
        if not 0 <= args.execute_steps <= cfg.chunk.T:
            return _fail(f"--execute-steps must be in 0..chunk.T={cfg.chunk.T}, got {args.execute_steps}")
        teleop = {"device": args.device, "max_speed_m_s": args.max_speed,
                  "max_rot_speed_rad_s": args.max_rot_speed, "deadband": args.deadband}
        if args.device_path:
            teleop["device_path"] = args.device_path
        if args.buttons:
            teleop["buttons"] = args.buttons
        check = TeleopConfig(**{**teleop, "buttons": parse_buttons(args.buttons)})
        check.check(cfg.chunk, cfg.executor.max_step_translation_m, cfg.executor.max_step_rotation_rad)
        if check.kind == "fake" and not Path(check.device[5:]).is_file():
            return _fail(f"--device {args.device}: no such script file")
        if check.kind == "keyboard" and not sys.stdin.isatty():
            return _fail("--device keyboard needs a terminal on stdin; use spacemouse, gamepad "
                         "or fake:FILE")
        preflight(cfg, StackOptions(config_path=str(path)), policy=False)  # no policy_node
    except ValueError as exc:
        return _fail(exc)
    opts = DemoOptions(config_path=str(path), bag=args.out, teleop=teleop,
                       instruction=args.instruction, episodes=args.episodes,
                       execute_steps=args.execute_steps, log_dir=args.log_dir,
                       domain_id=args.domain_id)
    saved = _save_terminal()
    try:
        result = run_demos(cfg, opts, log=_log)
    finally:
        _restore_terminal(saved)
    summary = result.as_dict()
    summary["kept"] = sum(e.reason.endswith("success") for e in result.episodes)
    if args.json:
        print_json(summary)
    else:
        for e in result.episodes:
            print(f"episode {e.index}: {e.reason.removeprefix('demonstrator: ')}, "
                  f"{e.end_s - e.start_s:.1f} s, {e.chunks} chunks, {e.instruction!r}")
        print(f"kept {summary['kept']} of {len(result.episodes)} episode(s); bag: {result.bag}")
        print(f"exit codes: {result.exit_codes}")
    if result.error:
        return _fail(result.error, 1)
    return 0 if result.clean_exit else 1


def _save_terminal():
    """The terminal's settings (the keyboard device changes them in teleop_node), or None."""
    try:
        import termios

        return termios.tcgetattr(sys.stdin.fileno()) if sys.stdin.isatty() else None
    except (ImportError, OSError, ValueError):
        return None


def _restore_terminal(saved) -> None:
    if saved is not None:
        import termios

        termios.tcsetattr(sys.stdin.fileno(), termios.TCSANOW, saved)
