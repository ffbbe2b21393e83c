"""Support for the driver_node tests: an rclpy context on a ROS domain nobody else on this
machine is using (several test runs and stacks share the host and pick random domains in
1..100; a foreign /clock or /arm/ee_pose on the same domain corrupts a test). The domain is
drawn from 150..200, above the project's usual range and still well inside FastDDS's port
limit (7400 + 250 * 200 + a few dozen participants < 65535), and probed empty first."""
from __future__ import annotations

import os
import random
import time

import pytest

rclpy = pytest.importorskip("rclpy")


def private_context(attempts: int = 10, settle_s: float = 0.4):
    """Return ``(context, domain_id)``: an initialised rclpy Context whose domain showed no
    other node during ``settle_s`` of discovery. Raises RuntimeError after ``attempts``."""
    rng = random.Random(os.getpid() * 1_000_003 + time.monotonic_ns())
    for _ in range(attempts):
        domain = rng.randint(150, 200)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
        probe = rclpy.create_node(f"domain_probe_{os.getpid()}", context=ctx)
        deadline = time.monotonic() + settle_s
        busy = False
        while time.monotonic() < deadline and not busy:
            busy = len(probe.get_node_names()) > 1
            time.sleep(0.05)
        probe.destroy_node()
        if not busy:
            return ctx, domain
        rclpy.shutdown(context=ctx)
    raise RuntimeError(f"no free ROS domain found in {attempts} tries")


def test_private_context_is_empty_and_isolated():
    ctx, domain = private_context()
    try:
        assert 150 <= domain <= 200
        node = rclpy.create_node("support_self_check", context=ctx)
        time.sleep(0.2)
        assert node.get_node_names() == ["support_self_check"]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
