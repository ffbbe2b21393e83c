"""Checkpoints: a directory of safetensors + JSON, no pickle.

Layout of ``<dir>/``:

- ``config.json``: ``format``, ``format_version``, ``variant``, ``chunk`` (ChunkSpec fields),
  ``model`` (ModelConfig), ``params`` (name -> shape of every inference parameter), ``step``,
  ``torch_version``.
- ``model.safetensors``: the inference network's parameters only. For ``reg`` this is exactly
  the baseline's parameter set (the auxiliary head is not part of it).
- ``stats.safetensors``: normalisation statistics and DH quantisation ranges (float64).
- ``train_state.safetensors`` + ``train_state.json`` (optional, training checkpoints only):
  the Reg auxiliary head, AdamW moments, RNG states and the loop position, for ``--resume``.
  :func:`export_inference` copies a checkpoint without them.

Loading checks format, version, config and every parameter's name and shape, and raises
:class:`CheckpointError` naming the file and the mismatch.
"""
from __future__ import annotations

import dataclasses
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.numpy import load_file as load_np
from safetensors.numpy import save_file as save_np
from safetensors.torch import load_file as load_torch
from safetensors.torch import save_file as save_torch

from vla_contracts.chunk_spec import ChunkSpec
from policy_server.models.config import ModelConfig
from policy_server.models.inputs import model_state_dim
from policy_server.models.nets import PolicyNet, build_net
from policy_server.normalization import QuantileNormalizer, Stats

