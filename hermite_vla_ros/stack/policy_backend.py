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


def untrained_checkpoint(cfg: StackConfig, directory: str | Path | None = None) -> Path:
    """Write an untrained checkpoint of ``cfg.model`` for ``cfg.chunk`` and return its path."""
    from policy_server.checkpoint import create_untrained_checkpoint

    root = Path(directory) if directory is not None else Path(tempfile.mkdtemp(prefix="hvr_untrained_"))
    path = root / f"untrained_{cfg.model.variant}_T{cfg.chunk.T}_D{cfg.chunk.D}_seed{cfg.policy.seed}"
    if not path.exists():
        create_untrained_checkpoint(path, cfg.chunk, cfg.model, seed=cfg.policy.seed)
    return path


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
        from policy_server.local_policy import LocalPolicy

        ckpt = pc.checkpoint
        note = ""
        if not ckpt:
            ckpt = str(untrained_checkpoint(cfg))
            note = " (UNTRAINED: no policy.checkpoint configured; random seeded weights)"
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
