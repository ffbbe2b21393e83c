"""The executor's status for ``/diagnostics`` (no rclpy): flat key/value strings and a
(level, message) health, from the state, configuration, latency estimate, stop-time bound
(s) and counters (:class:`~hermite_vla_ros.executor.types.ExecutorStats`) it is passed; it
changes nothing."""
from __future__ import annotations

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.latency import LatencyEstimator
from hermite_vla_ros.executor.types import ExecutorStats


def diagnostics(state: str, config: ExecutorConfig, chunk_seq: int, latency: LatencyEstimator,
                stop_time_bound_s: float, stats: ExecutorStats) -> dict[str, str]:
    """Flat key/value status for ``/diagnostics`` (values as strings)."""
    out = {"state": state, "blend": config.blend, "chunk_seq": str(chunk_seq),
           "latency_estimate_s": f"{latency.estimate:.4f}",
           "latency_samples": str(latency.count),
           "stop_time_bound_s": f"{stop_time_bound_s:.3f}"}
    out.update(stats.as_values())
    return out


def health(state: str, stats: ExecutorStats) -> tuple[str, str]:
    """``(level, message)`` for ``/diagnostics``: ``error`` once a position had to be clipped
    to the box (the last resort) or a plan failed; ``warn`` while stopping, after a watchdog
    stop, a clock jump or a late tick (resumed from rest); else ``ok``. The message names the
    reason."""
    st = stats
    if st.limit_hits["workspace_clip"] or st.ruckig_errors:
        return "error", (f"{state}: workspace_clip={st.limit_hits['workspace_clip']} "
                         f"ruckig_errors={st.ruckig_errors} {st.last_reject}").strip()
    if state == "stopping" or st.watchdog_stops or st.clock_jumps or st.late_ticks:
        late = (f" late_ticks={st.late_ticks} (resumed from rest after a "
                f"{st.last_late_tick_s:.3f} s gap)") if st.late_ticks else ""
        return "warn", (f"{state}: watchdog_stops={st.watchdog_stops} "
                        f"clock_jumps={st.clock_jumps}{late}")
    return "ok", state
