"""Create the ``Policy`` backend ``policy_node`` runs (``policy.backend``). No rclpy.

- ``local``: :class:`policy_server.local_policy.LocalPolicy` from ``policy.checkpoint``; with
  no checkpoint configured, an *untrained* (randomly initialised, seeded) checkpoint of the
  configured model is created first, and :func:`create_policy` says so in its description.
- ``remote``: :class:`policy_server.server.client.WebsocketClientPolicy` against
  ``policy.url`` (or ``server.client.url``), with the client settings of ``server.client``;
  ``policy.server_ca_file`` (or ``server.client.ca_file``) verifies a ``wss://`` server.

Real-time chunking (``policy.rtc``) is the same for both: the committed prefix travels as the
optional observation key ``action_prefix`` (:mod:`vla_contracts.action_prefix`), which
``LocalPolicy`` reads in-process and the websocket client sends as part of the observation;
``policy_node`` sends it only to a policy whose metadata advertises ``rtc``
(:func:`hermite_vla_ros.policy.prefix.make_planner`), so a server that does not know the key
never receives it.
"""
from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

from hermite_vla_ros.config import StackConfig
from hermite_vla_ros.policy.camera_check import check_cameras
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
    returned unchanged so the loader reports them.

    Never raises for a missing ROS environment: without ``AMENT_PREFIX_PATH`` (no sourced
    install, e.g. a pip install run from the home directory) ament's lookup raises
    ``OSError``, and the share directory is simply not a candidate."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    candidate = Path(__file__).resolve().parents[2] / p
    if candidate.exists():  # a checkout: no ament lookup needed
        return candidate
    share = _share_directory()
    if share is not None and (share / p).exists():
        return share / p
    return p


def _share_directory() -> Path | None:
    """The installed package's share directory, or None when there is none to find: ament
    not importable, ``AMENT_PREFIX_PATH`` unset or empty (ament raises ``OSError``), or the
    package not in the index (``PackageNotFoundError``, a ``KeyError``/``LookupError``)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("hermite_vla_ros"))
    except (ImportError, LookupError, ValueError, OSError):
        return None


def create_policy(cfg: StackConfig) -> tuple[Policy, str]:
    """Build the configured backend; returns (policy, one-line description for logs).

    Raises:
        ValueError: unknown backend (lists the valid ones), a bad device, or a checkpoint
            whose chunk layout differs from ``cfg.chunk``.
        policy_server.checkpoint.CheckpointError: missing or corrupt checkpoint.
        policy_server.server.errors.ServerUnavailableError: no server at the URL (its
            subclass ``policy_server.server.tls.CertificateError``: TLS verification failed).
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
        from policy_server.models.text_cache import use_checkpoint

        use_checkpoint(ckpt)  # prompt embeddings cached with the checkpoint (no text encoder)
        policy = LocalPolicy.from_checkpoint(ckpt, device=pc.device, seed=pc.seed)
        check_policy_metadata(policy.metadata, cfg, f"checkpoint {ckpt}")
        for prompt in expected_instructions(cfg):  # embed now, not at the first chunk
            if not policy.prompt_ready(prompt):
                policy.prepare_prompt(prompt)
        return policy, f"local checkpoint {ckpt}{note}"
    if pc.backend == "remote":
        from policy_server.server.client import WebsocketClientPolicy

        client_cfg = remote_client_config(cfg)
        policy = WebsocketClientPolicy(client_cfg)
        check_policy_metadata(policy.metadata, cfg, f"policy server {client_cfg.url}")
        return policy, f"remote policy server {client_cfg.url}"
    raise ValueError(f"policy.backend = {pc.backend!r}: must be one of {list(BACKENDS)}")


def expected_instructions(cfg: StackConfig) -> tuple[str, ...]:
    """The instructions the configured run will send: ``policy.default_instruction``,
    ``run.instruction`` and, on the stand-in, those of ``driver.mujoco.tasks``. A local policy
    embeds them at start-up, so the first chunk of a task never waits for the text encoder."""
    prompts = [cfg.policy.default_instruction, cfg.run.instruction]
    if cfg.driver.backend == "mujoco":
        from robot_drivers.mujoco_sim.tasks import get_task

        prompts += [get_task(name).instruction for name in cfg.driver.mujoco.tasks]
    return tuple(dict.fromkeys(p for p in prompts if p))


def remote_client_config(cfg: StackConfig):
    """The ``remote`` backend's client settings: ``server.client`` with ``policy.url`` and
    ``policy.server_ca_file`` in place of its ``url`` / ``ca_file`` where they are set."""
    overrides = {"url": cfg.policy.url, "ca_file": cfg.policy.server_ca_file}
    return dataclasses.replace(cfg.server.client, **{k: v for k, v in overrides.items() if v})


def policy_objects(metadata: dict, cfg: StackConfig) -> tuple[str, ...]:
    """Scene objects whose poses policy_node feeds: ``policy.objects`` if set, else the
    policy's observation_spec (``objects.names``; none for an image policy)."""
    if cfg.policy.objects:
        return tuple(cfg.policy.objects)
    return tuple(metadata.get("observation_spec", {}).get("objects", {}).get("names", ()))


def check_checkpoint(cfg: StackConfig, path: str | Path) -> dict:
    """Check only (before any node starts): the device name of ``policy.device`` and the
    checkpoint at ``path``, loaded on the CPU without warm-up, with its chunk layout checked
    against ``cfg.chunk`` as :func:`create_policy` does. Returns the policy's metadata.

    Raises:
        ValueError: a bad device, a chunk layout that differs from ``cfg.chunk``, or cameras
            the driver does not publish (:func:`check_cameras`).
        policy_server.checkpoint.CheckpointError: missing, incomplete or corrupt checkpoint.
    """
    from policy_server.local_policy import LocalPolicy, resolve_device

    resolve_device(cfg.policy.device)
    ckpt = resolve_checkpoint(path)
    policy = LocalPolicy.from_checkpoint(ckpt, device="cpu", warmup=False, seed=cfg.policy.seed)
    check_policy_metadata(policy.metadata, cfg, f"checkpoint {ckpt}")
    return policy.metadata


