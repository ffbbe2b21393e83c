"""run_node stops a node's worker threads before the ROS context goes away: a node whose
thread publishes as fast as it can is stopped with SIGINT / SIGTERM many times, and the thread
never sees "publisher's context is invalid" (with rclpy's own signal handlers it did, and once
the process hung; test_driver_node_process.py met it)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
from hermite_vla_ros.ros_env import ros_environment  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.timeout(240)

NODE = textwrap.dedent('''
    import sys, threading, time
    from std_msgs.msg import String
    from rclpy.node import Node
    from hermite_vla_ros.nodes.node_main import run_node

    class Busy(Node):
        def __init__(self):
            super().__init__("busy_publisher")
            self.pub = self.create_publisher(String, "/busy", 10)
            self.stop = threading.Event()
            self.thread = threading.Thread(target=self.run, daemon=True)
            self.thread.start()
            print("ready", flush=True)  # built: run_node stops in order from here on

        def run(self):
            while not self.stop.is_set():
                self.pub.publish(String(data="x"))

        def close(self):
            self.stop.set()
            self.thread.join(5)
            return 0

    sys.exit(run_node(Busy, name="busy", finish=lambda n: n.close()))
''')


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_the_threads_before_the_context(ros_domain, tmp_path, sig):
    _, domain_id = ros_domain
    script = tmp_path / "busy_node.py"
    script.write_text(NODE)
    env = ros_environment(domain_id=domain_id, log_dir=tmp_path / "ros",
                          base=dict(os.environ, PYTHONPATH=str(ROOT)))
    for attempt in range(6):
        proc = subprocess.Popen([sys.executable, str(script)], env=env, cwd=ROOT, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.3 + 0.1 * attempt)  # the thread is publishing
        proc.send_signal(sig)
        try:
            out, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
            pytest.fail(f"attempt {attempt}: the node did not exit within 30 s of {sig!r}:\n{out}")
        assert proc.returncode == 0 and "Traceback" not in out, f"attempt {attempt}:\n{out}"
