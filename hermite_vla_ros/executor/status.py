"""The executor's status for ``/diagnostics``: a mixin of
:class:`~hermite_vla_ros.executor.core.ChunkExecutor` (no rclpy).

It reads the core's state, configuration, latency estimate, stop-time bound (s) and counters
(:class:`~hermite_vla_ros.executor.types.ExecutorStats`); it changes nothing.
"""
from __future__ import annotations


class StatusMixin:
    """``diagnostics()`` (flat key/value strings) and ``health()`` (level, message)."""

    def diagnostics(self) -> dict[str, str]:
        """Flat key/value status for ``/diagnostics`` (values as strings)."""
        out = {"state": self._state, "blend": self.cfg.blend, "chunk_seq": str(self.chunk_seq),
               "latency_estimate_s": f"{self.latency.estimate:.4f}",
               "latency_samples": str(self.latency.count),
               "stop_time_bound_s": f"{self.stop_time_bound_s:.3f}"}
        out.update(self.stats.as_values())
        return out

    def health(self) -> tuple[str, str]:
        """``(level, message)`` for ``/diagnostics``: ``error`` once a position had to be
        clipped to the box (the last resort) or a plan failed; ``warn`` while stopping, after
        a watchdog stop, a clock jump or a late tick (resumed from rest); else ``ok``. The
        message names the reason."""
        st = self.stats
        if st.limit_hits["workspace_clip"] or st.ruckig_errors:
            return "error", (f"{self._state}: workspace_clip={st.limit_hits['workspace_clip']} "
                             f"ruckig_errors={st.ruckig_errors} {st.last_reject}").strip()
        if self._state == "stopping" or st.watchdog_stops or st.clock_jumps or st.late_ticks:
            late = (f" late_ticks={st.late_ticks} (resumed from rest after a "
                    f"{st.last_late_tick_s:.3f} s gap)") if st.late_ticks else ""
            return "warn", (f"{self._state}: watchdog_stops={st.watchdog_stops} "
                            f"clock_jumps={st.clock_jumps}{late}")
        return "ok", self._state