def check_policy_metadata(metadata: dict, cfg: StackConfig, where: str) -> None:
    """Refuse a policy that does not fit the platform, the one check of :func:`create_policy`,
    :func:`check_checkpoint` and the launcher's preflight: its chunk layout
    (:func:`check_policy_layout`), the cameras it needs against those the driver publishes
    (:func:`check_cameras`) and the cameras the remote key map renames
    (:func:`policy_cameras`).

    Object poses are checked by the launcher's preflight only
    (:func:`hermite_vla_ros.stack.policy_checks.check_object_poses`): a pose nobody publishes
    is reported at run time by policy_node's readiness diagnostics when the launcher is
    bypassed.

    Args:
        metadata: the policy's metadata (``action_spec``, ``chunk``, ``observation_spec``).
        cfg: the stack config.
        where: names the policy in the message (``checkpoint <path>``, ``policy server <url>``).

    Raises:
        ValueError: one line naming ``where``, what the policy needs and what to change.
    """
    check_policy_layout(metadata, cfg, where)
    check_cameras(metadata, cfg, where)
    policy_cameras(metadata, cfg)


def policy_cameras(metadata: dict, cfg: StackConfig) -> tuple[str, ...]:
    """Cameras to feed the policy, in this order of precedence:

    1. ``policy.cameras`` when set;
    2. the ``images`` keys of the policy's ``observation_spec`` (none for a state policy);
    3. a policy that sends no ``observation_spec`` (openpi's servers send only model
       metadata): ``model.cameras`` when ``model.observation`` is ``images``, else none.

    Then every camera the remote key map (``server.client.key_map``) renames
    (``images/<name>=...``, or ``images=...``) must be among them.

    Raises:
        ValueError: one line saying what to set: the key map renames a camera that would not
            be fed (the server would get an observation without it and never answer).
    """
    if cfg.policy.cameras:
        cameras, source = tuple(cfg.policy.cameras), "policy.cameras"
    elif "observation_spec" in metadata:
        cameras = tuple(metadata["observation_spec"].get("images", {}))
        source = "the policy's observation_spec"
    elif cfg.model.observation == "images":
        cameras = tuple(cfg.model.cameras)
        source = "model.cameras (the policy sends no observation_spec)"
    else:
        cameras, source = (), f"model.observation = {cfg.model.observation!r} and no observation_spec"
    mapped = [entry.partition("=")[0].strip().strip("/") for entry in cfg.server.client.key_map]
    wanted = [m.split("/", 1)[1].split("/")[0] for m in mapped if m.startswith("images/")]
    missing = [c for c in wanted if c not in cameras]
    if missing or ("images" in mapped and not cameras):
        raise ValueError(
            f"server.client.key_map renames camera(s) {missing or ['images']}, but policy_node "
            f"feeds cameras {list(cameras)} (from {source}); set policy.cameras to the cameras "
            f"the policy server needs, e.g. policy.cameras: [{', '.join(missing or ['scene'])}]")
    return cameras


CHUNK_FIELDS_TO_MATCH = ("T", "K", "rate_hz", "arms", "frame_id")
"""Chunk fields the config must share with the policy (its metadata's ``chunk``): the
network predicts T steps on K Hermite segments at rate_hz for these arms, as deltas in
frame_id. ``W`` (steps executed per chunk) is the executor's choice and may differ."""


def check_policy_layout(metadata: dict, cfg: StackConfig, where: str) -> None:
    """Refuse a policy whose chunks differ from ``cfg.chunk`` (every differing field is named
    with both values); a remote policy without ``chunk`` metadata is checked on its
    ``action_spec`` (T, D, channel names) only.

    Raises:
        ValueError: naming ``where``, each field, the policy's value and the config's.
    """
    action = metadata.get("action_spec", {})
    want = {"T": cfg.chunk.T, "D": cfg.chunk.D}
    got = {k: action.get(k) for k in want}
    if any(v is not None and v != want[k] for k, v in got.items()):
        raise ValueError(f"{where} produces chunks {got}, but the config's chunk section needs {want}")
    names = action.get("channels")
    if names is not None and tuple(names) != cfg.chunk.joint_names:
        raise ValueError(f"{where} channels {list(names)} differ from the config's "
                         f"{list(cfg.chunk.joint_names)}")
    chunk = metadata.get("chunk")
    if isinstance(chunk, dict):
        ours = {"T": cfg.chunk.T, "K": cfg.chunk.K, "rate_hz": cfg.chunk.rate_hz,
                "arms": list(cfg.chunk.arms), "frame_id": cfg.chunk.frame_id}
        theirs = {k: list(v) if isinstance(v, (list, tuple)) else v for k, v in chunk.items()}
        bad = [f"chunk.{k} = {theirs[k]!r} in the policy but {ours[k]!r} in the config"
               for k in CHUNK_FIELDS_TO_MATCH if k in theirs and not _same(theirs[k], ours[k])]
        if bad:
            raise ValueError(f"{where} does not match the config's chunk section: "
                             + "; ".join(bad) + " (they must be equal; chunk.W may differ)")


def _same(a: object, b: object) -> bool:
    """Equal, with floats (``rate_hz``) equal to 1e-9 relative."""
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=1e-9)
    return a == b
