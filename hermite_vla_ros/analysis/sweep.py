"""Blend trade-off sweeps: each seam strategy over a range of ``blend_steps``, windowed seam
against deviation from the un-blended path (``replay --sweep``, ``bench-executor --seams
--sweep``), as rows, a table and a matplotlib PNG.

Two deviations per row, per tick (m, reported in mm):

- ``concat_deviation_*``: from **plain concatenation** of the run's own chunks (each chunk's
  integrated path, switched where ``none`` would switch; :meth:`ChunkExecutor.unblended`): what
  the policy commanded under receding horizon, with no seam treatment and no limits. This is the
  "concat" deviation of docs/executor.md and the plot's x axis. ``none`` itself deviates from it
  where the final limiter smooths a jump larger than the limits allow.
- ``deviation_*``: from the commands the ``none`` replay of a bag produces (plain concatenation
  after the final limiter); for the synthetic stream the same as the first.

The windowed seam (:mod:`hermite_vla_ros.analysis.seam_window`) of every row uses the row's
own blend length as its window, and each row also carries ``none``'s windowed seam over that
same window, so ``windowed_vs_none`` compares like with like. ``ensemble`` has no blend
length: it runs once (its row has ``blend_steps`` None).

A replay sweep also carries, per row, the deviation bound over the row's window ``k``
(:func:`hermite_vla_ros.analysis.seam_bound.stream_bound`, windows as early as the stream's
chunk arrivals allow): ``bound_rms_mm``, the least RMS deviation from the ``none`` replay any
blend can have at per-seam rho <= 1.1 and windowed seam <= 1/3 of none's where those are
feasible (the least windowed seam elsewhere), over the same ticks as ``deviation_rms_mm``.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hermite_vla_ros.analysis import seam_window as SW
from hermite_vla_ros.executor.config import ExecutorConfig
from vla_contracts.chunk_spec import ChunkSpec

DEFAULT_STEPS: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 8, 10)
"""``blend_steps`` values a sweep runs by default."""

NO_BLEND_LENGTH = ("none", "ensemble")
"""Strategies whose result does not depend on ``blend_steps`` (run once per sweep)."""


def _row(blend: str, steps: int | None, rho: float, window: dict, none_window: dict,
         dev: np.ndarray, extra: dict | None = None) -> dict:
    wr, nr = window.get("windowed_rho"), none_window.get("windowed_rho")
    row = {"blend": blend, "blend_steps": steps, "rho": rho,
           "windowed_seam": window.get("windowed_seam"), "windowed_rho": wr,
           "windowed_vs_none": (wr / nr) if wr is not None and nr else None,
           "noise_floor_rho": window.get("noise_floor_rho"),
           "window_jerk_rms_si": window.get("window_jerk_rms_si"), "k": window.get("k"),
           "deviation_rms_mm": float(np.sqrt(np.nanmean(dev ** 2)) * 1e3) if dev.size else None,
           "deviation_max_mm": float(np.nanmax(dev) * 1e3) if dev.size else None}
    row.update(extra or {})
    return row


def replay_sweep(bag: str | Path, strategies: Sequence[str], steps: Sequence[int] = DEFAULT_STEPS,
                 *, config: ExecutorConfig | None = None, overrides: dict[str, str] | None = None,
                 W: int | None = None, arm: str | None = None,
                 bound: bool = True) -> list[dict]:
    """Replay ``bag`` with every strategy at every ``blend_steps`` (see module docstring);
    ``bound``: add each row's ``bound_rms_mm`` / ``bound_feasible_seams`` / ``bound_seams``.

    Raises:
        ReplayError, BagError: the bag cannot be replayed.
    """
    from hermite_vla_ros.analysis.analyze import analyze
    from hermite_vla_ros.analysis.replay import executor_config, replay
    from hermite_vla_ros.analysis.seam_bound import stream_bound

    over = dict(overrides or {})
    none = replay(bag, "none", arm=arm, config=config, overrides=over, W=W)
    ref = none.data.command.pos
    bounds: dict[int, dict] = {}

    def bound_of(k: int) -> dict:
        if k not in bounds:
            b = stream_bound(none, k, "stream", cfg=executor_config(config, "none", over, 1.0, 1.0)) \
                if k >= 2 else None
            bounds[k] = {"bound_rms_mm": b.rms_mm if b else None,
                         "bound_feasible_seams": int(b.feasible.sum()) if b else None,
                         "bound_seams": b.n_seams if b else None}
        return bounds[k]

    rows = []
    for blend in strategies:
        for b in ([None] if blend in NO_BLEND_LENGTH else steps):
            o = dict(over) if b is None else {**over, "blend_steps": str(b)}
            r = none if blend == "none" and b is None else replay(bag, blend, arm=arm,
                                                                  config=config, overrides=o,
                                                                  W=W)
            k = r.report["window"]["k"]
            nw = none.report["window"] if k == none.report["window"]["k"] else \
                analyze(none.data, k).metrics["window"]
            mask = none.replayed if none.replayed is not None else slice(None)
            dev = np.linalg.norm(r.data.command.pos - ref, axis=1)[mask]
            own = np.linalg.norm(r.data.command.pos - r.unblended, axis=1)[mask]
            extra = _concat_deviation(own) | (bound_of(k) if bound else {})
            rows.append(_row(blend, b, r.report["rho"], r.report["window"], nw, dev, extra))
    return rows


def _concat_deviation(dev: np.ndarray) -> dict:
    """RMS / max (mm) of the deviation from plain concatenation of the run's own chunks."""
    dev = dev[np.isfinite(dev)]
    return {"concat_deviation_rms_mm": float(np.sqrt(np.mean(dev ** 2)) * 1e3) if dev.size else None,
            "concat_deviation_max_mm": float(np.max(dev) * 1e3) if dev.size else None}


