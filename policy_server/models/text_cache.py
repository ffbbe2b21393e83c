"""Instruction embeddings cached with the checkpoint, so the text encoder loads only for a
prompt the checkpoint has not seen. numpy only (importing this never imports torch).

The cache of a checkpoint is ``<checkpoint>/prompt_embeddings.npz``: ``prompts`` (unicode
array), ``embeddings`` (float32 (N, 384), unit norm) and ``encoder`` (the encoder's name; a
file written by another encoder is ignored). :func:`use_checkpoint` (called by whoever loads a
checkpoint for serving) reads it and the user's cache; at run time a checkpoint's file is
only read (a bundled or shared checkpoint is not modified by serving a new prompt).
:func:`store` adds a newly embedded prompt to memory and to the user's cache file,
``$HERMITE_PROMPT_CACHE/prompt_embeddings.npz`` (default ``$XDG_CACHE_HOME/hermite_vla_ros``,
else ``~/.cache/hermite_vla_ros``; the embedding depends on the encoder only, not on the
checkpoint); :func:`save_checkpoint_cache` writes the prompts in memory into a checkpoint's
file (for the checkpoint's author). Files are written to a temporary file, then renamed, so a
reader never sees half a file. Every failure to read or write a file only costs speed: the
prompt is embedded again.

:func:`text_encoder_seconds` is the time this process has spent loading the encoder and
embedding prompts (s), for start-up reports.
"""
from __future__ import annotations

import os
import tempfile
import threading
from pathlib import Path

import numpy as np

CACHE_FILE = "prompt_embeddings.npz"
ENCODER_NAME = "all-MiniLM-L6-v2"
_LOCK = threading.Lock()
_MEMORY: dict[str, np.ndarray] = {}
_SECONDS = [0.0]


def text_encoder_seconds() -> float:
    """Seconds spent so far loading the text encoder and embedding prompts (this process)."""
    return _SECONDS[0]


def add_seconds(seconds: float) -> None:
    """Account ``seconds`` of text-encoder work (called by :mod:`policy_server.models.text`)."""
    with _LOCK:
        _SECONDS[0] += float(seconds)


def _read(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["encoder"]) != ENCODER_NAME:
                return {}
            prompts, embs = z["prompts"], np.asarray(z["embeddings"], dtype=np.float32)
    except (OSError, KeyError, ValueError):
        return {}
    if embs.ndim != 2 or len(prompts) != len(embs):
        return {}
    out = {}
    for p, e in zip(prompts.tolist(), embs):
        e = e.copy()
        e.setflags(write=False)
        out[str(p)] = e
    return out


def user_cache_dir() -> Path:
    """Where newly embedded prompts are kept (see the module docstring)."""
    explicit = os.environ.get("HERMITE_PROMPT_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hermite_vla_ros"


def _remember(found: dict[str, np.ndarray]) -> None:
    with _LOCK:
        for k, v in found.items():
            _MEMORY.setdefault(k, v)


def use_checkpoint(directory: str | Path) -> int:
    """Read the embedding cache of the checkpoint at ``directory`` and the user's cache;
    returns how many prompts they held together (0 when neither has any)."""
    found = _read(Path(directory) / CACHE_FILE)
    found.update({k: v for k, v in _read(user_cache_dir() / CACHE_FILE).items()
                  if k not in found})
    _remember(found)
    return len(found)


def lookup(prompt: str) -> np.ndarray | None:
    """The cached embedding of ``prompt`` (read-only float32 (384,)), or None."""
    return _MEMORY.get(prompt)


def store(prompt: str, embedding: np.ndarray) -> None:
    """Remember ``embedding`` for ``prompt`` and add it to the user's cache file (left alone
    when it cannot be written)."""
    with _LOCK:
        _MEMORY[prompt] = embedding
    directory = user_cache_dir()
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    _write(directory, {prompt: embedding})


def save_checkpoint_cache(directory: str | Path) -> int:
    """Write every prompt in memory into the cache file of the checkpoint at ``directory``
    (its author ships it with the checkpoint); returns how many the file holds."""
    with _LOCK:
        entries = dict(_MEMORY)
    return _write(Path(directory), entries)


def _write(directory: Path, new: dict[str, np.ndarray]) -> int:
    path = directory / CACHE_FILE
    with _LOCK:
        entries = _read(path)
        if all(k in entries for k in new):
            return len(entries)
        entries.update(new)
        try:
            fd, tmp = tempfile.mkstemp(prefix=".prompt_embeddings.", suffix=".npz",
                                       dir=directory)
        except OSError:
            return 0  # read-only: the cache stays in memory
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, prompts=np.array(list(entries), dtype=str),
                         embeddings=np.stack(list(entries.values())).astype(np.float32),
                         encoder=np.array(ENCODER_NAME))
            os.replace(tmp, path)
        except OSError:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            return 0
        return len(entries)


def clear_memory() -> None:
    """Forget the in-memory cache and the registered checkpoints (tests)."""
    with _LOCK:
        _MEMORY.clear()
