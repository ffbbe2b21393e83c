"""Refuse, at start-up, a policy whose cameras the configured driver does not publish. No rclpy.

An image policy's ``observation_spec`` names the cameras it needs and their frame size
(``images: {name: {"shape": [H, W, 3]}}``). The MuJoCo stand-in publishes
``/camera/<name>/image_raw`` for the cameras of its config
(:meth:`MujocoConfig.camera_names`) at ``driver.mujoco.camera_height`` x ``camera_width``. A
policy camera is fed by the driver camera ``policy.camera_map`` maps it to
(:meth:`PolicyNodeConfig.camera_source`).

A real arm is not checked (its cameras are published by their own nodes): the stack cannot
know them before they publish. Likewise a policy camera that
``policy.camera_map`` maps to a name the driver does not have is taken as an external camera
node's stream (``/camera/<name>/image_raw`` from another process) and is not checked.
"""
from __future__ import annotations

from hermite_vla_ros.config import StackConfig
from robot_drivers import registry as driver_registry

__all__ = ["check_cameras", "needed_cameras", "published_cameras"]


def needed_cameras(metadata: dict) -> dict[str, tuple[int, int]]:
    """Camera name -> (height, width) px of the policy's ``observation_spec`` (empty for a
    policy without images or without an ``observation_spec``)."""
    images = metadata.get("observation_spec", {}).get("images", {}) or {}
    return {name: (int(s["shape"][0]), int(s["shape"][1])) for name, s in images.items()}


def published_cameras(cfg: StackConfig) -> dict[str, tuple[int, int] | None]:
    """Stand-in camera name -> (height, width) px it publishes, read from the config (no
    driver is made); empty for a real arm (a backend the driver registry does not mark
    ``simulated``), whose cameras are other nodes' streams."""
    if not driver_registry.entry(cfg.driver.backend).simulated:
        return {}
    mj = cfg.driver.mujoco
    return {n: (int(mj.camera_height), int(mj.camera_width))
            for n in mj.camera_names(tuple(cfg.chunk.arms))}


def _fmt(size: tuple[int, int] | None) -> str:
    return "size unknown" if size is None else f"{size[0]}x{size[1]}"


def check_cameras(metadata: dict, cfg: StackConfig, where: str) -> None:
    """Raise ``ValueError`` (one line: what the policy needs, what the config publishes, what
    to change) when a camera of the policy is not published, or at another size.

    Args:
        metadata: the policy's metadata (``observation_spec``).
        cfg: the stack config (driver cameras, ``policy.camera_map``).
        where: names the policy in the message (e.g. ``checkpoint models/x``).
    """
    needed = needed_cameras(metadata)
    if not needed:
        return
    published = published_cameras(cfg)
    if not published:
        return
    missing, wrong = [], []
    for cam, size in needed.items():
        src = cfg.policy.camera_source(cam)
        label = cam if src == cam else f"{cam} (from driver camera {src})"
        if src not in published:
            if src != cam:
                continue  # mapped to an external camera node's stream: not the driver's
            missing.append(label)
        elif published[src] is not None and published[src] != size:
            wrong.append(f"{label} is {_fmt(published[src])}")
    if not missing and not wrong:
        return
    need = ", ".join(f"{c} {_fmt(s)}" for c, s in needed.items())
    have = ", ".join(f"{c} {_fmt(s)}" for c, s in published.items())
    problems = ([f"not published: {', '.join(missing)}"] if missing else []) + wrong
    raise ValueError(
        f"{where} needs cameras {need}, but driver.{cfg.driver.backend} publishes {have} "
        f"({'; '.join(problems)}); set the driver's cameras and frame size to the policy's "
        "(e.g. driver.mujoco.cameras, camera_height, camera_width), map a camera with "
        "policy.camera_map, or use a checkpoint trained on these cameras")
