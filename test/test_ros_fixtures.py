"""Self-checks of the shared ROS test fixtures (conftest.py, ros_fixtures.py): the probed
domain is empty and private, wait_for fails naming what it waited for, and a session tears
its spin threads (one per node) down before its context."""
from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")
from std_msgs.msg import String  # noqa: E402

from ros_fixtures import DOMAIN_RANGE, publish_until, wait_for  # noqa: E402


def test_probed_domain_is_empty_and_isolated(ros):
    lo, hi = DOMAIN_RANGE
    assert lo <= ros.domain_id <= hi
    node = ros.node("support_self_check")
    ros.spin()
    assert node.get_node_names() == ["support_self_check"]
    # the probe would notice this node: a second context on the same domain sees it
    from hermite_vla_ros.stack.domain import nodes_on_domain

    wait_for(lambda: "support_self_check" in nodes_on_domain(ros.domain_id, wait_s=2.0), 30,
             what="a probe on the same domain to see support_self_check")


def test_wait_for_names_what_it_waited_for():
    assert wait_for(lambda: 7, 0.1, what="seven") == 7
    with pytest.raises(AssertionError, match=r"timed out after 0.05 s waiting for the answer; "
                                             r"last seen: 41"):
        wait_for(lambda: False, 0.05, what="the answer", detail=lambda: 41)


def test_session_delivers_and_tears_down_in_order(ros):
    got: list[str] = []
    pub_node = ros.node("fixture_pub")
    sub_node = ros.node("fixture_sub")
    sub_node.create_subscription(String, "/fixture_check", lambda m: got.append(m.data), 10)
    pub = pub_node.create_publisher(String, "/fixture_check", 10)
    order: list[tuple[bool, bool]] = []
    ros.add(rclpy.create_node("fixture_order", context=ros.context),
            after_spin=lambda: order.append((any(t.is_alive() for t in ros._threads),
                                              ros.context.ok())))
    ros.spin()
    publish_until(lambda: pub.publish(String(data="hi")), lambda: got, what="/fixture_check")
    ros.stop()
    assert len(ros._threads) == 3  # one executor thread per node
    assert order == [(False, True)]  # spin threads joined while the context was still up
    assert not ros.context.ok()  # ... and the context shut down last
    ros.stop()  # idempotent (the fixture calls it again)


def test_a_domain_held_by_another_run_on_this_host_is_skipped(tmp_path):
    """Two runs that probe one id at once both see it empty: the host lock (an flock another
    process holds) makes the second skip it; the lock goes with the claimed context."""
    import subprocess
    import sys
    import tempfile

    from hermite_vla_ros.stack import domain as dom

    held, free = 207, 208  # outside the fixtures' and the launcher's ranges
    path = f"{tempfile.gettempdir()}/hermite_vla_ros_domain_{held}.lock"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, os, sys, time\n"
         f"fd = os.open({path!r}, os.O_RDWR | os.O_CREAT, 0o666)\n"
         "fcntl.flock(fd, fcntl.LOCK_EX)\nprint('held', flush=True)\ntime.sleep(120)"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        ctx, got = dom.claim_free_domain([held, free], tries=2, wait_s=0.2)
        assert got == free
        with pytest.raises(RuntimeError, match="no free ROS domain among 0 probed"):
            dom.claim_free_domain([held, free], tries=2, wait_s=0.2)  # ours now, and the other's
        rclpy.shutdown(context=ctx)
        ctx2, again = dom.claim_free_domain([free], tries=1, wait_s=0.2)  # released with ctx
        assert again == free
        rclpy.shutdown(context=ctx2)
    finally:
        holder.kill()
        holder.wait()
    ctx3, back = dom.claim_free_domain([held], tries=1, wait_s=0.2)  # the holder is gone
    assert back == held
    rclpy.shutdown(context=ctx3)
