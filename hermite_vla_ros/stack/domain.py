"""Pick a ROS domain nobody else uses on this machine (shells: uses rclpy).

Several stacks on one machine (parallel test runs, a colleague's demo) see each other when they
share a ``ROS_DOMAIN_ID`` even with localhost-only discovery; two ``driver_node`` publishing
``/clock`` on one domain corrupt both runs. :func:`find_free_domain` probes candidate ids and
returns the first with no node on it; :func:`nodes_on_domain` lists what is there.
"""
from __future__ import annotations

import random
import time


def nodes_on_domain(domain_id: int, wait_s: float = 1.0) -> list[str]:
    """Names of the nodes visible on ``domain_id`` after ``wait_s`` of discovery."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("hvr_domain_probe", context=ctx, start_parameter_services=False,
                                 enable_rosout=False)
        time.sleep(wait_s)
        names = [n for n in node.get_node_names() if n != "hvr_domain_probe"]
        node.destroy_node()
        return names
    finally:
        rclpy.try_shutdown(context=ctx)


def find_free_domain(tries: int = 8, wait_s: float = 1.0, seed: int | None = None,
                     exclude: tuple[int, ...] = ()) -> int:
    """A domain id in 1..100 with no visible node.

    Raises:
        RuntimeError: every probed id had nodes on it (lists what was seen).
    """
    rng = random.Random(seed)
    candidates = [d for d in range(1, 101) if d not in exclude]
    rng.shuffle(candidates)
    seen = {}
    for d in candidates[:tries]:
        names = nodes_on_domain(d, wait_s)
        if not names:
            return d
        seen[d] = names[:5]
    raise RuntimeError(f"no free ROS domain among {tries} probed: {seen}")
