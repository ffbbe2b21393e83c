"""Synthetic chunk streams with jumping seams, the seam ratio rho, and a fake-clock run.

Used by ``hermite-vla bench-executor`` and the executor tests (no ROS, no policy); the loop
itself is :mod:`hermite_vla_ros.bench.fake_clock`.

A *flat policy* stand-in: each chunk predicts per-step deltas of a smooth base motion (a
circle in x/y plus a slow yaw) with a per-chunk velocity bias (independent per chunk, so
consecutive chunks disagree and their seams jump) and small per-step noise. Chunk ``k``
answers the executor's ``k``-th request; it is conditioned on the observation at the
request time and arrives ``latency_s`` later (``warmup_latency_s`` for the first one). The
randomness of chunk ``k`` depends only on ``(seed, k)``, so runs with different strategies
see the same chunks.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hermite_vla_ros.analysis import metrics as M
from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.bench.fake_clock import fake_clock
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose

HOME = Pose(np.array([0.45, 0.0, 0.35]), np.array([1.0, 0.0, 0.0, 0.0]))


@dataclass(frozen=True)
class FlatPolicy:
    """Chunk generator (see module docstring). Units: m, rad, s.

    Attributes:
        radius_m: radius of the base circle.
        period_s: period of the base circle.
        yaw_rate: base yaw rate (rad/s).
        sigma_bias: per-chunk translation velocity bias, std per axis (m per step).
        sigma_noise: per-step translation noise, std per axis (m per step).
        sigma_rot_bias: per-chunk rotation bias, std per axis (rad per step).
        seed: base seed.
    """

    radius_m: float = 0.08
    period_s: float = 8.0
    yaw_rate: float = 0.05
    sigma_bias: float = 4e-4
    sigma_noise: float = 1e-4
    sigma_rot_bias: float = 5e-4
    seed: int = 0

    def chunk(self, k: int, stamp: float, spec: ChunkSpec) -> np.ndarray:
        """Chunk number ``k`` conditioned at ``stamp`` (s): (T, D)."""
        rng = np.random.default_rng([self.seed, k])
        n = len(spec.arms)
        w = 2 * np.pi / self.period_s
        t = stamp + (np.arange(spec.T) + 1) * spec.dt
        base = np.stack([-np.sin(w * t), np.cos(w * t), np.zeros_like(t)], axis=-1) * (
            w * self.radius_m * spec.dt)
        out = np.zeros((spec.T, n, 7))
        for a in range(n):
            out[:, a, 0:3] = base + rng.normal(0, self.sigma_bias, 3) + rng.normal(
                0, self.sigma_noise, (spec.T, 3))
            out[:, a, 3:6] = rng.normal(0, self.sigma_rot_bias, 3)
            out[:, a, 5] += self.yaw_rate * spec.dt
            out[:, a, 6] = 1.0 if stamp > 2.0 else 0.0
        return out.reshape(spec.T, spec.D)


@dataclass
class StreamResult:
    """Everything a fake-clock run produced.

    Attributes:
        times: tick times (N,) s.
        positions: commanded positions (N, n_arms, 3) m.
        quats: commanded orientations (N, n_arms, 4).
        seams: (N,) True on the first tick of each new chunk.
        running: (N,) True while the executor state was ``running``.
        unblended: (N, n_arms, 3) position of the newest chunk's own path at each tick (nan
            when no chunk is in use): the un-blended path.
        tick_s: wall-clock compute time of each ``tick`` call (N,) s.
        submit_s: wall-clock compute time of each ``submit`` call (M,) s.
        tick_cpu_s, submit_cpu_s: the same as thread CPU time (s; without waits for a core).
        after_s: wall-clock time of the ``after_tick`` call after each tick (N,) s (work for
            later ticks, once the command is out).
        executor: the executor after the run (stats, latency estimate).
        braked: (N,) True where the final limiter braked before the workspace box.
    """

    times: np.ndarray
    positions: np.ndarray
    quats: np.ndarray
    seams: np.ndarray
    running: np.ndarray
    unblended: np.ndarray
    tick_s: np.ndarray
    submit_s: np.ndarray
    executor: ChunkExecutor
    submits: list = field(default_factory=list)
    tick_cpu_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    submit_cpu_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    after_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    braked: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


@dataclass(frozen=True)
class FlatSource:
    """:class:`FlatPolicy` answering requests after a fixed latency (a
    :class:`~hermite_vla_ros.bench.fake_clock.ChunkSource`).

    Attributes:
        policy: the chunk generator.
        spec: chunk layout.
        latency_s: request -> chunk latency (s).
        warmup_latency_s: latency of the first chunk (None: ``latency_s``).
    """

    policy: FlatPolicy
    spec: ChunkSpec
    latency_s: float = 0.1
    warmup_latency_s: float | None = None

    def answer(self, k: int, stamp: float) -> tuple[float, np.ndarray]:
        lat = self.warmup_latency_s if (k == 0 and self.warmup_latency_s is not None) \
            else self.latency_s
        return stamp + lat, self.policy.chunk(k, stamp, self.spec)


def run_stream(spec: ChunkSpec, cfg: ExecutorConfig, duration_s: float,
               policy: FlatPolicy | None = None, latency_s: float = 0.1,
               warmup_latency_s: float | None = None, max_chunks: int | None = None,
               home: Pose = HOME) -> StreamResult:
    """Run the executor on a fake clock (:func:`~hermite_vla_ros.bench.fake_clock.
    fake_clock`, ticks at ``i / control rate``, i = 1, 2, ...) against :class:`FlatPolicy`
    answering its requests.

    Args:
        spec: chunk layout.
        cfg: executor config (strategy, rate, limits).
        duration_s: simulated time (s).
        policy: chunk generator (default :class:`FlatPolicy`).
        latency_s: request -> chunk latency (s).
        warmup_latency_s: latency of the first chunk (default ``latency_s``).
        max_chunks: stop answering requests after this many chunks (watchdog scenarios).
        home: initial pose of every arm.
    """
    source = FlatSource(policy or FlatPolicy(), spec, latency_s, warmup_latency_s)
    ex = ChunkExecutor(spec, cfg)
    h = ex.control_period
    ex.reset({a: home for a in spec.arms}, {a: 0.0 for a in spec.arms}, 0.0)
    ex.start(0.0)
    n = int(round(duration_s / h))
    times, pos, quat, seams, running, tick_s, submits = [], [], [], [], [], [], []
    unblended, submit_s, tick_cpu, submit_cpu, after_s, braked = [], [], [], [], [], []
    brakes = 0
    for tick in fake_clock(ex, (i * h for i in range(1, n + 1)), source, max_chunks=max_chunks):
        now, cmd = tick.now, tick.cmd
        braked.append(ex.stats.limit_hits["workspace_brake"] != brakes)
        brakes = ex.stats.limit_hits["workspace_brake"]
        submits += [s.result for s in tick.submitted]
        submit_s += [s.seconds for s in tick.submitted]
        submit_cpu += [s.cpu_seconds for s in tick.submitted]
        tick_s.append(tick.seconds)
        tick_cpu.append(tick.cpu_seconds)
        after_s.append(tick.after_seconds)
        times.append(now)
        pos.append(np.array([cmd.targets[a].pose.position for a in spec.arms]))
        quat.append(np.array([cmd.targets[a].pose.quat_xyzw for a in spec.arms]))
        seams.append(cmd.is_seam)
        running.append(cmd.state == "running")
        ref = ex.unblended(now)
        unblended.append(ref.position if ref is not None else np.full((len(spec.arms), 3), np.nan))
    return StreamResult(np.array(times), np.array(pos), np.array(quat), np.array(seams),
                        np.array(running), np.array(unblended), np.array(tick_s),
                        np.array(submit_s), ex, submits, np.array(tick_cpu), np.array(submit_cpu),
                        np.array(after_s), np.array(braked, bool))


def seam_ratio(positions: np.ndarray, seams: np.ndarray,
               mask: np.ndarray | None = None) -> tuple[float, float, float]:
    """Seam ratio of a commanded translation stream (docs/method.md section 6), pooled over
    arms: :func:`hermite_vla_ros.analysis.metrics.seam_steps` per arm, then
    :func:`~hermite_vla_ros.analysis.metrics.rho` (its rules for empty and zero medians).

    Args:
        positions: (N, n_arms, 3) or (N, 3) commanded positions at consecutive ticks.
        seams: (N,) bool, first tick of a new chunk.
        mask: (N,) bool ticks to consider (default all).

    Returns:
        ``(rho, median_seam, median_interior)`` (medians in m/step); nan without seams or
        interior ticks.
    """
    p = np.asarray(positions, float)
    if p.ndim == 2:
        p = p[:, None, :]
    seam_idx = np.nonzero(np.asarray(seams, bool))[0]
    per_arm = [M.seam_steps(p[:, a], seam_idx, mask) for a in range(p.shape[1])]
    seam_vals = np.concatenate([s for s, _ in per_arm])
    inner = np.concatenate([i for _, i in per_arm])
    if seam_vals.size == 0 or inner.size == 0:
        return float("nan"), float("nan"), float("nan")
    return M.rho(seam_vals, inner), float(np.median(seam_vals)), float(np.median(inner))


def mean_deviation(positions: np.ndarray, reference: np.ndarray,
                   mask: np.ndarray | None = None) -> float:
    """Mean per-tick distance (m) between two commanded streams (N, n_arms, 3)."""
    d = np.linalg.norm(np.asarray(positions) - np.asarray(reference), axis=-1)
    if mask is not None:
        d = d[np.asarray(mask, bool)]
    return float(np.nanmean(d))