FORMAT = "hermite-vla-checkpoint"
FORMAT_VERSION = 1
CONFIG_FILE, MODEL_FILE, STATS_FILE = "config.json", "model.safetensors", "stats.safetensors"
TRAIN_FILE, TRAIN_META = "train_state.safetensors", "train_state.json"


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, from an unsupported version, or does not match."""


@dataclass
class LoadedCheckpoint:
    """What :func:`load_checkpoint` returns."""

    path: Path
    net: PolicyNet
    spec: ChunkSpec
    model: ModelConfig
    stats: Stats
    step: int


def spec_to_dict(spec: ChunkSpec) -> dict[str, Any]:
    d = dataclasses.asdict(spec)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def spec_from_dict(d: dict[str, Any]) -> ChunkSpec:
    known = {f.name for f in dataclasses.fields(ChunkSpec)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"unknown chunk key(s) {unknown}; known keys: {sorted(known)}")
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    return ChunkSpec(**kw)


def param_shapes(net: torch.nn.Module) -> dict[str, list[int]]:
    """Name -> shape of every persistent tensor of ``net`` (its state dict)."""
    return {k: list(v.shape) for k, v in net.state_dict().items()}


def save_checkpoint(path: str | Path, net: PolicyNet, spec: ChunkSpec, model: ModelConfig,
                    stats: Stats, step: int = 0,
                    train_tensors: dict[str, torch.Tensor] | None = None,
                    train_meta: dict[str, Any] | None = None) -> Path:
    """Write a checkpoint directory (created if needed; existing files are replaced).

    Returns:
        The directory path.
    """
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to("cpu").contiguous() for k, v in net.state_dict().items()}
    save_torch(state, str(out / MODEL_FILE), metadata={"format": FORMAT})
    arrays = {k: np.ascontiguousarray(v) for k, v in stats.to_arrays().items()}
    save_np(arrays, str(out / STATS_FILE), metadata={"format": FORMAT})
    config = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "variant": model.variant,
        "chunk": spec_to_dict(spec), "model": model.to_dict(), "params": param_shapes(net),
        "step": int(step), "torch_version": torch.__version__,
    }
    (out / CONFIG_FILE).write_text(json.dumps(config, indent=1) + "\n")
    if train_tensors is not None:
        tensors = {k: v.detach().to("cpu").contiguous() for k, v in train_tensors.items()}
        save_torch(tensors, str(out / TRAIN_FILE))
        (out / TRAIN_META).write_text(json.dumps(train_meta or {}, indent=1) + "\n")
    else:
        for name in (TRAIN_FILE, TRAIN_META):
            (out / name).unlink(missing_ok=True)
    return out


def read_config(path: str | Path) -> dict[str, Any]:
    """Read and version-check ``config.json`` of a checkpoint directory."""
    root = Path(path)
    cfg_file = root / CONFIG_FILE
    if not root.is_dir():
        raise CheckpointError(f"checkpoint {root} is not a directory (expected {CONFIG_FILE}, "
                              f"{MODEL_FILE}, {STATS_FILE} inside)")
    for name in (CONFIG_FILE, MODEL_FILE, STATS_FILE):
        if not (root / name).is_file():
            raise CheckpointError(f"checkpoint {root} lacks {name}; present: "
                                  f"{sorted(p.name for p in root.iterdir())}")
    try:
        config = json.loads(cfg_file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{cfg_file}: not valid JSON ({exc})") from None
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise CheckpointError(f"{cfg_file}: not a {FORMAT!r} config (format="
                              f"{config.get('format') if isinstance(config, dict) else None!r})")
    version = config.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(f"{cfg_file}: format_version {version!r} is not supported; this "
                              f"build reads format_version {FORMAT_VERSION}")
    for key in ("chunk", "model", "params"):
        if key not in config:
            raise CheckpointError(f"{cfg_file}: missing key {key!r}")
    return config


def _compare_params(where: Path, expected: dict[str, list[int]],
                    found: dict[str, list[int]]) -> None:
    missing = sorted(set(expected) - set(found))
    extra = sorted(set(found) - set(expected))
    wrong = sorted(k for k in set(expected) & set(found) if list(expected[k]) != list(found[k]))
    if missing or extra or wrong:
        parts = []
        if missing:
            parts.append(f"missing {missing[:5]}{' ...' if len(missing) > 5 else ''}")
        if extra:
            parts.append(f"unexpected {extra[:5]}{' ...' if len(extra) > 5 else ''}")
        for k in wrong[:5]:
            parts.append(f"{k}: file {found[k]} vs model {expected[k]}")
        raise CheckpointError(f"{where}: parameters do not match the configured model ("
                              + "; ".join(parts) + ")")


def _check_finite(where: Path, kind: str, tensors: dict[str, torch.Tensor]) -> None:
    """Refuse NaN or infinite values in a checkpoint's tensors, naming the first tensor (in
    name order), how many of its values are bad and how many tensors are affected."""
    bad = {}
    for name in sorted(tensors):
        t = tensors[name]
        if t.is_floating_point() or t.is_complex():
            n = int((~torch.isfinite(t)).sum())
            if n:
                bad[name] = (n, t.numel())
    if bad:
        name, (n, total) = next(iter(bad.items()))
        more = f" (and {len(bad) - 1} more {kind}s)" if len(bad) > 1 else ""
        raise CheckpointError(f"{where}: {kind} {name!r} holds {n} NaN or infinite value(s) of "
                              f"{total}{more}; the checkpoint is damaged: re-export or "
                              "retrain it")


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> LoadedCheckpoint:
    """Load a checkpoint into a freshly built inference network (eval mode).

    Raises:
        CheckpointError: missing files, bad JSON, wrong format/version, invalid config,
            corrupt safetensors, or parameter names/shapes that do not match the config.
    """
    root = Path(path)
    config = read_config(root)
    try:
        spec = spec_from_dict(config["chunk"])
        model = ModelConfig.from_dict(config["model"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{root / CONFIG_FILE}: invalid config: {exc}") from None
    try:
        weights = load_torch(str(root / MODEL_FILE))
        arrays = load_np(str(root / STATS_FILE))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"{root}: corrupt safetensors file ({exc})") from None
    net = build_net(spec, model)
    _compare_params(root / CONFIG_FILE, param_shapes(net), config["params"])
    _compare_params(root / MODEL_FILE, param_shapes(net),
                    {k: list(v.shape) for k, v in weights.items()})
    _check_finite(root / MODEL_FILE, "weight", weights)
    _check_finite(root / STATS_FILE, "statistics array",
                  {k: torch.from_numpy(np.asarray(v)) for k, v in arrays.items()})
    try:
        stats = Stats.from_arrays(arrays)
    except ValueError as exc:
        raise CheckpointError(f"{root / STATS_FILE}: {exc}") from None
    state_dim = model_state_dim(spec, model)
    if stats.action.channels != spec.D or stats.state.channels != state_dim:
        raise CheckpointError(
            f"{root / STATS_FILE}: stats have {stats.action.channels} action / "
            f"{stats.state.channels} state channels, chunk and model.observation="
            f"{model.observation!r} need {spec.D} / {state_dim}")
    if stats.theta_lo.shape != (net.basis.n_coef, spec.D_c):
        raise CheckpointError(f"{root / STATS_FILE}: theta range shape {stats.theta_lo.shape}, "
                              f"expected {(net.basis.n_coef, spec.D_c)}")
    net.load_state_dict(weights, strict=True)
    net.load_stats(stats)
    net.to(device).eval()
    return LoadedCheckpoint(root, net, spec, model, stats, int(config.get("step", 0)))


def read_train_state(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Training-only tensors and loop metadata of a checkpoint (for ``--resume``).

    Raises:
        CheckpointError: the checkpoint was exported for inference (no train state) or the
            file is corrupt.
    """
    root = Path(path)
    if not (root / TRAIN_FILE).is_file() or not (root / TRAIN_META).is_file():
        raise CheckpointError(f"{root} has no {TRAIN_FILE} / {TRAIN_META}: it is an inference "
                              "export and cannot be resumed; pass a training checkpoint")
    try:
        return load_torch(str(root / TRAIN_FILE)), json.loads((root / TRAIN_META).read_text())
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"{root}: corrupt train state ({exc})") from None


