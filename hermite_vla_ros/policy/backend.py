"""Create the ``Policy`` backend ``policy_node`` runs (``policy.backend``). No rclpy.

- ``local``: :class:`policy_server.local_policy.LocalPolicy` from ``policy.checkpoint``; with
  no checkpoint configured, an *untrained* (randomly initialised, seeded) checkpoint of the
  configured model is created first, and :func:`create_policy` says so in its description.
- ``remote``: :class:`policy_server.server.client.WebsocketClientPolicy` against
  ``policy.url`` (or ``server.client.url``), with the client settings of ``server.client``.
"""
from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

from hermite_vla_ros.config import StackConfig
from policy_server.policy import Policy

BACKENDS = ("local", "remote")


UNTRAINED_ACTION_SCALE = 0.2  # smooth-channel range of an untrained checkpoint, x default


def untrained_checkpoint(cfg: StackConfig, directory: str | Path | None = None) -> Path:
    """Write an untrained checkpoint of ``cfg.model`` for ``cfg.chunk`` and return its path.

    Weights are random (seeded with ``policy.seed``); the action statistics are the
    checkpoint module's defaults with the smooth channels' range scaled by
    ``UNTRAINED_ACTION_SCALE`` (+-2 mm and +-2 mrad per step), so the random chunks stay well
    inside the executor's per-step limits and the stack actually moves the arm.
    """
    from policy_server.checkpoint import create_untrained_checkpoint

    root = Path(directory) if directory is not None else Path(tempfile.mkdtemp(prefix="hvr_untrained_"))
    name = f"untrained_{cfg.model.variant}_T{cfg.chunk.T}_D{cfg.chunk.D}_seed{cfg.policy.seed}"
    path = root / name
    if (path / "config.json").exists():
        return path
    return create_untrained_checkpoint(path, cfg.chunk, cfg.model, seed=cfg.policy.seed,
                                       smooth_scale=UNTRAINED_ACTION_SCALE)


def resolve_checkpoint(path: str | Path) -> Path:
    """Find a checkpoint directory: as given (absolute or relative to the working directory),
    else relative to the source tree (``models/...`` in a checkout), else under the installed
    package's share directory (``ros2 run`` after ``colcon build``). Unresolvable paths are
    returned unchanged so the loader reports them."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    candidates = [Path(__file__).resolve().parents[2] / p]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory("hermite_vla_ros")) / p)
    except (ImportError, LookupError, ValueError):
        pass
    return next((c for c in candidates if c.exists()), p)


def create_policy(cfg: StackConfig) -> tuple[Policy, str]:
    """Build the configured backend; returns (policy, one-line description for logs).

    Raises:
        ValueError: unknown backend (lists the valid ones), a bad device, or a checkpoint
            whose chunk layout differs from ``cfg.chunk``.
        policy_server.checkpoint.CheckpointError: missing or corrupt checkpoint.
        policy_server.server.errors.ServerUnavailableError: no server at the URL.
    """
    pc = cfg.policy
    if pc.backend == "local":
        import torch

        from policy_server.local_policy import LocalPolicy

        if pc.torch_threads:
            torch.set_num_threads(pc.torch_threads)
        ckpt = pc.checkpoint
        note = ""
        if not ckpt:
            ckpt = str(untrained_checkpoint(cfg))
            note = " (UNTRAINED: no policy.checkpoint configured; random seeded weights)"
        else:
            ckpt = str(resolve_checkpoint(ckpt))
        policy = LocalPolicy.from_checkpoint(ckpt, device=pc.device, seed=pc.seed)
        _check_layout(policy.metadata, cfg, f"checkpoint {ckpt}")
        return policy, f"local checkpoint {ckpt}{note}"
    if pc.backend == "remote":
        from policy_server.server.client import WebsocketClientPolicy

        client_cfg = cfg.server.client
        if pc.url:
            client_cfg = dataclasses.replace(client_cfg, url=pc.url)
        policy = WebsocketClientPolicy(client_cfg)
        _check_layout(policy.metadata, cfg, f"policy server {client_cfg.url}")
        return policy, f"remote policy server {client_cfg.url}"
    raise ValueError(f"policy.backend = {pc.backend!r}: must be one of {list(BACKENDS)}")


def policy_cameras(metadata: dict, cfg: StackConfig) -> tuple[str, ...]:
    """Cameras to feed: ``policy.cameras`` if set, else the policy's observation_spec."""
    if cfg.policy.cameras:
        return tuple(cfg.policy.cameras)
    spec = metadata.get("observation_spec", {}).get("images", {})
    return tuple(spec)


def _check_layout(metadata: dict, cfg: StackConfig, where: str) -> None:
    action = metadata.get("action_spec", {})
    want = {"T": cfg.chunk.T, "D": cfg.chunk.D}
    got = {k: action.get(k) for k in want}
    if any(v is not None and v != want[k] for k, v in got.items()):
        raise ValueError(f"{where} produces chunks {got}, but the config's chunk section needs {want}")
    names = action.get("channels")
    if names is not None and tuple(names) != cfg.chunk.joint_names:
        raise ValueError(f"{where} channels {list(names)} differ from the config's "
                         f"{list(cfg.chunk.joint_names)}")
