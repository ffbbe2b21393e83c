"""Real-time scheduling of a node's control thread (Linux ``SCHED_FIFO``).

At several hundred Hz the executor node's tick competes for two cores with the driver, the
policy and the DDS threads; on the normal scheduler it is sometimes started late or
preempted. A ``SCHED_FIFO`` thread runs before every normal one (as ros2_control runs its
``controller_manager`` loop). ``python -m hermite_vla_ros.bench.executor_node_timer
--thread-priority 0 50`` measures the skipped periods on both schedulers (figures:
docs/bench/executor_node.md, docs/executor.md).
"""
from __future__ import annotations

import os


def set_thread_priority(priority: int) -> str | None:
    """Ask for ``SCHED_FIFO`` at ``priority`` (1..99) for the calling thread (threads it
    starts later inherit it); 0 keeps the normal scheduler. Returns None on success (or for
    0), else why it was refused (a message naming what to grant: ``CAP_SYS_NICE`` or an
    ``rtprio`` limit in ``/etc/security/limits.conf``)."""
    if priority == 0:
        return None
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this platform"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        return (f"SCHED_FIFO priority {priority} refused ({exc}): grant CAP_SYS_NICE or an "
                "rtprio limit (/etc/security/limits.conf) to the user running the node")
    return None