def export_inference(src: str | Path, dst: str | Path) -> Path:
    """Copy the inference part of a checkpoint (config, weights, stats) to ``dst``."""
    read_config(src)
    out = Path(dst)
    out.mkdir(parents=True, exist_ok=True)
    for name in (CONFIG_FILE, MODEL_FILE, STATS_FILE):
        shutil.copyfile(Path(src) / name, out / name)
    return out


def default_stats(spec: ChunkSpec, model: ModelConfig, smooth_scale: float = 1.0) -> Stats:
    """Plausible statistics for an untrained checkpoint: deltas in +-1 cm (or rad) per step
    times ``smooth_scale``, gripper [0, 1], state in [-1, 1], basis coordinates in [-3, 3]
    normalised units."""
    lo = np.full(spec.D, -0.01 * smooth_scale)
    hi = np.full(spec.D, 0.01 * smooth_scale)
    lo[list(spec.gripper_index)], hi[list(spec.gripper_index)] = 0.0, 1.0
    n_state = model_state_dim(spec, model)
    from policy_server.bases import make_basis

    n = make_basis(model.basis, spec.T, spec.K).n_coef
    return Stats(QuantileNormalizer(lo, hi),
                 QuantileNormalizer(np.full(n_state, -1.0), np.full(n_state, 1.0)),
                 np.full((n, spec.D_c), -3.0), np.full((n, spec.D_c), 3.0))


def create_untrained_checkpoint(path: str | Path, spec: ChunkSpec, model: ModelConfig,
                                seed: int = 0, smooth_scale: float = 1.0) -> Path:
    """Write a real, randomly initialised checkpoint (seeded) for tests and smoke runs.

    Args:
        path: checkpoint directory to write.
        spec: chunk layout.
        model: model configuration (``build_net`` input).
        seed: torch seed of the random weights (the global RNG is left untouched).
        smooth_scale: factor on the smooth channels' action range of :func:`default_stats`
            (1 = the defaults, +-1 cm / rad per step; the stack's untrained policy uses 0.2 so
            its random chunks stay inside the executor's per-step limits).
    """
    if not smooth_scale > 0:
        raise ValueError(f"smooth_scale must be > 0, got {smooth_scale}")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = build_net(spec, model)
    return save_checkpoint(path, net, spec, model, default_stats(spec, model, smooth_scale),
                           step=0)
