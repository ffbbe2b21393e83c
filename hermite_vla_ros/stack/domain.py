"""Pick a ROS domain nobody else uses on this machine (shells: uses rclpy).

Several stacks on one machine (parallel test runs, a colleague's demo) see each other when they
share a ``ROS_DOMAIN_ID`` even with localhost-only discovery; two ``driver_node`` publishing
``/clock`` on one domain corrupt both runs. :func:`claim_free_domain` probes candidate ids and
keeps the context of the first with no node on it (the test fixtures use it);
:func:`find_free_domain` returns just the id (the stack launcher); :func:`nodes_on_domain` lists
what is on one id.

A probe alone races: two runs that probe one id at the same moment both see it empty. So a
candidate is first reserved on this host with an exclusive ``flock`` on
``<tmp>/hermite_vla_ros_domain_<id>.lock`` (skipped when another process holds it), held
until the claimed context shuts down (:func:`claim_free_domain`) or the process ends
(:func:`find_free_domain`, or :func:`release_domain`); the kernel drops it when a
process dies.
"""
from __future__ import annotations

import fcntl
import os
import random
import tempfile
import time
from collections.abc import Sequence
from typing import Any

PROBE_POLL_S = 0.05
_HELD: dict[int, int] = {}  # domain id -> fd of its host lock, for this process's lifetime


def _reserve(domain_id: int) -> int | None:
    """An open fd holding this host's exclusive lock on ``domain_id``, or None when another
    process holds it."""
    path = os.path.join(tempfile.gettempdir(), f"hermite_vla_ros_domain_{domain_id}.lock")
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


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


def _claim(candidates: Sequence[int], tries: int, wait_s: float,
           seed: int | None) -> tuple[Any, int, int]:
    """``(context, domain_id, lock_fd)`` of the first free candidate (see claim_free_domain)."""
    import rclpy

    order = list(candidates)
    random.Random(seed).shuffle(order)
    seen = {}
    for d in order:
        if len(seen) >= tries:
            break
        fd = _reserve(d)
        if fd is None:  # another run on this host holds it
            continue
        try:
            ctx, others = _probe(d, wait_s)
        except BaseException:
            os.close(fd)
            raise
        if not others:
            return ctx, d, fd
        os.close(fd)
        rclpy.try_shutdown(context=ctx)
        seen[d] = others[:5]
    raise RuntimeError(f"no free ROS domain among {len(seen)} probed (ids held by other runs "
                       f"on this host skipped): {seen}")


def claim_free_domain(candidates: Sequence[int], tries: int = 8, wait_s: float = 1.0,
                      seed: int | None = None) -> tuple[Any, int]:
    """``(context, domain_id)``: an initialised rclpy Context on the first of the shuffled
    ``candidates`` that no other run on this host holds and that showed no other node (at
    most ``tries`` probes); the domain is held from then on, its host lock until the caller
    shuts the context down.

    Raises:
        RuntimeError: every probed id had nodes on it (lists what was seen).
    """
    ctx, domain, fd = _claim(candidates, tries, wait_s, seed)
    ctx.on_shutdown(lambda: os.close(fd))  # a plain function: the context holds it strongly
    return ctx, domain


def find_free_domain(tries: int = 8, wait_s: float = 1.0, seed: int | None = None,
                     exclude: tuple[int, ...] = ()) -> int:
    """A domain id in 1..100 with no visible node, reserved on this host until this
    process ends (the stack launcher's children use it).

    Raises:
        RuntimeError: every probed id had nodes on it (lists what was seen).
    """
    import rclpy

    ctx, domain, fd = _claim([d for d in range(1, 101) if d not in exclude], tries, wait_s,
                             seed)
    _HELD[domain] = fd  # the launched stack's lifetime: released when this process ends
    rclpy.try_shutdown(context=ctx)
    return domain


def release_domain(domain_id: int) -> None:
    """Give back this process's host lock on ``domain_id`` (from :func:`find_free_domain`);
    nothing happens for an id it does not hold."""
    fd = _HELD.pop(domain_id, None)
    if fd is not None:
        os.close(fd)
