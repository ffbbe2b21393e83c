"""The Jazzy ``main()`` pattern shared by every node of the stack.

init -> build the node -> freeze what is alive out of the garbage collector's scans ->
spin a single-threaded executor in ``try`` -> on Ctrl-C /
SIGTERM / external shutdown fall through -> ``finish(node)`` (flush, close hardware) ->
``destroy_node()`` -> ``rclpy.try_shutdown()``. Errors listed in ``fatal`` (an unreachable
arm) are printed as one line naming the node and give exit code 1; so are user errors while
the node starts (:data:`STARTUP_ERRORS`: a bad parameter file, a bad config value, a bad
checkpoint, a missing file or server). Any other exception is a bug and keeps its traceback.

Shutdown order: SIGINT / SIGTERM only ask the spin loop to stop (rclpy's own signal handlers
are not installed: they shut the context down at once, while a node's worker thread — the
driver's tick thread — may still be publishing, which raised "publisher's context is invalid"
in that thread and once left the process hanging). After ``finish`` has stopped the node's
threads the executor is shut down (it drops the ready entities of its last wait, so nothing
is taken from a subscription any more), then the node is destroyed, then the context.
"""
from __future__ import annotations

import gc
import signal
import sys
import threading
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from hermite_vla_ros.config_schema import error_line

SIGNAL_POLL_S = 0.1
"""How often the spin loop looks at the stop request (s); callbacks are not delayed by it."""

STARTUP_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError)
"""User errors while a node starts, reported as one line: ConfigError, CheckpointError and the
policy's chunk-layout check are ValueErrors, rcl's rejection of the arguments or the parameter
file is turned into one; a missing file or an unreachable policy server is an OSError."""
EXECUTOR_SHUTDOWN_S = 5.0
"""How long the executor gets to finish a running callback at shutdown (s)."""


def freeze_startup_objects() -> None:
    """Move every object alive now (modules, the built node) out of the cyclic garbage
    collector's reach (``gc.freeze``): a full collection then scans only what was made
    since. Without it a full collection stalls a tick of the executor node for many periods,
    which a real-time loop cannot absorb (docs/bench/executor_node.md)."""
    gc.collect()
    gc.freeze()


class StartupError(ValueError):
    """rcl rejected the node's ROS arguments (``--ros-args``, the parameter file)."""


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
        fatal: exception types that end the node with exit code 1 and a one-line message
            at any time (:data:`STARTUP_ERRORS` do so only while the node is built).
        finish: called with the node before ``destroy_node``; its return value is the exit
            code when nothing else failed (e.g. the recorder reports an incomplete bag).
    """
    stop = threading.Event()
    previous = _install_signals(_interrupt)  # while the node is built: abort at once
    node: Node | None = None
    executor: SingleThreadedExecutor | None = None
    code = 0
    try:
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except RuntimeError as exc:  # rclpy's RCLError: bad --ros-args or parameter file
            raise StartupError(f"bad ROS arguments: {exc}") from None
        node = make_node()
        freeze_startup_objects()
        _install_signals(lambda *_: stop.set())  # from now on: stop in order
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and executor.context.ok():
            executor.spin_once(timeout_sec=SIGNAL_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except fatal as exc:
        print(f"{name}: {error_line(exc)}", file=sys.stderr, flush=True)
        code = 1
    except STARTUP_ERRORS as exc:
        if executor is not None:  # the node was running: not a start-up error
            raise
        print(f"{name}: {error_line(exc)}", file=sys.stderr, flush=True)
        code = 1
    finally:
        _install_signals(_interrupt)  # a further signal cuts a hanging finish short
        try:
            if node is not None and finish is not None:
                code = finish(node) or code
            if executor is not None:  # no callback and no take from here on
                executor.shutdown(timeout_sec=EXECUTOR_SHUTDOWN_S)
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    return code
