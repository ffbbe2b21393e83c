"""Chunk validation: shape, finiteness, per-step delta bounds, gripper range, and the timing
checks of a chunk against the executor's clock and chunks (numpy only)."""
from __future__ import annotations

import math

import numpy as np

from hermite_vla_ros.executor.config import ExecutorConfig
from vla_contracts.rotations import euler_xyz_to_quat, quat_to_rotvec
from vla_contracts.chunk_spec import ChunkSpec

REAL_KINDS = "fiu"
"""numpy dtype kinds a chunk may have: real float, signed or unsigned integer."""
_KIND_NAMES = {"c": "complex", "O": "object", "b": "bool", "U": "string", "S": "bytes",
               "V": "void", "M": "datetime", "m": "timedelta"}
_EULER_AXES = ("roll (x)", "pitch (y)", "yaw (z)")


def check_chunk(chunk: object, spec: ChunkSpec, cfg: ExecutorConfig) -> tuple[str, str]:
    """Validate one chunk.

    Args:
        chunk: candidate chunk, expected ``(T, D)`` float.
        spec: chunk layout.
        cfg: executor limits (per-step delta bounds).

    Returns:
        ``("", "")`` when valid, else ``(reason, detail)`` with reason one of ``bad_shape``
        (also a dtype that is not a real float or integer: complex, object, bool, strings),
        ``non_finite``, ``delta_too_large``, ``gripper_out_of_range``.
    """
    try:
        raw = np.asarray(chunk)  # no dtype forced: a cast would drop imaginary parts
    except (TypeError, ValueError) as exc:
        return "bad_shape", f"chunk is not a numeric array ({exc}); expected shape (T={spec.T}, D={spec.D})"
    if raw.dtype.kind not in REAL_KINDS:
        return "bad_shape", (f"chunk has dtype {raw.dtype} ({_KIND_NAMES.get(raw.dtype.kind, 'other')}), not a "
                             f"real numeric array; allowed: real float or integer, shape "
                             f"(T={spec.T}, D={spec.D})")
    a = raw.astype(np.float64)
    if a.shape != (spec.T, spec.D):
        return "bad_shape", f"chunk has shape {a.shape}; expected (T={spec.T}, D={spec.D}) with channels {list(spec.joint_names)}"
    n = len(spec.arms)
    per_arm = a.reshape(spec.T, n, 7)
    if surely_valid(a, per_arm, cfg):
        return "", ""
    return exact_value_checks(a, per_arm, spec, cfg)


def exact_value_checks(a: np.ndarray, per_arm: np.ndarray, spec: ChunkSpec,
                       cfg: ExecutorConfig) -> tuple[str, str]:
    """The value checks of :func:`check_chunk` one by one, naming the first failure, on the
    float chunk ``a`` (T, D) and its view ``per_arm`` (T, n, 7)."""
    bad = ~np.isfinite(a)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        return "non_finite", f"chunk[{i}, {j}] ({spec.joint_names[j]}) = {a[i, j]}; every value must be finite"
    step = np.linalg.norm(per_arm[:, :, 0:3], axis=-1)
    if step.max() > cfg.max_step_translation_m:
        i, k = np.unravel_index(np.argmax(step), step.shape)
        return "delta_too_large", (
            f"step {i} of arm {spec.arms[k]!r} translates {step[i, k]:.4g} m; allowed per step: "
            f"<= executor.max_step_translation_m = {cfg.max_step_translation_m} m")
    euler = per_arm[:, :, 3:6]
    # each Euler component on its own first: the geodesic angle of a 2 pi step is ~0
    comp = np.abs(euler)
    if comp.max() > cfg.max_step_rotation_rad:
        i, k, j = np.unravel_index(np.argmax(comp), comp.shape)
        return "delta_too_large", (
            f"step {i} of arm {spec.arms[k]!r} rotates {comp[i, k, j]:.4g} rad about "
            f"{_EULER_AXES[j]} (Euler xyz); allowed per step and per axis: "
            f"<= executor.max_step_rotation_rad = {cfg.max_step_rotation_rad} rad "
            f"(multiples of 2 pi included)")
    angle = np.linalg.norm(quat_to_rotvec(euler_xyz_to_quat(euler)), axis=-1)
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


