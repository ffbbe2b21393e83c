"""Executor configuration (section ``executor`` of config/*.yaml).

Every choice the chunk executor makes is a field here with a documented default. Units:
metres, radians, seconds; per-axis limit tuples are ``(x, y, z, roll, pitch, yaw)`` in the
arm's base frame (translation m/s, m/s^2, m/s^3; rotation rad/s, rad/s^2, rad/s^3).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from hermite_vla_ros.config_schema import ConfigError
from hermite_vla_ros.executor.seams import names as strategy_names
from vla_contracts.param_schema import check_params, param, runtime_keys

Vec6 = tuple[float, float, float, float, float, float]
Vec3 = tuple[float, float, float]

MAX_CONTROL_RATE_HZ = 1000.0



@dataclass(frozen=True)
class ExecutorConfig:
    """Chunk scheduling, latency alignment, seam blending, limits and watchdog.

    Attributes:
        blend: seam strategy, a name in :mod:`hermite_vla_ros.executor.seams.registry`:
            ``centred`` (the default: the next chunk takes over half a seam before the horizon
            end and plain concatenation's jump is spread evenly around it, ruckig when it cannot
            be), ``none`` (plain concatenation), ``ruckig`` (jerk-limited
            transition onto the new chunk reaching it ``blend_steps`` later), ``hermite``
            (cubic Hermite bridge matching position and velocity at both ends),
            ``crossfade`` (linear weight from old to new chunk over ``blend_steps``) or
            ``ensemble`` (ACT-style exponential temporal ensembling of every chunk covering
            a step).
        blend_steps: length of a seam transition in chunk steps (centred, ruckig, hermite,
            crossfade), capped at ``chunk.W``; ruckig takes longer only when the limits
            force it; a centred seam is half a control period shorter (it is centred between
            the two ticks where plain concatenation jumps) and even values suit it.
        blend_profile: shape of a ``ruckig`` seam's error trajectory of ``blend_steps``:
            ``min_acceleration`` (the least peak acceleration arriving in time, closed form, one
            Ruckig call: the lowest windowed seam per deviation, see docs/executor.md, "Seams")
            or ``min_jerk`` (the least jerk per axis, a ~10-call bisection: smoother but about
            twice the peak acceleration).
        ensemble_decay: ACT weight exponent m per chunk of age: chunk i (0 = oldest
            covering the step) weighs ``exp(-m * i)``; 0 = plain mean.
        blend_from: state a ruckig/hermite transition starts from: the executor's own last
            ``commanded`` pose, or the latest ``measured`` pose (velocity and acceleration are
            always the commanded ones).
        control_rate_hz: control ticks per second; 0 = the chunk rate. Up to 1000 Hz
            (``MAX_CONTROL_RATE_HZ``); between chunk steps poses are interpolated (see
            ``interpolation``).
        interpolation: translation between chunk steps: ``cubic`` (C1 through the step
            positions, Catmull-Rom tangents: no velocity staircase at high control rates) or
            ``linear``; rotation is always geodesic. Step poses themselves are exact.
        autostart: start executing as soon as the first measured pose has been seen (the
            node); default: wait for the ``/executor/start`` service (a real arm should not
            move just because the node came up).
        latency_initial_s: inference latency assumed before any chunk has been measured (s).
        latency_warmup_samples: the first this many latencies after a reset are not used
            (model warm-up, first CUDA graphs); the initial value stands in until then.
        latency_window: number of recent request->chunk latencies the estimate looks at;
            older samples (warm-up spikes) are forgotten.
        latency_quantile: quantile of that window used as the estimate (0.5 = median).
        request_margin_s: extra lead on top of the latency estimate (s) when asking for the
            next chunk, so that it arrives before the current one has run ``chunk.W`` steps.
        request_timeout_s: a request unanswered this long is repeated (s).
        max_chunk_age_s: a chunk whose observation stamp is older than this at arrival is
            rejected as ``stale`` (s).
        future_tolerance_s: a chunk stamped more than this after the executor's clock is
            rejected as ``future_stamp`` (s); catches clock-domain mix-ups.
        min_remaining_steps: a chunk with fewer unelapsed steps than this at arrival (or at
            takeover) is rejected as ``too_late``.
        max_step_translation_m: largest allowed per-step translation delta norm (m); a chunk
            with a larger step is rejected as ``delta_too_large``.
        max_step_rotation_rad: largest allowed per-step rotation angle (rad).
        max_velocity: per-axis command velocity limits.
        max_acceleration: per-axis command acceleration limits.
        max_jerk: per-axis command jerk limits. Seam transitions and the limiter obey all
            three; a ruckig seam lowers jerk per axis to the least that finishes in
            ``blend_steps`` (a smooth S-curve rather than a full-jerk bang-bang).
        stop_max_acceleration: per-axis acceleration limit of the watchdog/stop deceleration.
        stop_max_jerk: per-axis jerk limit of the watchdog/stop deceleration.
        workspace_min: lower corner of the commanded EE position box (m, arm base frame).
        workspace_max: upper corner of the commanded EE position box (m, arm base frame).
        history_s: how long commanded poses are kept for anchoring chunks at their stamps (s).
        max_tick_gap_s: a forward step of the node clock between two ticks larger than this
            (s), or any backward step, is a clock jump: motion advances by one control period
            instead (executor/clock.py).
        late_tick_factor: a tick that comes more than this many control periods after the
            previous one (and at most ``max_tick_gap_s`` after it) is *late*: the driver has
            held the last command meanwhile, so the executor sends that command again and
            resumes from rest there, with a jerk-limited start (``stats.late_ticks`` on
            ``/diagnostics``); the limits hold from rest in the new segment. Must be > 1.
        diagnostics_period_s: the node publishes ``/diagnostics`` this often (s).
        thread_priority: 0 = the normal scheduler; 1..99 = the node's control thread (the one
            that spins its timer) asks for ``SCHED_FIFO`` at this priority, like ros2_control's
            ``controller_manager`` ``thread_priority``, for control rates of several hundred Hz
            (docs/executor.md, "The node at 1 kHz"); refused without ``CAP_SYS_NICE`` or an
            ``rtprio`` limit: the node logs a warning and runs on the normal scheduler.
    """

    # a name in seams.names (checked in __post_init__: the registry keeps that table)
    blend: str = param("centred", runtime=True, allowed=(
        f"a registered seam strategy (built in: {list(strategy_names.names())})"))
    blend_steps: int = param(6, ge=1, runtime=True)
    blend_profile: Literal["landing", "min_acceleration", "min_jerk"] = param("landing",
                                                                             runtime=True)
    ensemble_decay: float = param(0.1, ge=0, runtime=True)
    blend_from: Literal["commanded", "measured"] = param("commanded", runtime=True)
    control_rate_hz: float = param(0.0, ge=0, le=MAX_CONTROL_RATE_HZ, allowed=(
        f"0 (= chunk rate) or in (0, {MAX_CONTROL_RATE_HZ:g}] Hz"))
    interpolation: Literal["cubic", "linear"] = "cubic"
    autostart: bool = False
    latency_initial_s: float = param(0.1, ge=0)
    latency_warmup_samples: int = param(1, ge=0)
    latency_window: int = param(10, ge=1)
    latency_quantile: float = param(0.5, ge=0, le=1)
    request_margin_s: float = param(0.02, ge=0)
    request_timeout_s: float = param(1.0, gt=0)
    max_chunk_age_s: float = param(1.0, gt=0)
    future_tolerance_s: float = param(0.05, ge=0)
    min_remaining_steps: int = param(2, ge=1)
    max_step_translation_m: float = param(0.02, gt=0)
    max_step_rotation_rad: float = param(0.1, gt=0)
    max_velocity: Vec6 = param((1.0, 1.0, 1.0, 2.0, 2.0, 2.0), gt=0)
    max_acceleration: Vec6 = param((8.0, 8.0, 8.0, 16.0, 16.0, 16.0), gt=0)
    max_jerk: Vec6 = param((3000.0, 3000.0, 3000.0, 6000.0, 6000.0, 6000.0), gt=0)
    stop_max_acceleration: Vec6 = param((1.0, 1.0, 1.0, 2.0, 2.0, 2.0), gt=0)
    stop_max_jerk: Vec6 = param((10.0, 10.0, 10.0, 20.0, 20.0, 20.0), gt=0)
    workspace_min: Vec3 = (-0.9, -0.9, -0.05)
    workspace_max: Vec3 = (0.9, 0.9, 1.0)
    history_s: float = param(5.0, gt=0)
    max_tick_gap_s: float = param(0.5, gt=0)
    late_tick_factor: float = param(2.0, gt=1.0, allowed=(
        "a finite number > 1 control period (a tick later than that many periods resumes "
        "from rest)"))
    diagnostics_period_s: float = param(0.5, gt=0)
    thread_priority: int = param(0, ge=0, le=99, allowed=(
        "0 (normal scheduler) or a SCHED_FIFO priority 1..99"))

    def __post_init__(self) -> None:
        allowed = list(strategy_names.names())
        if self.blend not in allowed:  # the registry's names, in Literal-field style
            raise ConfigError(f"executor.blend = {self.blend!r}: must be one of {allowed}")
        check_params(self, "executor")
        if any(lo >= hi for lo, hi in zip(self.workspace_min, self.workspace_max)):
            raise ValueError(
                f"executor.workspace_min {list(self.workspace_min)} must be below "
                f"workspace_max {list(self.workspace_max)} on every axis"
            )

    def with_runtime_changes(self, **changes: object) -> "ExecutorConfig":
        """A copy with run-time-changeable fields (:data:`RUNTIME_KEYS`) changed, validated.

        Raises:
            ConfigError: a key outside RUNTIME_KEYS (buffers, limits and the control clock
                need a new executor) or a bad value; the message lists what is allowed.
        """
        from hermite_vla_ros.config_schema import build, to_mapping

        fixed = sorted(set(changes) - set(RUNTIME_KEYS))
        if fixed:
            raise ConfigError(f"executor parameter(s) {fixed} cannot change at run time; "
                              f"changeable: {list(RUNTIME_KEYS)}")
        return build(ExecutorConfig, {**to_mapping(self), **changes}, "executor")

    def control_rate(self, chunk_rate_hz: float) -> float:
        """Effective control rate (Hz) for a chunk step rate ``chunk_rate_hz``.

        Raises:
            ValueError: the configured rate is below the chunk rate.
        """
        rate = chunk_rate_hz if self.control_rate_hz == 0 else self.control_rate_hz
        if rate < chunk_rate_hz - 1e-9:
            raise ValueError(
                f"executor.control_rate_hz = {self.control_rate_hz} Hz is below the chunk rate "
                f"{chunk_rate_hz} Hz; allowed: 0 (= chunk rate) or [{chunk_rate_hz}, "
                f"{MAX_CONTROL_RATE_HZ:g}] Hz"
            )
        return rate


RUNTIME_KEYS: tuple[str, ...] = runtime_keys(ExecutorConfig)
"""Executor parameters that may change while running (``ros2 param set``), the fields the
schema marks ``runtime=True``; the others need a restart."""
