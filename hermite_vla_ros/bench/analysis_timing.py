"""Analysis speed on a synthetic bag, for ``bench analysis`` and the report's analysis
section: a bag of the given length (commanded and measured poses at the control rate, chunks
every W steps, seams, episodes, diagnostics and a 5 Hz camera stream the analysis must skip) is
written, then ``analyze_bag`` (bag reading + metrics, no plots) is timed end to end; the
real-time factor is bag duration / analysis time.
"""
from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def measure(minutes: float = 10.0, rate: float = 30.0, W: int = 20, repeats: int = 5,
            target: float = 200.0) -> dict:
    """Write the synthetic bag, time ``analyze_bag`` ``repeats`` times; the result dict
    (``realtime_factor_median`` = bag duration / median analysis time)."""
    from hermite_vla_ros.analysis.analyze import analyze_bag
    from hermite_vla_ros.analysis.bag_synth import seam_stream, write_bag

    if minutes <= 0 or rate <= 0 or repeats < 1 or W < 1:
        raise ValueError("--minutes, --rate must be > 0, --repeats and --W >= 1")
    n_ticks = int(round(minutes * 60 * rate))
    n_chunks = max(1, n_ticks // W)
    tmp = Path(tempfile.mkdtemp(prefix="bench_analysis_"))
    try:
        rec = seam_stream(n_chunks, W, 1e-4, 5.0, dt=1.0 / rate,
                          n_episodes=max(1, int(minutes)), measured_lag=1, image_hz=5.0)
        t = time.perf_counter()
        write_bag(tmp / "bag", rec)
        write_s = time.perf_counter() - t
        size_mb = sum(f.stat().st_size for f in (tmp / "bag").iterdir()) / 1e6
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            a = analyze_bag(tmp / "bag")
            times.append(time.perf_counter() - t)
        duration = a.metrics["duration_s"]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med, p99 = float(np.median(times)), float(np.percentile(times, 99))
    return {"bag_duration_s": duration, "ticks": n_ticks, "bag_mb": size_mb, "write_s": write_s,
            "analysis_s_median": med, "analysis_s_p99": p99, "repeats": repeats,
            "realtime_factor_median": duration / med, "realtime_factor_p99": duration / p99,
            "target": target, "rho": a.metrics["rho"]}
