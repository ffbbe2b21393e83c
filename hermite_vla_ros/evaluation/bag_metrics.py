"""Per-episode motion metrics of a bag, as ``hermite-vla analyze`` reports them."""
from __future__ import annotations

from pathlib import Path

from hermite_vla_ros.analysis.analyze import analyze_bag

__all__ = ["episode_metrics"]


def episode_metrics(bag: str | Path, arm: str | None = None) -> dict[int, dict]:
    """``/episode`` index -> ``{"jerk_rms_cmd", "jerk_rms_meas", "sparc", "rho"}`` of that
    episode in ``hermite-vla analyze <bag>`` (commanded jerk RMS and measured jerk RMS in
    m/s^3, commanded SPARC and seam rho; None where analyze has no value).

    Raises:
        vla_contracts.bags.source.BagError / ValueError: the bag cannot be read or analysed.
    """
    m = analyze_bag(bag, arm).metrics
    measured = {e["index"]: e for e in (m["measured"] or {}).get("episodes", [])}
    out = {}
    for e in m["episodes"]:
        meas = measured.get(e["index"])
        out[e["index"]] = {"jerk_rms_cmd": e["jerk_si"]["rms"],
                           "jerk_rms_meas": meas["jerk_si"]["rms"] if meas else None,
                           "sparc": e["sparc"], "rho": e["rho"]}
    return out
