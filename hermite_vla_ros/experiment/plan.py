"""The experiment's design and its stages (pure: builds commands, runs nothing).

One :class:`ExperimentSpec` gives, in order (:func:`build_plan`):

1. ``demos``: scripted demonstrations (DART noise injection, optional teleoperation-like
   variability) recorded once and shared by every training run;
2. ``train``: every variant x every training seed with the same data, steps and schedule
   (the main grid); the lambda sweep (``reg``, first seed) and the K sweep (``k_variant``,
   first seed), reusing a main-grid run where the settings coincide;
3. ``eval``: the sync protocol for every trained run, the stack protocol for the main grid's
   first ``stack_train_seeds`` seeds (when ``stack_episodes > 0``).

Each :class:`Stage` is one ``hermite-vla`` command line; a stage is done when its record
``<out>/stages/<name>.json`` exists (written by the runner after the command succeeded).
"""
from __future__ import annotations

import shlex
from dataclasses import asdict, dataclass, field
from pathlib import Path

__all__ = ["ExperimentSpec", "Stage", "TrainRun", "build_plan", "train_runs", "spec_argv"]


@dataclass(frozen=True)
class ExperimentSpec:
    """Everything that defines one experiment (all of it goes into the command line).

    Attributes:
        config: platform YAML (MuJoCo stand-in), shared by demos, training and evaluation.
        out: working directory (demos, runs, eval reports, stage records).
        demos: successful demonstrations to record; ``demo_seed`` the first scene seed.
        dart_noise: DART translation noise std on executed demo actions, m per axis and step.
        human: teleoperation-like variability of the expert.
        observation: ``state`` (privileged simulator object poses, no cameras) or ``images``.
        variants: heads of the main grid (``flow`` first: the tests compare against it).
        seeds: training seeds of the main grid (the first one is the sweeps' seed).
        steps / batch_size / lr / d_model / expert_layers: training budget and model size,
            the same for every run.
        lambdas: reg's lambda sweep; ``ks``: the K sweep of ``k_variant``.
        eval_seeds: held-out scene seeds (``eval --seeds`` syntax), ``duration`` s per episode.
        stack_episodes: episodes of the stack protocol per evaluated run (0: none; the full
            design: 10), over the first ``stack_train_seeds`` training seeds of each variant.
        jobs: ``eval --jobs``; ``parallel``: stages of one kind run at a time; ``device``: ``train --device``; ``num_threads``: torch threads
            per training run.
    """

    config: str = "config/franka_sim.yaml"
    out: str = "runs/experiment"
    demos: int = 100
    demo_seed: int = 1000
    dart_noise: float = 0.0015
    human: bool = True
    observation: str = "state"
    variants: tuple[str, ...] = ("flow", "reg", "ch", "dh")
    seeds: tuple[int, ...] = (0, 1, 2)
    steps: int = 4000
    batch_size: int = 64
    lr: float = 1e-3
    d_model: int = 64
    expert_layers: int = 2
    lambdas: tuple[float, ...] = (0.0, 1.0, 10.0, 20.0)
    ks: tuple[int, ...] = (1, 2, 3)
    k_variant: str = "ch"
    eval_seeds: str = "10000-10019"
    duration: float = 30.0
    stack_episodes: int = 10
    stack_train_seeds: int = 1
    jobs: int = 1
    parallel: int = 1
    device: str = "cpu"
    num_threads: int = 1

    def __post_init__(self) -> None:
        if not self.variants or self.variants[0] != "flow" or len(set(self.variants)) != len(
                self.variants):
            raise ValueError(f"variants must be unique and start with 'flow' (the reference of "
                             f"the tests), got {list(self.variants)}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds must be non-empty and unique, got {list(self.seeds)}")
        for name in ("demos", "steps", "batch_size", "d_model", "expert_layers", "jobs",
                     "parallel", "num_threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.stack_episodes < 0 or self.stack_train_seeds < 0:
            raise ValueError("stack_episodes and stack_train_seeds must be >= 0")
        if self.observation not in ("state", "images"):
            raise ValueError(f"observation must be 'state' or 'images', got "
                             f"{self.observation!r}")


@dataclass(frozen=True)
class TrainRun:
    """One training run: its name (directory under ``<out>/train``) and settings."""

    name: str
    variant: str
    seed: int
    lambda_hermite: float | None = None  # reg only
    K: int | None = None  # None: the config's chunk.K
    groups: tuple[str, ...] = ()  # "main", "lambda", "k"


@dataclass(frozen=True)
class Stage:
    """One command of the plan.

    Attributes:
        name: unique stage name (its record is ``<out>/stages/<name>.json``).
        kind: ``demos``, ``train`` or ``eval``.
        argv: the ``hermite-vla`` arguments (without the program name).
        output: the directory the command writes.
        info: what the stage is (run name, protocol, ...) for the results.
    """

    name: str
    kind: str
    argv: list[str]
    output: str
    info: dict = field(default_factory=dict)

    def command(self) -> str:
        return "hermite-vla " + shlex.join(self.argv)


def _num(x: float) -> str:
    return f"{x:g}"


def train_runs(spec: ExperimentSpec, default_lambda: float, default_k: int) -> list[TrainRun]:
    """The unique training runs: main grid, then lambda and K sweeps (a sweep point equal to
    a main-grid run is that run, tagged with the sweep's group)."""
    runs: dict[str, TrainRun] = {}

    def add(run: TrainRun, group: str) -> None:
        old = runs.get(run.name)
        runs[run.name] = TrainRun(run.name, run.variant, run.seed, run.lambda_hermite, run.K,
                                  (old.groups if old else ()) + (group,))

    for v in spec.variants:
        for s in spec.seeds:
            lam = default_lambda if v == "reg" else None
            add(TrainRun(f"{v}_s{s}", v, s, lam), "main")
    s0 = spec.seeds[0]
    for lam in spec.lambdas:
        name = f"reg_s{s0}" if lam == default_lambda and "reg" in spec.variants else \
            f"reg_l{_num(lam)}_s{s0}"
        add(TrainRun(name, "reg", s0, lam), "lambda")
    for k in spec.ks:
        lam = default_lambda if spec.k_variant == "reg" else None
        name = f"{spec.k_variant}_s{s0}" if k == default_k and spec.k_variant in spec.variants \
            else f"{spec.k_variant}_K{k}_s{s0}"
        add(TrainRun(name, spec.k_variant, s0, lam, None if k == default_k else k), "k")
    return list(runs.values())


def build_plan(spec: ExperimentSpec, default_lambda: float, default_k: int) -> list[Stage]:
    """Every stage of the experiment in execution order (module docstring)."""
    out = Path(spec.out)
    demos_dir = out / "demos"
    demo_argv = ["demos", "--config", spec.config, "--episodes", str(spec.demos), "--out",
                 str(demos_dir), "--seed", str(spec.demo_seed), "--dart-noise",
                 _num(spec.dart_noise), "--json"]
    if spec.human:
        demo_argv.append("--human")
    if spec.observation == "state":
        demo_argv.append("--no-cameras")
    stages = [Stage("demos", "demos", demo_argv, str(demos_dir))]
    runs = train_runs(spec, default_lambda, default_k)
    for r in runs:
        run_dir = out / "train" / r.name
        argv = ["train", "--config", spec.config, "--data", str(demos_dir), "--variant",
                r.variant, "--observation", spec.observation, "--d-model", str(spec.d_model),
                "--expert-layers", str(spec.expert_layers), "--batch-size",
                str(spec.batch_size), "--lr", _num(spec.lr), "--steps", str(spec.steps),
                "--seed", str(r.seed), "--num-threads", str(spec.num_threads),
                "--val-every", "0", "--ckpt-every", str(max(1, spec.steps // 4)),
                "--device", spec.device, "--no-progress", "--out", str(run_dir)]
        if r.lambda_hermite is not None:
            argv += ["--lambda", _num(r.lambda_hermite)]
        if r.K is not None:
            argv += ["--K", str(r.K)]
        stages.append(Stage(f"train_{r.name}", "train", argv, str(run_dir), asdict(r)))
    protocols = [("sync", runs, None)]
    if spec.stack_episodes > 0:
        stack_seeds = set(spec.seeds[:spec.stack_train_seeds])
        protocols.append(("stack", [r for r in runs if "main" in r.groups
                                    and r.seed in stack_seeds], spec.stack_episodes))
    for protocol, chosen, episodes in protocols:
        for r in chosen:
            eval_dir = out / "eval" / protocol / r.name
            argv = ["eval", "--protocol", protocol, "--config", spec.config, "--checkpoint",
                    str(out / "train" / r.name / "final"), "--seeds", spec.eval_seeds,
                    "--duration", _num(spec.duration), "--jobs", str(spec.jobs), "--out",
                    str(eval_dir), "--no-progress"]
            if episodes is not None:
                argv += ["--episodes", str(episodes)]
            stages.append(Stage(f"eval_{protocol}_{r.name}", "eval", argv, str(eval_dir),
                                {**asdict(r), "protocol": protocol}))
    return stages


def spec_argv(spec: ExperimentSpec) -> list[str]:
    """The ``hermite-vla experiment`` arguments that reproduce ``spec`` exactly."""
    argv = ["experiment", "--config", spec.config, "--out", spec.out, "--demos",
            str(spec.demos), "--demo-seed", str(spec.demo_seed), "--dart-noise",
            _num(spec.dart_noise), "--observation", spec.observation, "--variants",
            ",".join(spec.variants), "--seeds", ",".join(map(str, spec.seeds)), "--steps",
            str(spec.steps), "--batch-size", str(spec.batch_size), "--lr", _num(spec.lr),
            "--d-model", str(spec.d_model), "--expert-layers", str(spec.expert_layers),
            "--lambdas", ",".join(map(_num, spec.lambdas)) or "none",
            "--ks", ",".join(map(str, spec.ks)) or "none", "--k-variant", spec.k_variant,
            "--eval-seeds", spec.eval_seeds, "--duration", _num(spec.duration),
            "--stack-episodes", str(spec.stack_episodes), "--stack-train-seeds",
            str(spec.stack_train_seeds), "--jobs", str(spec.jobs), "--parallel",
            str(spec.parallel), "--device", spec.device,
            "--num-threads", str(spec.num_threads)]
    if not spec.human:
        argv.append("--no-human")
    return argv