def _stream_window(r, k: int) -> dict:
    raws = [SW.windowed_seams(r.positions[:, a], np.nonzero(r.seams)[0], k, r.running)
            for a in range(r.positions.shape[1])]
    return SW.summarise(SW.pool(raws), r.executor.control_period)


def synthetic_sweep(spec: ChunkSpec, base: ExecutorConfig, strategies: Sequence[str],
                    steps: Sequence[int] = DEFAULT_STEPS, *, seconds: float = 30.0,
                    latency_s: float = 0.1, seed: int = 0) -> list[dict]:
    """The same sweep on the synthetic jumping-seam stream at the chunk rate
    (:func:`hermite_vla_ros.bench.synthetic.run_stream`)."""
    from hermite_vla_ros.bench.synthetic import FlatPolicy, run_stream, seam_ratio

    policy = FlatPolicy(seed=seed)

    def run(blend: str, b: int | None):
        cfg = dataclasses.replace(base, blend=blend, control_rate_hz=0.0,
                                  **({} if b is None else {"blend_steps": b}))
        return run_stream(spec, cfg, seconds, policy=policy, latency_s=latency_s)

    none = run("none", None)
    rows = []
    for blend in strategies:
        for b in ([None] if blend in NO_BLEND_LENGTH else steps):
            r = none if blend == "none" else run(blend, b)
            k = SW.window_ticks(b if b is not None else base.blend_steps, 1.0)
            dev = np.linalg.norm(r.positions - r.unblended, axis=-1)[r.running].reshape(-1)
            rows.append(_row(blend, b, seam_ratio(r.positions, r.seams, r.running)[0],
                             _stream_window(r, k), _stream_window(none, k), dev,
                             _concat_deviation(dev)))
    return rows


def _fmt(x, spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, spec)


def print_sweep(rows: list[dict], title: str) -> None:
    """Table of a sweep's rows."""
    print(title)
    print(f"{'strategy':<10} {'steps':>5} {'k':>3} {'rho':>6} {'win/int':>7} {'vs none':>7} "
          f"{'floor':>6} {'win jerk m/s^3':>14} {'dev RMS mm':>10} {'dev max mm':>10} "
          f"{'concat RMS':>10} {'concat max':>10} {'bound RMS':>9}")
    for r in rows:
        print(f"{r['blend']:<10} {_fmt(r['blend_steps'], '5d'):>5} {_fmt(r['k'], '3d'):>3} "
              f"{_fmt(r['rho'], '6.2f')} {_fmt(r['windowed_rho'], '7.2f')} "
              f"{_fmt(r['windowed_vs_none'], '7.2f')} {_fmt(r['noise_floor_rho'], '6.2f')} "
              f"{_fmt(r['window_jerk_rms_si'], '14.1f')} {_fmt(r['deviation_rms_mm'], '10.3f')} "
              f"{_fmt(r['deviation_max_mm'], '10.2f')} "
              f"{_fmt(r.get('concat_deviation_rms_mm'), '10.3f')} "
              f"{_fmt(r.get('concat_deviation_max_mm'), '10.2f')} "
              f"{_fmt(r.get('bound_rms_mm'), '9.3f')}")


def plot_sweep(panels: dict[str, list[dict]], out: str | Path) -> Path:
    """PNG: per panel (title -> rows) windowed seam / interior against the RMS deviation from
    plain concatenation of the run's own chunks (from the none replay's path where a row has
    no such figure), one curve per strategy, points labelled with ``blend_steps``; ``none``
    (whose deviation is the final limiter's) as a star."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(6.0 * len(panels), 4.6), squeeze=False)
    for ax, (title, rows) in zip(axes[0], panels.items()):
        rows = [{**r, "deviation_rms_mm": r.get("concat_deviation_rms_mm", r["deviation_rms_mm"])}
                for r in rows]  # x: deviation from plain concatenation of the run's own chunks
        curves = [r["deviation_rms_mm"] for r in rows if r["blend_steps"] is not None
                  and r["deviation_rms_mm"] is not None]
        x_max = 1.15 * max(curves) if curves else None  # a far single point goes to the edge
        for blend in dict.fromkeys(r["blend"] for r in rows):
            pts = [r for r in rows if r["blend"] == blend and r["windowed_rho"] is not None
                   and r["deviation_rms_mm"] is not None]
            if not pts:
                continue
            x = [r["deviation_rms_mm"] for r in pts]
            y = [r["windowed_rho"] for r in pts]
            label = blend
            if x_max is not None and len(pts) == 1 and x[0] > x_max:
                label, x = f"{blend} (off scale: {x[0]:.1f} mm) >", [x_max * 0.98]
            style = {"marker": "*", "markersize": 12, "linestyle": "none"} if len(pts) == 1 \
                else {"marker": "o"}
            ax.plot(x, y, label=label, **style)
            for r, xi, yi in zip(pts, x, y):
                if r["blend_steps"] is not None:
                    ax.annotate(str(r["blend_steps"]), (xi, yi), textcoords="offset points",
                                xytext=(3, 3), fontsize=7)
        floor = [r["noise_floor_rho"] for r in rows if r.get("noise_floor_rho") is not None]
        if floor:
            ax.axhline(float(np.median(floor)), color="grey", linestyle=":", linewidth=1,
                       label="noise floor")
        ax.set_xlabel("deviation from plain concatenation of the chunks, RMS [mm]")
        ax.set_ylabel("windowed seam / interior median")
        ax.set_title(title, fontsize=9)
        ax.set_yscale("log")
        if x_max is not None:
            ax.set_xlim(-0.03 * x_max, x_max)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
