"""``hermite-vla train --config franka_sim --data demos/ --variant reg --out runs/reg``.

Data sources (``--data``, repeatable): a directory of ``episode_*.npz`` files (the format of
:mod:`policy_server.data.episodes`, written by ``hermite-vla demos``), a rosbag2 directory or a
bare ``.mcap`` recorded by the stack, or a LeRobot dataset directory (v3.0 or v2.1, detected by
``meta/info.json``; :mod:`policy_server.data.lerobot`). With the ``images`` observation the
frames are moved, one episode at a time, into a frame store in ``<out>/frames`` and read per
batch (:mod:`policy_server.data.frame_store`); training prints the time per step and the peak
resident memory. Model and schedule come from the
config's ``model`` section; the flags below override single values.

Data-parallel training (PyTorch DDP; gloo on CPU, NCCL on CUDA): ``--nproc N`` starts N
local processes; or launch under ``torchrun`` (any number of nodes), which sets ``RANK`` /
``WORLD_SIZE``: ``torchrun --nnodes 2 --nproc-per-node 4 --rdzv-endpoint HOST:29500 -m
hermite_vla_ros.cli.main train ...``. The global batch stays ``model.train.batch_size``
(a multiple of the process count), so results equal a single-process run's within float
tolerance; rank 0 writes the history, checkpoints and final export
(:mod:`policy_server.training.distributed`).
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from hermite_vla_ros.config import ConfigError, load_config
from policy_server.models.heads.registry import head_names


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="platform YAML or bundled name")
    parser.add_argument("--data", required=True, action="append",
                        help="episode directory, rosbag2 directory, .mcap or LeRobot dataset "
                             "directory (repeatable)")
    parser.add_argument("--variant", choices=head_names(),
                        help="override model.variant")
    parser.add_argument("--out", required=True, help="output directory of the run")
    parser.add_argument("--observation", choices=["images", "state"],
                        help="override model.observation (state: proprioception + simulator "
                             "object poses, privileged, stand-in only)")
    parser.add_argument("--d-model", dest="d_model", type=int, help="override model.d_model")
    parser.add_argument("--expert-layers", dest="expert_layers", type=int,
                        help="override model.expert_layers")
    parser.add_argument("--basis", choices=["hermite", "poly", "bernstein", "bspline"],
                        help="override model.basis")
    parser.add_argument("--lambda", dest="lambda_hermite", type=float,
                        help="override model.lambda_hermite (reg)")
    parser.add_argument("--ch-supervision", dest="ch_supervision",
                        choices=["trajectory", "theta_fd", "theta_lsq"],
                        help="override model.ch_supervision (ch)")
    parser.add_argument("--no-ch-residual", dest="ch_residual", action="store_const",
                        const=False, help="model.ch_residual = false: CH outputs the scaffold "
                                          "B theta alone (ch)")
    parser.add_argument("--K", dest="K", type=int,
                        help="override chunk.K (Hermite segments per chunk)")
    parser.add_argument("--steps", type=int, help="override model.train.steps")
    parser.add_argument("--batch-size", type=int, help="override model.train.batch_size")
    parser.add_argument("--lr", type=float, help="override model.train.lr")
    parser.add_argument("--warmup", type=int, help="override model.train.warmup_steps")
    parser.add_argument("--val-every", type=int, help="override model.train.val_every")
    parser.add_argument("--ckpt-every", type=int, help="override model.train.ckpt_every")
    parser.add_argument("--seed", type=int, help="override model.train.seed")
    parser.add_argument("--num-threads", type=int, help="override model.train.num_threads")
    parser.add_argument("--random-shift", dest="random_shift_px", type=int,
                        help="override model.train.random_shift_px (image augmentation, px)")
    parser.add_argument("--resume", help="training checkpoint directory to continue from")
    parser.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    parser.add_argument("--nproc", type=int, default=1,
                        help="data-parallel processes on this machine (DDP; default 1; under "
                             "torchrun its own process count applies)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def iter_sources(paths: list[str], arms, cameras, dt: float):
    """Episodes from every ``--data`` source, in order, one at a time where the source allows
    (episode files are read one by one; a bag or LeRobot dataset is read whole)."""
    from policy_server.data.bags import episodes_from_bag
    from policy_server.data.episodes import EpisodeFormatError, episode_files, load_episode
    from policy_server.data.lerobot import is_lerobot_dir, load_lerobot
    from vla_contracts.bags.source import looks_like_bag

    for raw in paths:
        p = Path(raw)
        if is_lerobot_dir(p):  # meta/info.json
            yield from load_lerobot(p, cameras)
        elif p.is_dir() and episode_files(p):
            yield from (load_episode(f) for f in episode_files(p))
        elif looks_like_bag(p):  # .mcap, rosbag2 directory, also one left open
            yield from episodes_from_bag(p, arms, cameras, dt)
        else:
            raise EpisodeFormatError(f"--data {raw}: not an episode directory (episode_*.npz), "
                                     "a rosbag2 directory, a .mcap file or a LeRobot dataset "
                                     "directory (meta/info.json)")


def load_sources(paths: list[str], arms, cameras, dt: float):
    """Episodes from every ``--data`` source, in order (all in memory)."""
    return list(iter_sources(paths, arms, cameras, dt))


def prepare_episodes(paths: list[str], cfg, model, out: Path, say=print):
    """The training episodes without images and their :class:`FrameStore` (``images``
    observation: built in ``<out>/frames``, one episode in memory at a time; ``state``:
    no store, images dropped as they are read)."""
    import os
    import time

    from policy_server.data.episodes import Episode
    from policy_server.data.frame_store import build_frame_store

    source = iter_sources(paths, cfg.chunk.arms, model.cameras, cfg.chunk.dt)
    if model.observation != "images":
        return [e if e.objects is None else  # check_episodes names what is missing
                Episode({}, e.state, e.actions, e.prompt, e.dt, e.meta, e.objects, e.chunks)
                for e in source], None
    rank = int(os.environ.get("RANK", "0") or 0)
    where = out / ("frames" if rank == 0 else f"frames_rank{rank}")
    t0 = time.perf_counter()
    store, episodes = build_frame_store(source, model.cameras, model.image_size, where)
    rows = ", ".join(f"{n} {c}" for c, n in store.rows.items())
    h, w = model.image_size
    say(f"frames: {rows} frames of {h}x{w} ({store.nbytes() / 2 ** 20:.0f} MiB, read per "
        f"batch) in {where}, built in {time.perf_counter() - t0:.1f} s")
    return episodes, store


def run(args: argparse.Namespace) -> int:
    import os

    if args.nproc < 1:
        print(f"error: --nproc must be >= 1, got {args.nproc}")
        return 2
    if args.nproc > 1 and int(os.environ.get("WORLD_SIZE", "1") or 1) <= 1:
        import torch.multiprocessing as tmp

        from policy_server.training.distributed import spawn

        try:
            spawn(_rank_main, args.nproc, args)
        except tmp.ProcessRaisedException as exc:
            print(f"error: a training process failed: {str(exc).strip().splitlines()[-1]}")
            return 1
        except tmp.ProcessExitedException as exc:  # rank printed its "error: ..." line
            return 2 if exc.exit_code == 2 else 1
        print(f"training checkpoint: {_last_checkpoint(Path(args.out))}")
        print(f"inference checkpoint: {Path(args.out) / 'final'}")
        return 0
    return _train(args)


def _last_checkpoint(out: Path) -> Path | None:
    found = sorted((out / "checkpoints").glob("step_*"))
    return found[-1] if found else None


def _rank_main(args: argparse.Namespace) -> None:
    """One process of ``--nproc`` (the process group comes from the environment)."""
    rc = _train(args, spawned=True)
    if rc:
        raise SystemExit(rc)


def _train(args: argparse.Namespace, spawned: bool = False) -> int:
    import os

    from policy_server.checkpoint import CheckpointError
    from policy_server.data.episodes import EpisodeFormatError
    from policy_server.training.trainer import Trainer

    main = int(os.environ.get("RANK", "0") or 0) == 0
    say = print if main else (lambda *a, **k: None)
    try:
        cfg = load_config(args.config)
        model = cfg.model
        top = {k: v for k, v in (("variant", args.variant), ("basis", args.basis),
                                 ("lambda_hermite", args.lambda_hermite),
                                 ("observation", args.observation), ("d_model", args.d_model),
                                 ("expert_layers", args.expert_layers),
                                 ("ch_supervision", args.ch_supervision),
                                 ("ch_residual", args.ch_residual)) if v is not None}
        train = {k: v for k, v in (("steps", args.steps), ("batch_size", args.batch_size),
                                   ("lr", args.lr), ("warmup_steps", args.warmup),
                                   ("val_every", args.val_every),
                                   ("ckpt_every", args.ckpt_every), ("seed", args.seed),
                                   ("num_threads", args.num_threads),
                                   ("random_shift_px", args.random_shift_px)) if v is not None}
        if "lr" in train and model.train.min_lr > train["lr"]:
            train["min_lr"] = train["lr"] * 0.1
        model = dataclasses.replace(model, **top,
                                    train=dataclasses.replace(model.train, **train))
        if args.K is not None:
            cfg = dataclasses.replace(cfg, chunk=dataclasses.replace(cfg.chunk, K=args.K))
        episodes, frames = prepare_episodes(args.data, cfg, model, Path(args.out), say)
        steps = sum(e.length for e in episodes)
        say(f"{len(episodes)} episodes, {steps} steps; variant={model.variant} "
              f"basis={model.basis} T={cfg.chunk.T} K={cfg.chunk.K} D={cfg.chunk.D} "
              f"observation={model.observation}")
        trainer = Trainer(cfg.chunk, model, episodes, args.out, resume=args.resume,
                          device=args.device, progress=not args.no_progress, log=say,
                          frames=frames)
        result = trainer.run()
    except (ConfigError, EpisodeFormatError, CheckpointError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    if not spawned:  # under --nproc the launching process prints these
        say(f"training checkpoint: {result.last_checkpoint}")
        say(f"inference checkpoint: {result.final}")
    return 0
