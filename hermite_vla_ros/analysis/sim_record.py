"""Record a run of the real executor core fed by a scripted chunk source, as a bag.

No ROS and no robot: a reference EE path stands in for the policy. Every chunk is the
reference's future per-step deltas from the observation time plus an independent per-chunk
error (a constant velocity bias and white noise), so consecutive chunks disagree at their
seams like independently decoded VLA chunks do. Chunks arrive after an inference latency
with jitter; the measured pose is a first-order lag of the command. The bag has the stack's
topics and stamp conventions, so ``analyze``/``replay`` treat it like a recorded run, and
``replay --blend <the recorded strategy>`` must reproduce its commands.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from hermite_vla_ros.analysis.bag_synth import Recording, write_bag
from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.bench.fake_clock import fake_clock
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose

RECORDER_DELAY_NS = 1_000_000  # recorder receive time minus executor stamp


def reference(t: np.ndarray) -> np.ndarray:
    """Smooth reference EE path (m) at times ``t`` (s): a slow 3-D Lissajous loop."""
    t = np.asarray(t, dtype=float)[..., None]
    return np.array([0.45, 0.0, 0.35]) + np.array([0.08, 0.10, 0.05]) * np.sin(
        np.array([0.6, 0.9, 0.45]) * t + np.array([0.0, 0.5, 1.0]))


@dataclass
class _ReferenceSource:
    """Chunks = the reference's future per-step deltas + a per-chunk velocity bias + white
    noise, arriving after a jittered latency (a ``fake_clock.ChunkSource``)."""

    spec: ChunkSpec
    rng: np.random.Generator
    start_s: float
    latency_s: float
    latency_jitter_s: float
    bias_mps: float
    noise_m: float

    def answer(self, k: int, stamp: float) -> tuple[float, np.ndarray]:
        spec = self.spec
        steps = reference(stamp - self.start_s + spec.dt * np.arange(spec.T + 1))
        d = np.diff(steps, axis=0) + self.rng.normal(0, self.bias_mps, 3) * spec.dt
        d += self.rng.normal(0, self.noise_m, d.shape)
        actions = np.zeros((spec.T, 7))
        actions[:, :3] = d
        arrive = stamp + self.latency_s + self.rng.uniform(-self.latency_jitter_s,
                                                           self.latency_jitter_s)
        return arrive, actions


def simulate(spec: ChunkSpec, cfg: ExecutorConfig, duration_s: float, *, n_episodes: int = 1,
             latency_s: float = 0.08, latency_jitter_s: float = 0.02, bias_mps: float = 0.02,
             noise_m: float = 2e-4, seed: int = 0, start_s: float = 1000.0) -> Recording:
    """Run ``ChunkExecutor(spec, cfg)`` for ``n_episodes`` episodes of ``duration_s`` each
    (:func:`hermite_vla_ros.bench.fake_clock.fake_clock`, chunks submitted at their
    arrival times).

    Args:
        spec: single-arm chunk layout.
        cfg: executor parameters (``cfg.blend`` is the recorded strategy).
        latency_s / latency_jitter_s: inference latency mean and uniform jitter (s).
        bias_mps: per-chunk velocity error scale (m/s, normal per axis).
        noise_m: per-step delta noise (m, normal).
        seed: random seed.

    Returns:
        A :class:`Recording` (``write_bag`` turns it into a bag).
    """
    if len(spec.arms) != 1:
        raise ValueError(f"simulate records one arm, got arms {list(spec.arms)}")
    arm = spec.arms[0]
    source = _ReferenceSource(spec, np.random.default_rng(seed), start_s, latency_s,
                              latency_jitter_s, bias_mps, noise_m)
    period = 1.0 / cfg.control_rate(spec.rate_hz)
    n_ticks = int(round(duration_s / period))
    tick_ns, pos, quat, seams, meas_ns, meas_pos = [], [], [], [], [], []
    chunks, episodes = [], []
    ident = np.array([0.0, 0.0, 0.0, 1.0])
    t_ep = start_s
    for ep in range(n_episodes):
        ex = ChunkExecutor(spec, cfg)
        p0 = reference(np.array([t_ep - start_s]))[0]
        ex.reset({arm: Pose(p0, ident)}, {arm: 0.0}, t_ep - period)
        ex.start(t_ep - period)
        episodes.append((int(round((t_ep - 0.5 * period) * 1e9)), f"start {ep}"))
        measured = p0.copy()
        times = (t_ep + k * period for k in range(n_ticks))
        for tick in fake_clock(ex, times, source, submit_at_arrival=True,
                               measured=lambda: {arm: Pose(measured.copy(), ident)}):
            chunks += [(int(round(s.stamp * 1e9)), int(round(s.arrival * 1e9)), s.chunk)
                       for s in tick.submitted]
            target = tick.cmd.targets[arm].pose
            stamp_ns = int(round(tick.now * 1e9))
            tick_ns.append(stamp_ns)
            pos.append(target.position.copy())
            quat.append(target.quat_xyzw.copy())
            meas_ns.append(stamp_ns)
            meas_pos.append(measured.copy())
            measured = measured + 0.5 * (target.position - measured)
            if tick.cmd.is_seam:
                seams.append(stamp_ns)
        t_end = t_ep + (n_ticks - 1) * period
        episodes.append((int(round((t_end + 0.5 * period) * 1e9)), f"end {ep} success stages=1"))
        t_ep = t_end + 2.0
    rec = Recording(arm=arm, tick_ns=np.asarray(tick_ns, dtype=np.int64), cmd_pos=np.array(pos),
                    cmd_quat=np.array(quat), seam_ns=np.asarray(seams, dtype=np.int64),
                    meas_ns=np.asarray(meas_ns, dtype=np.int64), meas_pos=np.array(meas_pos),
                    chunks=chunks, episodes=episodes, strategy=cfg.blend,
                    log_offset_ns=RECORDER_DELAY_NS, dt_ns=int(round(spec.dt * 1e9)))
    return rec


def record_bag(path: str | Path, blend: str = "none", *, T: int = 20, W: int = 8,
               rate_hz: float = 30.0, duration_s: float = 10.0, n_episodes: int = 2,
               seed: int = 0, **kwargs) -> Path:
    """Simulate and write a bag (rosbag2 directory) recorded with seam strategy ``blend``."""
    spec = ChunkSpec(T=T, W=W, K=2, rate_hz=rate_hz)
    cfg = replace(ExecutorConfig(), blend=blend)
    return write_bag(path, simulate(spec, cfg, duration_s, n_episodes=n_episodes, seed=seed,
                                    **kwargs))
