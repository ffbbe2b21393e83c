"""Per-episode bookkeeping of the stack runner: commanded ticks, seams, chunks, task stages,
the summary line (stages reached, success, seam rho), and the ``/executor/home`` reply text
(written by the executor node, read by the runner). Pure core: no rclpy.

Seam rho follows docs/method.md section 6 (:func:`hermite_vla_ros.analysis.metrics.rho` of
``||a_t - a_(t-1)||`` on the commanded translation deltas, handover ticks vs interior ticks),
computed live from ``/<arm>/ee_command`` and ``/executor/seam``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from hermite_vla_ros.analysis import metrics as M
from vla_contracts.bags.episodes import leading_hold_ticks, match_seams

_STATUS = re.compile(r"stages=(\d+)/(\d+)\s+success=(true|false)")
_HOME = re.compile(r"^moving home: duration_s=(\S+)$")


def home_reply(duration_s: float) -> str:
    """The ``/executor/home`` success message for a planned move of ``duration_s`` seconds."""
    return f"moving home: duration_s={duration_s:.6f}"


def parse_home_reply(text: str) -> float:
    """``"moving home: duration_s=<s>"`` (:func:`home_reply`) -> the planned duration (s).

    Raises:
        ValueError: the text does not have that form, or the duration is not a finite
            number >= 0 (the text is quoted in the message).
    """
    m = _HOME.match(text)
    try:
        duration = float(m.group(1)) if m else float("nan")
    except ValueError:
        duration = float("nan")
    if not (duration >= 0.0 and duration != float("inf")):
        raise ValueError(f"/executor/home reply {text!r} is not 'moving home: duration_s=<s>' "
                         "with a finite duration >= 0 s")
    return duration


def parse_task_status(text: str) -> tuple[int, int, bool]:
    """``"stages=<k>/<n> success=<true|false>"`` -> (k, n, success).

    Raises:
        ValueError: the text does not have that form (quoted in the message).
    """
    m = _STATUS.search(text)
    if not m:
        raise ValueError(f"task status {text!r} is not 'stages=<k>/<n> success=<true|false>'")
    return int(m.group(1)), int(m.group(2)), m.group(3) == "true"


@dataclass
class EpisodeRecord:
    """What one episode produced (times in seconds of the stack clock)."""

    index: int
    instruction: str
    start_s: float
    end_s: float = 0.0
    stages: int = 0
    n_stages: int = 0
    success: bool = False
    reason: str = ""
    chunks: int = 0
    requests: int = 0
    seam_stamps: list[float] = field(default_factory=list)
    ticks: dict[str, list[tuple[float, float, float, float]]] = field(default_factory=dict)

    def add_tick(self, arm: str, stamp: float, position: np.ndarray) -> None:
        self.ticks.setdefault(arm, []).append((stamp, *map(float, position[:3])))

    def add_status(self, text: str) -> None:
        k, n, ok = parse_task_status(text)
        self.stages, self.n_stages = max(self.stages, k), n
        self.success = self.success or ok

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    def seam_rho(self) -> dict[str, float]:
        """Per arm: rho = median seam step / median interior step (NaN without seams)."""
        out = {}
        seams_ns = np.round(np.asarray(sorted(self.seam_stamps)) * 1e9).astype(np.int64)
        for arm, ticks in self.ticks.items():
            last = {t[0]: t for t in ticks}  # a repeated stamp keeps its last command (as analyze)
            arr = np.asarray(sorted(last.values()))
            if len(arr) < 3:
                out[arm] = float("nan")
                continue
            tick_ns = np.round(arr[:, 0] * 1e9).astype(np.int64)
            idx = match_seams(tick_ns, seams_ns, [], "command")
            lead = leading_hold_ticks(idx, len(arr))  # as analyze: drop the pre-chunk hold
            seam_v, interior_v = M.seam_steps(arr[lead:, 1:4], idx - lead)
            out[arm] = M.rho(seam_v, interior_v)
        return out

    def as_dict(self) -> dict:
        return {
            "episode": self.index, "instruction": self.instruction, "success": self.success,
            "stages": self.stages, "n_stages": self.n_stages, "reason": self.reason,
            "duration_s": round(self.duration_s, 3), "start_s": self.start_s, "end_s": self.end_s,
            "chunks": self.chunks,
            "seams": len(self.seam_stamps),
            "ticks": {arm: len(t) for arm, t in self.ticks.items()},
            "seam_rho": {a: (None if np.isnan(r) else round(r, 3)) for a, r in self.seam_rho().items()},
        }


def format_summary(records: list[EpisodeRecord]) -> str:
    """Human-readable per-episode table (each row ends with the episode's instruction), then
    the successes per instruction (the stand-in's tasks: one per instruction)."""
    lines = ["episode  result   stages  sim_s   chunks  seams  seam_rho"]
    for r in records:
        rho = ", ".join(f"{a}={v:.2f}" for a, v in r.seam_rho().items()) or "n/a"
        result = "success" if r.success else "failure"
        stages = f"{r.stages}/{r.n_stages}" if r.n_stages else f"{r.stages}/?"
        lines.append(f"{r.index:>7}  {result:<7}  {stages:>6}  {r.duration_s:6.1f}  "
                     f"{r.chunks:>6}  {len(r.seam_stamps):>5}  {rho}  ({r.reason})  "
                     f"{r.instruction!r}")
    if records:
        per = {}
        for r in records:
            per.setdefault(r.instruction, []).append(r.success)
        lines.append("success per instruction: " + ", ".join(
            f"{text!r} {sum(v)}/{len(v)}" for text, v in per.items()))
    return "\n".join(lines)
