"""PNG plots and a small HTML report of an :class:`~hermite_vla_ros.analysis.analyze.Analysis`
(matplotlib, Agg backend: no display needed)."""
from __future__ import annotations

import html
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hermite_vla_ros.analysis.analyze import Analysis, EpisodeArrays  # noqa: E402

PLOTS = ("jerk.png", "psd.png", "jerk_rms_cdf.png", "path3d.png")


def _jerk_plot(arrays: list[EpisodeArrays], path: Path, title: str) -> None:
    fig, ax = plt.subplots(figsize=(10, 3.5))
    dt = np.median(np.diff(arrays[0].t_s)) if len(arrays[0].t_s) > 1 else 0.0
    for k, ep in enumerate(arrays):
        ax.plot(ep.t_s[3:], ep.jerk_si, lw=0.7, color="C0", label="|jerk|" if k == 0 else None)
        for j, t in enumerate(ep.seam_t_s):
            ax.axvspan(t - dt, t, color="C3", alpha=0.25, lw=0,
                       label="seam step" if k == 0 and j == 0 else None)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("jerk magnitude [m/s$^3$]")
    ax.set_title(title)
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _psd_plot(metrics: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for key, label in ((None, "commanded"), ("measured", "measured")):
        m = metrics if key is None else metrics.get(key)
        if not m or not m["psd"]["f_hz"]:
            continue
        f, p = np.asarray(m["psd"]["f_hz"]), np.asarray(m["psd"]["power"])
        ax.semilogy(f[1:], np.maximum(p[1:], 1e-30), label=label)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("acceleration PSD [(m/s$^2$)$^2$/Hz]")
    ax.set_title("Welch PSD of EE acceleration")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def cdf_plot(series: dict[str, np.ndarray], path: Path) -> None:
    """Empirical CDF of per-episode jerk RMS (m/s^3), one curve per label."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for label, vals in series.items():
        v = np.sort(np.asarray(vals, dtype=float))
        v = v[np.isfinite(v)]
        if v.size:
            ax.step(np.concatenate([[v[0]], v]), np.linspace(0, 1, v.size + 1), where="post",
                    label=label)
    ax.set_xlabel("per-episode jerk RMS [m/s$^3$]")
    ax.set_ylabel("fraction of episodes")
    ax.set_ylim(0, 1.02)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _path_plot(arrays: list[EpisodeArrays], path: Path) -> None:
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    allj = np.concatenate([ep.jerk_si for ep in arrays]) if arrays else np.zeros(1)
    vmax = float(np.percentile(allj, 99)) if allj.size else 1.0
    sc = None
    for ep in arrays:
        p = ep.pos[3:]
        sc = ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=ep.jerk_si, s=2, cmap="viridis",
                        vmin=0.0, vmax=max(vmax, 1e-12))
    if sc is not None:
        fig.colorbar(sc, ax=ax, shrink=0.7, label="jerk [m/s$^3$]")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("commanded EE path coloured by jerk")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _fmt(x) -> str:
    return "n/a" if x is None else (f"{x:.4g}" if isinstance(x, float) else str(x))


def _table(rows: list[dict], cols: list[tuple[str, str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for _, h in cols)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(_get(r, k)))}</td>" for k, _ in cols)
                   + "</tr>" for r in rows)
    return f"<table border=1 cellspacing=0 cellpadding=3><tr>{head}</tr>{body}</table>"


def _get(d: dict, dotted: str):
    for part in dotted.split("."):
        d = d.get(part) if isinstance(d, dict) else None
    return d


EPISODE_COLS = [("index", "episode"), ("outcome", "outcome"), ("n_steps", "steps"),
                ("n_seams", "seams"), ("seam.median", "seam median [m/step]"),
                ("interior.median", "interior median [m/step]"), ("rho", "rho"),
                ("jerk_si.rms", "jerk RMS [m/s^3]"), ("acc_rms_si", "acc RMS [m/s^2]"),
                ("sparc", "SPARC")]


def write_report(analysis: Analysis, out_dir: str | Path) -> list[Path]:
    """Write the four PNGs, ``metrics.json`` and ``index.html`` into ``out_dir``.

    Returns:
        Paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    m = analysis.metrics
    written = []
    if analysis.command_arrays:
        _jerk_plot(analysis.command_arrays, out / PLOTS[0],
                   f"commanded jerk, {m['arm']} ({m['strategy']}); seams shaded")
        written.append(out / PLOTS[0])
    _psd_plot(m, out / PLOTS[1])
    series = {"commanded": [e["jerk_si"]["rms"] for e in m["episodes"]]}
    if m.get("measured"):
        series["measured"] = [e["jerk_si"]["rms"] for e in m["measured"]["episodes"]]
    cdf_plot(series, out / PLOTS[2])
    _path_plot(analysis.command_arrays, out / PLOTS[3])
    written += [out / p for p in PLOTS[1:]]
    (out / "metrics.json").write_text(json.dumps(m, indent=1))
    written.append(out / "metrics.json")
    overall = dict(m, index="all", outcome="")
    rows = m["episodes"] + [overall]
    meas = ""
    if m.get("measured"):
        meas = "<h2>Measured (/%s/ee_pose)</h2>" % html.escape(m["arm"]) + _table(
            m["measured"]["episodes"] + [dict(m["measured"], index="all", outcome="")],
            EPISODE_COLS)
    seams = _table(m["seams"][:500], [("t_s", "t [s]"), ("episode", "episode"),
                                      ("magnitude", "|a_t - a_(t-1)| [m/step]"),
                                      ("ratio_to_interior", "x interior median"),
                                      ("strategy", "strategy")])
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in m["notes"]) or "<li>none</li>"
    imgs = "".join(f'<p><a href="{p}"><img src="{p}" style="max-width:100%"></a></p>'
                   for p in PLOTS)
    doc = f"""<!doctype html><html><head><meta charset="utf-8"><title>Seam analysis</title></head>
<body><h1>Seam analysis: {html.escape(m['bag'])}</h1>
<p>arm <b>{html.escape(m['arm'])}</b>, strategy <b>{html.escape(m['strategy'])}</b>,
{m['n_episodes']} episode(s), {m['n_steps']} ticks at {m['rate_hz']:.4g} Hz,
{m['n_seams']} seams, rho = {_fmt(m['rho'])}. <a href="metrics.json">metrics.json</a></p>
<h2>Commanded (/{html.escape(m['arm'])}/ee_command)</h2>{_table(rows, EPISODE_COLS)}{meas}
{imgs}<h2>Seams (first 500)</h2>{seams}<h2>Notes</h2><ul>{notes}</ul></body></html>"""
    (out / "index.html").write_text(doc)
    written.append(out / "index.html")
    return written
