"""Analysis speed (x real time) on a synthetic bag, via ``bench analysis``'s measurement
(:func:`hermite_vla_ros.bench.analysis_timing.measure`). Target (``bench analysis``'s): >= 200x.
"""
from __future__ import annotations

from typing import Any

from hermite_vla_ros.bench.common import Figure, at_least


def measure(minutes: float = 10.0, repeats: int = 3) -> tuple[dict[str, Any], list[Figure]]:
    """Analyse a ``minutes`` long synthetic bag ``repeats`` times; (raw, figures)."""
    from hermite_vla_ros.bench.analysis_timing import measure as bench

    raw = bench(minutes=minutes, repeats=repeats)
    rt = raw["realtime_factor_median"]
    return raw, [
        Figure("analysis", "analysis speed, median", rt, "x real time", "",
               f">= {raw['target']:g}x", at_least(rt, raw["target"]),
               f"{raw['bag_duration_s']:.0f} s bag, {raw['bag_mb']:.1f} MB, "
               f"{raw['repeats']} runs"),
        Figure("analysis", "analysis time, median", raw["analysis_s_median"] * 1e3, "ms"),
    ]
