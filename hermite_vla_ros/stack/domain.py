"""Pick a ROS domain nobody else uses on this machine (shells: uses rclpy).

Several stacks on one machine (parallel test runs, a colleague's demo) see each other when they
share a ``ROS_DOMAIN_ID`` even with localhost-only discovery; two ``driver_node`` publishing
``/clock`` on one domain corrupt both runs. :func:`claim_free_domain` probes candidate ids and
keeps the context of the first with no node on it (the test fixtures use it);
:func:`find_free_domain` returns just the id (the stack launcher); :func:`nodes_on_domain` lists
what is on one id.
"""
from __future__ import annotations

import random
import time
from collections.abc import Sequence
from typing import Any

PROBE_POLL_S = 0.05


def _probe(domain_id: int, wait_s: float) -> tuple[Any, list[str]]:
    """An initialised rclpy Context on ``domain_id`` and the other nodes seen within
    ``wait_s`` s (the probe stops as soon as one is seen)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("hvr_domain_probe", context=ctx, start_parameter_services=False,
                                 enable_rosout=False)
        others: list[str] = []
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and not others:
            time.sleep(PROBE_POLL_S)
            others = [n for n in node.get_node_names() if n != "hvr_domain_probe"]
        node.destroy_node()
    except BaseException:
        rclpy.try_shutdown(context=ctx)
        raise
    return ctx, others


def nodes_on_domain(domain_id: int, wait_s: float = 1.0) -> list[str]:
    """Names of the nodes visible on ``domain_id`` within ``wait_s`` s of discovery."""
    import rclpy

    ctx, others = _probe(domain_id, wait_s)
    rclpy.try_shutdown(context=ctx)
    return others


def claim_free_domain(candidates: Sequence[int], tries: int = 8, wait_s: float = 1.0,
                      seed: int | None = None) -> tuple[Any, int]:
    """``(context, domain_id)``: an initialised rclpy Context on the first of ``tries``
    shuffled ``candidates`` that showed no other node; the domain is held from then on (the
    caller shuts the context down).

    Raises:
        RuntimeError: every probed id had nodes on it (lists what was seen).
    """
    import rclpy

    order = list(candidates)
    random.Random(seed).shuffle(order)
    seen = {}
    for d in order[:tries]:
        ctx, others = _probe(d, wait_s)
        if not others:
            return ctx, d
        rclpy.try_shutdown(context=ctx)
        seen[d] = others[:5]
    raise RuntimeError(f"no free ROS domain among {min(tries, len(order))} probed: {seen}")


def find_free_domain(tries: int = 8, wait_s: float = 1.0, seed: int | None = None,
                     exclude: tuple[int, ...] = ()) -> int:
    """A domain id in 1..100 with no visible node.

    Raises:
        RuntimeError: every probed id had nodes on it (lists what was seen).
    """
    import rclpy

    ctx, domain = claim_free_domain([d for d in range(1, 101) if d not in exclude], tries,
                                    wait_s, seed)
    rclpy.try_shutdown(context=ctx)
    return domain
