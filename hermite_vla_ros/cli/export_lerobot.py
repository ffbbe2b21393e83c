"""``hermite-vla data export BAG_OR_EPISODES... --out DIR``: a LeRobot v3.0 (or v2.1) dataset.

Sources, in order: rosbag2 directories or bare ``.mcap`` files recorded by ``hermite-vla
stack`` / ``record-demos`` (cut into episodes at ``/episode`` events at the chunk period, as
``train`` reads them: needs ``--config`` for arms, cameras and ``chunk.rate_hz``), episode
directories of ``episode_*.npz`` (``hermite-vla demos``), and LeRobot directories (v3.0 or
v2.1, re-written as v3.0). The layout and features are
:mod:`policy_server.data.lerobot_format`'s; progress goes to stderr, and with ``--json``
stdout carries only the summary object.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from pathlib import Path

from hermite_vla_ros.config import ConfigError, load_config
from hermite_vla_ros.cli.json_output import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sources", nargs="+", metavar="BAG_OR_EPISODES",
                        help="rosbag2 directory, .mcap, episode directory or LeRobot directory")
    parser.add_argument("--out", required=True, help="new dataset directory (must not exist)")
    parser.add_argument("--config", help="platform YAML or bundled name (needed for bags: "
                                         "chunk.arms, chunk.rate_hz, model.cameras)")
    parser.add_argument("--cameras", nargs="*", help="cameras to read from bags (default: "
                                                     "the config's model.cameras)")
    parser.add_argument("--codec", default="h264", choices=["h264", "av1"],
                        help="video codec (default h264; av1 is LeRobot's default)")
    parser.add_argument("--pix-fmt", dest="pix_fmt", default="yuv420p",
                        choices=["yuv420p", "yuv444p"], help="video pixel format")
    parser.add_argument("--crf", type=int, default=18,
                        help="constant rate factor 0..51 (default 18; 0 with yuv444p is "
                             "near-lossless)")
    parser.add_argument("--robot-type", dest="robot_type", help="info.json robot_type")
    parser.add_argument("--codebase-version", dest="codebase_version", default="v3.0",
                        choices=["v3.0", "v2.1"],
                        help="LeRobot layout (default v3.0; v2.1 for openpi's pinned LeRobot)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _default_arms(n_arms: int) -> tuple[str, ...]:
    return ("arm",) if n_arms == 1 else ("left", "right") if n_arms == 2 else tuple(
        f"arm{i}" for i in range(n_arms))


def _episodes(sources: list[str], cfg, cameras) -> Iterator:
    """Episodes of every source in order, one source read at a time."""
    from policy_server.data.bags import episodes_from_bag
    from policy_server.data.episodes import EpisodeFormatError, episode_files, load_episode
    from policy_server.data.lerobot import is_lerobot_dir, load_lerobot
    from vla_contracts.bags.source import looks_like_bag

    for raw in sources:
        p = Path(raw)
        if is_lerobot_dir(p):
            yield from load_lerobot(p)
        elif p.is_dir() and episode_files(p):
            yield from (load_episode(f) for f in episode_files(p))
        elif looks_like_bag(p):
            if cfg is None:
                raise EpisodeFormatError(f"{raw} is a bag: pass --config for its arms, cameras "
                                         "and chunk rate")
            yield from episodes_from_bag(p, cfg.chunk.arms, cameras, cfg.chunk.dt)
        else:
            raise EpisodeFormatError(f"{raw}: not a bag (rosbag2 directory or .mcap), an episode "
                                     "directory (episode_*.npz) or a LeRobot directory "
                                     "(meta/info.json)")


def run(args: argparse.Namespace) -> int:
    from policy_server.data.episodes import EpisodeFormatError
    from policy_server.data.lerobot_write import LeRobotWriter, VideoOptions
    from policy_server.data.objects import TASK_OBJECTS

    log = sys.stderr
    try:
        cfg = load_config(args.config) if args.config else None
        cameras = tuple(args.cameras) if args.cameras is not None else (
            tuple(cfg.model.cameras) if cfg else ())
        objects = tuple(cfg.model.objects) if cfg else TASK_OBJECTS
        video = VideoOptions(args.codec, args.pix_fmt, args.crf)
        writer = None
        progress = None
        if not args.no_progress:
            from tqdm import tqdm

            progress = tqdm(desc="export-lerobot", unit="ep", file=log)
        for ep in _episodes(args.sources, cfg, cameras):
            if writer is None:
                arms = tuple(cfg.chunk.arms) if cfg else tuple(
                    ep.meta.get("arms") or _default_arms(ep.state.shape[1] // 8))
                writer = LeRobotWriter(args.out, arms, objects=objects, video=video,
                                       robot_type=args.robot_type or ep.meta.get("robot"),
                                       version=args.codebase_version)
            writer.add(ep)
            if progress is not None:
                progress.update(1)
        if progress is not None:
            progress.close()
        if writer is None:
            raise EpisodeFormatError(f"no episode in {args.sources}")
        out = writer.close()
    except (ConfigError, EpisodeFormatError, FileExistsError, ValueError) as exc:
        print(f"error: {exc}", file=log)
        return 2
    info = json.loads((out / "meta" / "info.json").read_text())
    summary = {"out": str(out), "codebase_version": info["codebase_version"],
               "episodes": info["total_episodes"], "frames": info["total_frames"],
               "tasks": info["total_tasks"], "fps": info["fps"],
               "cameras": sorted(k for k, f in info["features"].items() if f["dtype"] == "video")}
    if args.json:
        print_json(summary)
    else:
        print(f"{summary['episodes']} episodes, {summary['frames']} frames at {summary['fps']} "
              f"fps, cameras {summary['cameras']} -> {out}")
    return 0
