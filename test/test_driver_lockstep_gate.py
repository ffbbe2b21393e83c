"""The lock-step gate of the driver core (hermite_vla_ros/driver/loop.py) over the real MuJoCo
stand-in, without ROS: a responder thread plays the executor (answers each published tick
with a pose command stamped at it). Counts: released (answered in time), timeouts (a
commanding executor answered late), idle (nobody was going to answer: no commander in the
graph, or no command since the start / a reset); the gate's wait and late-arrival figures."""
from __future__ import annotations

import dataclasses
import queue
import threading
import time

import pytest

from hermite_vla_ros.config import load_config
from hermite_vla_ros.driver.loop import DriverLoop
from robot_drivers.registry import create_driver

pytestmark = pytest.mark.timeout(120)


class Rig:
    """A connected MuJoCo driver in a :class:`DriverLoop`; ``answer`` decides per tick."""

    def __init__(self, wait_s: float, commanders=None, answer=lambda stamp: 0.0) -> None:
        cfg = load_config("franka_sim")
        mj = dataclasses.replace(cfg.driver.mujoco, cameras=())
        drv = dataclasses.replace(cfg.driver, mujoco=mj, real_time_factor=0.0,
                                  lockstep_wait_s=wait_s)
        self.cfg = dataclasses.replace(cfg, driver=drv)
        self.driver = create_driver(self.cfg.driver, ("arm",))
        self.driver.connect()
        self.ticks: queue.Queue = queue.Queue()
        self.stamps: list[float] = []
        self.loop = DriverLoop(self.driver, self.cfg, self._publish, lambda: 0.0,
                               lambda why: None, commanders=commanders)
        self.answer = answer  # stamp -> seconds to wait before answering; None: never
        self._stop = threading.Event()
        self._responder = threading.Thread(target=self._respond, daemon=True)

    def _publish(self, state, stamp: float) -> None:
        self.stamps.append(stamp)
        self.ticks.put((state.arms["arm"].ee_pose, stamp))

    def _respond(self) -> None:
        while not self._stop.is_set():
            try:
                pose, stamp = self.ticks.get(timeout=0.05)
            except queue.Empty:
                continue
            delay = self.answer(stamp)
            if delay is None:
                continue
            if delay:  # answered later, the next ticks on time
                threading.Timer(delay, self.loop.put_pose, ("arm", pose, stamp)).start()
            else:
                self.loop.put_pose("arm", pose, stamp)

    def __enter__(self) -> "Rig":
        self._responder.start()
        self.loop.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self.loop.close()
        self._responder.join(timeout=5.0)

    def run_until(self, ticks: int, timeout_s: float = 60.0) -> None:
        end = time.monotonic() + timeout_s
        while len(self.stamps) < ticks:
            assert time.monotonic() < end, f"only {len(self.stamps)} of {ticks} ticks"
            time.sleep(0.005)

    def values(self) -> dict[str, str]:
        return self.loop.diagnostics(force=True)[2]


def test_answered_ticks_release_the_gate_and_report_the_wait():
    with Rig(wait_s=2.0, commanders=lambda: True) as rig:
        rig.run_until(40)
        v = rig.values()
    assert rig.loop.gate_timeouts == 0
    assert rig.loop.gate_idle == 0 and rig.loop.gate_released >= 39
    p50, p99, mx = (float(x) for x in v["lockstep_wait_ms"].split("/"))
    assert 0.0 <= p50 <= p99 <= mx < 2000.0  # released before the 2 s wait ran out
    assert v["lockstep_late_ms"] == ""


def test_no_commander_steps_at_once_and_counts_idle():
    """No publisher in the graph and no command: nobody to wait for (a 2 s wait per tick
    would take 40 s for 20 ticks)."""
    with Rig(wait_s=2.0, commanders=lambda: False, answer=lambda stamp: None) as rig:
        t0 = time.monotonic()
        rig.run_until(20, timeout_s=10.0)
        elapsed = time.monotonic() - t0
    assert elapsed < 10.0 and rig.loop.gate_timeouts == 0 and rig.loop.gate_released == 0
    assert rig.loop.gate_idle >= 19


def test_a_late_answer_is_a_timeout_and_its_arrival_is_reported():
    """A commanding executor that answers one tick 0.3 s late (wait 0.1 s): one timeout, the
    late command's arrival reported; a commander that never commanded is idle, not late."""
    late_tick: list[float] = []

    def answer(stamp: float):
        if len(late_tick) == 0 and stamp > 0.3:
            late_tick.append(stamp)
            return 0.3
        return 0.0

    present = [True]
    with Rig(wait_s=0.1, commanders=lambda: present[0], answer=answer) as rig:
        rig.run_until(30)
        end = time.monotonic() + 10.0
        while not rig.loop.late_s and time.monotonic() < end:  # the late answer's arrival
            time.sleep(0.01)
        v = rig.values()
        assert rig.loop.gate_timeouts == 1, v
        late_ms = [float(x) for x in v["lockstep_late_ms"].split("/")]
        assert 250.0 <= late_ms[2] < 2000.0, v  # arrived ~300 ms after the tick's publish
        rig.answer = lambda stamp: None  # executor stops answering, still in the graph
        n = len(rig.stamps)
        rig.run_until(n + 3)
        assert rig.loop.gate_timeouts >= 3  # an engaged executor that stalls: timeouts
        # it leaves the graph without commanding again: its last timeout was it stopping
        with rig.loop.lock:  # the gate counts under this lock
            present[0] = False
            timeouts, idle = rig.loop.gate_timeouts, rig.loop.gate_idle
        n = len(rig.stamps)
        rig.run_until(n + 3)
        assert rig.loop.gate_timeouts == timeouts - 1 and rig.loop.gate_idle >= idle + 3
        present[0] = True
        idle = rig.loop.gate_idle
        rig.loop.reset_episode()  # buffer cleared: no command since the reset -> idle
        n = len(rig.stamps)
        rig.run_until(n + 3)
        assert rig.loop.gate_idle >= idle + 2
