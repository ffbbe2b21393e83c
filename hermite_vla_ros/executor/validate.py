"""Chunk validation: shape, finiteness, per-step delta bounds, gripper range, and the timing
checks of a chunk against the executor's clock and chunks (numpy only)."""
from __future__ import annotations

import numpy as np

from hermite_vla_ros.executor.config import ExecutorConfig
from vla_contracts.rotations import euler_xyz_to_quat, quat_to_rotvec
from vla_contracts.chunk_spec import ChunkSpec


def check_chunk(chunk: object, spec: ChunkSpec, cfg: ExecutorConfig) -> tuple[str, str]:
    """Validate one chunk.

    Args:
        chunk: candidate chunk, expected ``(T, D)`` float.
        spec: chunk layout.
        cfg: executor limits (per-step delta bounds).

    Returns:
        ``("", "")`` when valid, else ``(reason, detail)`` with reason one of ``bad_shape``,
        ``non_finite``, ``delta_too_large``, ``gripper_out_of_range``.
    """
    try:
        a = np.asarray(chunk, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        return "bad_shape", f"chunk is not a numeric array ({exc}); expected shape (T={spec.T}, D={spec.D})"
    if a.shape != (spec.T, spec.D):
        return "bad_shape", f"chunk has shape {a.shape}; expected (T={spec.T}, D={spec.D}) with channels {list(spec.joint_names)}"
    bad = ~np.isfinite(a)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        return "non_finite", f"chunk[{i}, {j}] ({spec.joint_names[j]}) = {a[i, j]}; every value must be finite"
    n = len(spec.arms)
    per_arm = a.reshape(spec.T, n, 7)
    step = np.linalg.norm(per_arm[:, :, 0:3], axis=-1)
    if step.max() > cfg.max_step_translation_m:
        i, k = np.unravel_index(np.argmax(step), step.shape)
        return "delta_too_large", (
            f"step {i} of arm {spec.arms[k]!r} translates {step[i, k]:.4g} m; allowed per step: "
            f"<= executor.max_step_translation_m = {cfg.max_step_translation_m} m")
    angle = np.linalg.norm(quat_to_rotvec(euler_xyz_to_quat(per_arm[:, :, 3:6])), axis=-1)
    if angle.max() > cfg.max_step_rotation_rad:
        i, k = np.unravel_index(np.argmax(angle), angle.shape)
        return "delta_too_large", (
            f"step {i} of arm {spec.arms[k]!r} rotates {angle[i, k]:.4g} rad; allowed per step: "
            f"<= executor.max_step_rotation_rad = {cfg.max_step_rotation_rad} rad")
    g = per_arm[:, :, 6]
    if g.min() < -1e-6 or g.max() > 1 + 1e-6:
        i, k = np.unravel_index(np.argmax(np.abs(g - 0.5)), g.shape)
        return "gripper_out_of_range", (
            f"step {i} of arm {spec.arms[k]!r} has gripper {g[i, k]:.4g}; allowed: [0, 1] "
            f"(0 = open, 1 = closed)")
    return "", ""


def elapsed_steps(stamp: float, now: float, spec: ChunkSpec) -> int:
    """Steps of a chunk stamped ``stamp`` scheduled strictly before ``now`` (step i at
    ``stamp + (i + 1) dt``)."""
    return int(min(max(np.ceil((now - stamp) / spec.dt - 1e-6) - 1, 0), spec.T))


def check_timing(stamp: float, now: float, spec: ChunkSpec, cfg: ExecutorConfig,
                 newest_stamp: float | None, pending_stamp: float | None) -> tuple[str, str, int]:
    """Timing admission of a chunk stamped ``stamp`` (s) arriving at ``now`` (s).

    Args:
        newest_stamp: stamp of the newest chunk in use (None = none).
        pending_stamp: stamp of the chunk waiting to take over (None = none).

    Returns:
        ``(reason, detail, elapsed_steps)``; reason "" when admissible, else one of
        ``future_stamp``, ``stale``, ``older_than_current``, ``out_of_order``, ``too_late``.
    """
    skipped = elapsed_steps(stamp, now, spec)
    if stamp > now + cfg.future_tolerance_s:
        return "future_stamp", (f"stamp {stamp:.4f} s is {stamp - now:.4f} s after now; allowed "
                                f"<= executor.future_tolerance_s = {cfg.future_tolerance_s} s"), skipped
    if now - stamp > cfg.max_chunk_age_s:
        return "stale", (f"observation is {now - stamp:.4f} s old; allowed <= "
                         f"executor.max_chunk_age_s = {cfg.max_chunk_age_s} s"), skipped
    if newest_stamp is not None and stamp <= newest_stamp:
        return "older_than_current", (f"stamp {stamp:.4f} s <= stamp {newest_stamp:.4f} s of the "
                                      f"chunk in use"), skipped
    if pending_stamp is not None and stamp <= pending_stamp:
        return "out_of_order", (f"stamp {stamp:.4f} s <= stamp {pending_stamp:.4f} s of the "
                                f"waiting chunk"), skipped
    if spec.T - skipped < cfg.min_remaining_steps:
        return "too_late", (f"{skipped} of {spec.T} steps already elapsed; need >= "
                            f"executor.min_remaining_steps = {cfg.min_remaining_steps} left"), skipped
    return "", "", skipped