SURE_MARGIN = 1e-9
"""Relative margin of :func:`surely_valid` below each bound (far above its rounding)."""


def surely_valid(a: np.ndarray, per_arm: np.ndarray, cfg: ExecutorConfig) -> bool:
    """True when the chunk passes every value check of :func:`check_chunk` with a margin:
    the same bounds in a dozen numpy calls instead of fifty (a chunk is validated on its
    submission, which at 1 kHz has to fit between two ticks). The geodesic angle of a step
    ``from_euler("xyz", e)`` is ``2 acos |w|`` with ``w = cx cy cz + sx sy sz`` (cosines and
    sines of the half angles), so ``angle <= max`` is ``|w| >= cos(max / 2)``. False means
    "not sure" (including within the margin of a bound): the exact checks decide and name
    what is wrong."""
    if not math.isfinite(float(a.sum())):
        return False
    x = per_arm[:, :, 0:3]
    if float(np.einsum("tni,tni->tn", x, x).max()) > (cfg.max_step_translation_m
                                                      * (1 - SURE_MARGIN)) ** 2:
        return False
    e = per_arm[:, :, 3:6]
    r = cfg.max_step_rotation_rad * (1 - SURE_MARGIN)
    if float(np.abs(e).max()) > r:
        return False
    half = e * 0.5
    w = np.abs(np.cos(half).prod(axis=-1) + np.sin(half).prod(axis=-1))
    if float(w.min()) < math.cos(min(r, math.pi) / 2) + SURE_MARGIN:
        return False
    g = per_arm[:, :, 6]
    return float(g.min()) >= -1e-6 and float(g.max()) <= 1 + 1e-6


def _stamp_problem(stamp: object, now: object) -> str:
    """Why ``stamp`` / ``now`` (s) cannot be used for timing, or "" when they can."""
    try:
        stamp_s, now_s = float(stamp), float(now)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return (f"stamp {stamp!r} / now {now!r} is not a number; allowed: a finite stamp "
                f">= 0 s and a finite now")
    if not math.isfinite(now_s):
        return f"executor clock now = {now_s} s is not finite; allowed: a finite now"
    if not math.isfinite(stamp_s) or stamp_s < 0:
        return f"stamp {stamp_s} s is not a valid time; allowed: a finite stamp >= 0 s"
    return ""


def elapsed_steps(stamp: float, now: float, spec: ChunkSpec) -> int:
    """Steps of a chunk stamped ``stamp`` scheduled strictly before ``now`` (step i at
    ``stamp + (i + 1) dt``)."""
    return int(min(max(math.ceil((now - stamp) / spec.dt - 1e-6) - 1, 0), spec.T))


def check_timing(stamp: float, now: float, spec: ChunkSpec, cfg: ExecutorConfig,
                 newest_stamp: float | None, pending_stamp: float | None) -> tuple[str, str, int]:
    """Timing admission of a chunk stamped ``stamp`` (s) arriving at ``now`` (s).

    Args:
        newest_stamp: stamp of the newest chunk in use (None = none).
        pending_stamp: stamp of the chunk waiting to take over (None = none).

    Returns:
        ``(reason, detail, elapsed_steps)``; reason "" when admissible, else one of
        ``bad_stamp`` (``stamp`` not a finite number >= 0 s, or ``now`` not finite; checked
        first, never raises), ``future_stamp``, ``stale``, ``older_than_current``,
        ``out_of_order``, ``too_late``.
    """
    problem = _stamp_problem(stamp, now)
    if problem:
        return "bad_stamp", problem, 0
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
