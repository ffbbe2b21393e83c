"""``hermite-vla train --config franka_sim --data demos/ --variant reg --out runs/reg``.

Data sources (``--data``, repeatable): a directory of ``episode_*.npz`` files (the format of
:mod:`policy_server.data.episodes`, written by ``hermite-vla demos``), a rosbag2 directory or a
bare ``.mcap`` recorded by the stack. Model and schedule come from the config's ``model``
section; the flags below override single values.
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from hermite_vla_ros.config import ConfigError, load_config


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="platform YAML or bundled name")
    parser.add_argument("--data", required=True, action="append",
                        help="episode directory, rosbag2 directory or .mcap (repeatable)")
    parser.add_argument("--variant", choices=["flow", "reg", "ch", "dh"],
                        help="override model.variant")
    parser.add_argument("--out", required=True, help="output directory of the run")
    parser.add_argument("--basis", choices=["hermite", "poly", "bernstein", "bspline"],
                        help="override model.basis")
    parser.add_argument("--lambda", dest="lambda_hermite", type=float,
                        help="override model.lambda_hermite (reg)")
    parser.add_argument("--steps", type=int, help="override model.train.steps")
    parser.add_argument("--batch-size", type=int, help="override model.train.batch_size")
    parser.add_argument("--lr", type=float, help="override model.train.lr")
    parser.add_argument("--warmup", type=int, help="override model.train.warmup_steps")
    parser.add_argument("--val-every", type=int, help="override model.train.val_every")
    parser.add_argument("--ckpt-every", type=int, help="override model.train.ckpt_every")
    parser.add_argument("--seed", type=int, help="override model.train.seed")
    parser.add_argument("--num-threads", type=int, help="override model.train.num_threads")
    parser.add_argument("--resume", help="training checkpoint directory to continue from")
    parser.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def load_sources(paths: list[str], arms, cameras, dt: float):
    """Episodes from every ``--data`` source, in order."""
    from policy_server.data.bags import episodes_from_bag
    from policy_server.data.episodes import EpisodeFormatError, episode_files, load_episodes
    from vla_contracts.bags.source import looks_like_bag

    episodes = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir() and episode_files(p):
            episodes += load_episodes(p)
        elif looks_like_bag(p):  # .mcap, rosbag2 directory, also one left open
            episodes += episodes_from_bag(p, arms, cameras, dt)
        else:
            raise EpisodeFormatError(f"--data {raw}: not an episode directory (episode_*.npz), "
                                     "a rosbag2 directory or a .mcap file")
    return episodes


def run(args: argparse.Namespace) -> int:
    from policy_server.checkpoint import CheckpointError
    from policy_server.data.episodes import EpisodeFormatError
    from policy_server.training.trainer import Trainer

    try:
        cfg = load_config(args.config)
        model = cfg.model
        top = {k: v for k, v in (("variant", args.variant), ("basis", args.basis),
                                 ("lambda_hermite", args.lambda_hermite)) if v is not None}
        train = {k: v for k, v in (("steps", args.steps), ("batch_size", args.batch_size),
                                   ("lr", args.lr), ("warmup_steps", args.warmup),
                                   ("val_every", args.val_every),
                                   ("ckpt_every", args.ckpt_every), ("seed", args.seed),
                                   ("num_threads", args.num_threads)) if v is not None}
        if "lr" in train and model.train.min_lr > train["lr"]:
            train["min_lr"] = train["lr"] * 0.1
        model = dataclasses.replace(model, **top,
                                    train=dataclasses.replace(model.train, **train))
        episodes = load_sources(args.data, cfg.chunk.arms, model.cameras, cfg.chunk.dt)
        steps = sum(e.length for e in episodes)
        print(f"{len(episodes)} episodes, {steps} steps; variant={model.variant} "
              f"basis={model.basis} T={cfg.chunk.T} K={cfg.chunk.K} D={cfg.chunk.D}")
        trainer = Trainer(cfg.chunk, model, episodes, args.out, resume=args.resume,
                          device=args.device, progress=not args.no_progress)
        result = trainer.run()
    except (ConfigError, EpisodeFormatError, CheckpointError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    print(f"training checkpoint: {result.last_checkpoint}")
    print(f"inference checkpoint: {result.final}")
    return 0
