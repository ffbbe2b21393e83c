"""The Jazzy ``main()`` pattern shared by every node of the stack.

init -> build the node -> spin a single-threaded executor in ``try`` -> on Ctrl-C /
SIGTERM / external shutdown fall through -> ``finish(node)`` (flush, close hardware) ->
``destroy_node()`` -> ``rclpy.try_shutdown()``. Errors listed in ``fatal`` (bad config, an
unreachable arm) are printed as one line naming the node and give exit code 1.

Shutdown order: SIGINT / SIGTERM only ask the spin loop to stop (rclpy's own signal handlers
are not installed: they shut the context down at once, while a node's worker thread — the
driver's tick thread — may still be publishing, which raised "publisher's context is invalid"
in that thread and once left the process hanging). The context is shut down last, after
``finish`` has stopped the node's threads.
"""
from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

SIGNAL_POLL_S = 0.1
"""How often the spin loop looks at the stop request (s); callbacks are not delayed by it."""


def _interrupt(*_) -> None:
    raise KeyboardInterrupt


def _install_signals(handler: Callable) -> dict:
    """SIGINT and SIGTERM call ``handler`` (main thread only; elsewhere nothing is installed).
    Returns the previous handlers, to restore."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}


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
    stop = threading.Event()
    previous = _install_signals(_interrupt)  # while the node is built: abort at once
    node: Node | None = None
    code = 0
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        node = make_node()
        _install_signals(lambda *_: stop.set())  # from now on: stop in order
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and executor.context.ok():
            executor.spin_once(timeout_sec=SIGNAL_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except fatal as exc:
        print(f"{name}: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        _install_signals(_interrupt)  # a further signal cuts a hanging finish short
        try:
            if node is not None:
                if finish is not None:
                    code = finish(node) or code
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    return code
