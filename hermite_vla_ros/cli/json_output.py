"""``--json`` convention: stdout carries exactly one JSON object, everything else goes to stderr.

:func:`json_mode` (entered by ``hermite-vla`` around a subcommand run with ``--json``) points
``sys.stdout`` at stderr, and, where stdout is the process's file descriptor 1, also fd 1 (so
what C extensions and child processes write lands on stderr too); :func:`print_json` writes the
one result object to the real stdout. Without ``--json`` both are plain prints.
"""
from __future__ import annotations

import contextlib
import json
import os
import sys
from collections.abc import Iterator
from typing import Any, TextIO

_RESULT: list[TextIO] = []  # the real stdout while json_mode is active (innermost last)


def _fileno(stream: TextIO) -> int | None:
    try:
        return stream.fileno()
    except (AttributeError, OSError, ValueError):
        return None


@contextlib.contextmanager
def json_mode(enabled: bool) -> Iterator[None]:
    """While active (``enabled``), prints go to stderr and only :func:`print_json` reaches stdout."""
    if not enabled:
        yield
        return
    real = sys.stdout
    real.flush()
    saved_fd = None
    if _fileno(real) == 1 and _fileno(sys.stderr) is not None:
        saved_fd = os.dup(1)
        os.dup2(sys.stderr.fileno(), 1)
        real = os.fdopen(saved_fd, "w", closefd=False)
    _RESULT.append(real)
    sys.stdout = sys.stderr
    try:
        yield
    finally:
        sys.stdout.flush()
        _RESULT.pop()
        real.flush()
        if saved_fd is not None:
            os.dup2(saved_fd, 1)
            os.close(saved_fd)
            sys.stdout = sys.__stdout__ if _fileno(sys.__stdout__) == 1 else sys.stdout
        else:
            sys.stdout = real


def print_json(obj: Any, **dumps_kwargs: Any) -> None:
    """Write ``obj`` as one line of JSON to the real stdout (``json.dumps`` keyword arguments
    pass through, e.g. ``allow_nan=False``)."""
    stream = _RESULT[-1] if _RESULT else sys.stdout
    stream.write(json.dumps(obj, **dumps_kwargs) + "\n")
    stream.flush()
