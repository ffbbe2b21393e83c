"""The Jazzy ``main()`` pattern shared by every node of the stack.

init -> build the node -> spin a single-threaded executor in ``try`` -> on Ctrl-C /
SIGTERM / external shutdown fall through -> ``finish(node)`` (flush, close hardware) ->
``destroy_node()`` -> ``rclpy.try_shutdown()``. Errors listed in ``fatal`` (bad config, an
unreachable arm) are printed as one line naming the node and give exit code 1.
"""
from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def run_node(
    make_node: Callable[[], Node],
    args: list[str] | None = None,
    *,
    name: str,
    fatal: tuple[type[BaseException], ...] = (),
    finish: Callable[[Node], int] | None = None,
) -> int:
    """Run one node until shutdown; returns the process exit code (0 on a clean stop).

    Args:
        make_node: builds the node (after ``rclpy.init``).
        args: ROS command-line arguments (``--ros-args ...``); None = ``sys.argv``.
        name: node name used in error lines.
        fatal: exception types that end the node with exit code 1 and a one-line message.
        finish: called with the node before ``destroy_node``; its return value is the exit
            code when nothing else failed (e.g. the recorder reports an incomplete bag).
    """
    rclpy.init(args=args)
    node: Node | None = None
    code = 0
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except fatal as exc:
        print(f"{name}: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        if node is not None:
            if finish is not None:
                code = finish(node) or code
            node.destroy_node()
        rclpy.try_shutdown()
    return code
