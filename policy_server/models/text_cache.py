"""Instruction embeddings: a bounded in-memory cache, and on disk only the prompts that
matter, so the text encoder loads only for a prompt nobody has embedded before. numpy only
(importing this never imports torch).

Memory. Two parts:

- *kept* entries, never evicted: the checkpoint's own instructions (its
  ``prompt_embeddings.npz``, read by :func:`use_checkpoint`) and the prompts the operator
  names (:func:`persist_prompts`, the server's ``persist_prompts`` setting);
- every other prompt (a client's) in a least-recently-used cache of at most
  ``max_entries`` entries and ``max_bytes`` bytes (prompt text as Python holds it plus the
  embedding; defaults 1,000 and 10 MB, :func:`configure`). A lookup counts as a use.

Disk. Client prompts are never written. :func:`store` writes a prompt to the user's cache
file ``$HERMITE_PROMPT_CACHE/prompt_embeddings.npz`` (default
``$XDG_CACHE_HOME/hermite_vla_ros``, else ``~/.cache/hermite_vla_ros``; the embedding depends
on the encoder only, not on the checkpoint) only when the operator named it;
:func:`save_checkpoint_cache` writes the prompts in memory into a checkpoint's file (for the
checkpoint's author). A checkpoint's file is only read at run time (a bundled or shared
checkpoint is not modified by serving). Entries read from the user's file that the operator
no longer names go to the bounded cache, and a rewrite keeps at most the cache's bounds, so
neither memory nor the file grows with what clients send.

File format (``.npz``, size proportional to what it holds): ``prompts_utf8`` (uint8, the
prompts' UTF-8 bytes one after another), ``prompt_ends`` (int64, where each prompt ends in
it), ``embeddings`` (float32 (N, 384), unit norm) and ``encoder`` (the encoder's name; a file
written by another encoder is ignored). Files of the earlier layout (``prompts``: one
fixed-width unicode array as wide as its longest prompt) are still read. Files are written to
a temporary file, then renamed, so a reader never sees half a file. Every failure to read or
write a file only costs speed: the prompt is embedded again.

:func:`text_encoder_seconds` is the time this process has spent loading the encoder and
embedding prompts (s), for start-up reports.
"""
from __future__ import annotations

import os
import sys
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CACHE_FILE = "prompt_embeddings.npz"
ENCODER_NAME = "all-MiniLM-L6-v2"
EMBEDDING_DIM = 384
DEFAULT_MAX_ENTRIES = 1000
DEFAULT_MAX_BYTES = 10_000_000
_LOCK = threading.Lock()  # the memory cache
_FILE_LOCK = threading.Lock()  # read-merge-write of a cache file
_SECONDS = [0.0]


def entry_bytes(prompt: str, embedding: np.ndarray) -> int:
    """Memory one cache entry holds, bytes: the prompt as Python stores it plus the
    embedding's array data."""
    return sys.getsizeof(prompt) + int(embedding.nbytes)


def largest_entry_bytes(max_chars: int) -> int:
    """Bytes of the largest cache entry a prompt of at most ``max_chars`` characters makes
    (:func:`entry_bytes` of characters beyond the Basic Multilingual Plane, which Python
    stores in 4 bytes each, plus a float32 embedding)."""
    return entry_bytes("\U0001F916" * int(max_chars), np.zeros(EMBEDDING_DIM, np.float32))


@dataclass(frozen=True)
class CacheStats:
    """What the memory cache holds: ``entries`` / ``bytes`` in the bounded part (client
    prompts) and ``kept`` / ``kept_bytes`` never evicted (checkpoint's and operator's)."""

    entries: int
    bytes: int
    kept: int
    kept_bytes: int
    evicted: int


class PromptCache:
    """Kept entries plus a least-recently-used cache bounded by entries and bytes.

    Args:
        max_entries: most entries in the bounded part (>= 1).
        max_bytes: most bytes (:func:`entry_bytes`) in the bounded part.
    """

    def __init__(self, max_entries: int = DEFAULT_MAX_ENTRIES,
                 max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        self._lru: OrderedDict[str, np.ndarray] = OrderedDict()
        self._kept: dict[str, np.ndarray] = {}
        self._bytes = 0
        self._kept_bytes = 0
        self.evicted = 0
        self.max_entries, self.max_bytes = 1, 1
        self.resize(max_entries, max_bytes)

    def resize(self, max_entries: int, max_bytes: int) -> None:
        """Change the bounds (evicts at once if over them).

        Raises:
            ValueError: a bound below 1.
        """
        if max_entries < 1 or max_bytes < 1:
            raise ValueError(f"prompt cache bounds must be >= 1, got max_entries="
                             f"{max_entries}, max_bytes={max_bytes}")
        self.max_entries, self.max_bytes = int(max_entries), int(max_bytes)
        self._shrink()

    def get(self, prompt: str) -> np.ndarray | None:
        """The embedding, or None; a hit in the bounded part becomes the most recent."""
        found = self._kept.get(prompt)
        if found is not None:
            return found
        found = self._lru.get(prompt)
        if found is not None:
            self._lru.move_to_end(prompt)
        return found

    def put(self, prompt: str, embedding: np.ndarray) -> None:
        """Add to the bounded part (a kept prompt stays kept). An entry larger than
        ``max_bytes`` on its own is not cached."""
        if prompt in self._kept:
            return
        old = self._lru.pop(prompt, None)
        if old is not None:
            self._bytes -= entry_bytes(prompt, old)
        size = entry_bytes(prompt, embedding)
        if size > self.max_bytes:
            return
        self._lru[prompt] = embedding
        self._bytes += size
        self._shrink()

    def keep(self, prompt: str, embedding: np.ndarray) -> None:
        """Add as a kept entry (moved out of the bounded part if there)."""
        old = self._lru.pop(prompt, None)
        if old is not None:
            self._bytes -= entry_bytes(prompt, old)
        if prompt not in self._kept:
            self._kept[prompt] = embedding
            self._kept_bytes += entry_bytes(prompt, embedding)

    def _shrink(self) -> None:
        while self._lru and (len(self._lru) > self.max_entries or self._bytes > self.max_bytes):
            prompt, emb = self._lru.popitem(last=False)
            self._bytes -= entry_bytes(prompt, emb)
            self.evicted += 1

    def items(self) -> dict[str, np.ndarray]:
        """Every entry, kept ones first, then the bounded part from oldest to newest."""
        out = dict(self._kept)
        out.update(self._lru)
        return out

    def stats(self) -> CacheStats:
        return CacheStats(len(self._lru), self._bytes, len(self._kept), self._kept_bytes,
                          self.evicted)

    def clear(self) -> None:
        self._lru.clear()
        self._kept.clear()
        self._bytes = self._kept_bytes = 0
        self.evicted = 0


_CACHE = PromptCache()
_PERSIST: set[str] = set()


def text_encoder_seconds() -> float:
    """Seconds spent so far loading the text encoder and embedding prompts (this process)."""
    return _SECONDS[0]


def add_seconds(seconds: float) -> None:
    """Account ``seconds`` of text-encoder work (called by :mod:`policy_server.models.text`)."""
    with _LOCK:
        _SECONDS[0] += float(seconds)


def configure(max_entries: int = DEFAULT_MAX_ENTRIES, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
    """Bound the in-memory cache of client prompts (entries, bytes).

    Raises:
        ValueError: a bound below 1.
    """
    with _LOCK:
        _CACHE.resize(max_entries, max_bytes)


def cache_stats() -> CacheStats:
    """What the in-memory cache holds now."""
    with _LOCK:
        return _CACHE.stats()


def persist_prompts(prompts: Iterable[str]) -> list[str]:
    """Name prompts whose embeddings are kept in memory for good and written to the user's
    cache file when embedded (the operator's list). Returns those not embedded yet (the
    caller embeds them, e.g. at start-up); the others become kept entries now."""
    missing = []
    with _LOCK:
        for prompt in prompts:
            _PERSIST.add(prompt)
            found = _CACHE.get(prompt)
            if found is None:
                missing.append(prompt)
            else:
                _CACHE.keep(prompt, found)
    return missing


def _decode_prompts(z) -> list[str]:
    if "prompts_utf8" in z.files:
        raw = np.asarray(z["prompts_utf8"], dtype=np.uint8).tobytes()
        ends = np.asarray(z["prompt_ends"], dtype=np.int64).tolist()
        if ends != sorted(ends) or (ends and (ends[0] < 0 or ends[-1] != len(raw))):
            raise ValueError("prompt_ends do not partition prompts_utf8")
        starts = [0] + ends[:-1]
        return [raw[a:b].decode("utf-8") for a, b in zip(starts, ends)]
    return [str(p) for p in z["prompts"].tolist()]


def _read(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["encoder"]) != ENCODER_NAME:
                return {}
            prompts = _decode_prompts(z)
            embs = np.asarray(z["embeddings"], dtype=np.float32)
    except (OSError, KeyError, ValueError, UnicodeDecodeError):
        return {}
    if embs.ndim != 2 or len(prompts) != len(embs):
        return {}
    out = {}
    for p, e in zip(prompts, embs):
        e = e.copy()
        e.setflags(write=False)
        out[p] = e
    return out


def user_cache_dir() -> Path:
    """Where the operator's prompts are kept (see the module docstring)."""
    explicit = os.environ.get("HERMITE_PROMPT_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hermite_vla_ros"


def use_checkpoint(directory: str | Path) -> int:
    """Read the embedding cache of the checkpoint at ``directory`` (its entries are kept)
    and the user's cache (the operator's prompts are kept, any others go to the bounded
    cache); returns how many prompts they held together (0 when neither has any)."""
    own = _read(Path(directory) / CACHE_FILE)
    user = {k: v for k, v in _read(user_cache_dir() / CACHE_FILE).items() if k not in own}
    with _LOCK:
        for prompt, emb in own.items():
            _CACHE.keep(prompt, emb)
        for prompt, emb in user.items():
            if prompt in _PERSIST:
                _CACHE.keep(prompt, emb)
            else:
                _CACHE.put(prompt, emb)
    return len(own) + len(user)


def lookup(prompt: str) -> np.ndarray | None:
    """The cached embedding of ``prompt`` (read-only float32 (384,)), or None."""
    with _LOCK:
        return _CACHE.get(prompt)


def store(prompt: str, embedding: np.ndarray) -> None:
    """Remember ``embedding`` for ``prompt``: a prompt the operator named
    (:func:`persist_prompts`) is kept and added to the user's cache file (left alone when
    it cannot be written); any other stays in the bounded memory cache only."""
    with _LOCK:
        persist = prompt in _PERSIST
        if persist:
            _CACHE.keep(prompt, embedding)
        else:
            _CACHE.put(prompt, embedding)
    if not persist:
        return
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
        entries = _CACHE.items()
    return _write(Path(directory), entries)


def _bounded(entries: dict[str, np.ndarray], first: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``first``, then the newest of ``entries``, within the memory cache's bounds."""
    out = dict(first)
    size = sum(entry_bytes(k, v) for k, v in out.items())
    for prompt, emb in reversed(list(entries.items())):
        if prompt in out:
            continue
        if len(out) >= max(_CACHE.max_entries, len(first)):
            break
        cost = entry_bytes(prompt, emb)
        if size + cost > _CACHE.max_bytes:
            continue
        out[prompt] = emb
        size += cost
    return out


def encode_file(entries: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The arrays of a cache file holding ``entries`` (see the module docstring)."""
    blobs = [p.encode("utf-8") for p in entries]
    embs = (np.stack(list(entries.values())).astype(np.float32) if entries
            else np.zeros((0, 384), np.float32))
    return {"prompts_utf8": np.frombuffer(b"".join(blobs), dtype=np.uint8),
            "prompt_ends": np.cumsum([len(b) for b in blobs], dtype=np.int64),
            "embeddings": embs, "encoder": np.array(ENCODER_NAME)}


def _write(directory: Path, new: dict[str, np.ndarray]) -> int:
    path = directory / CACHE_FILE
    with _FILE_LOCK:
        existing = _read(path)
        if all(k in existing for k in new):
            return len(existing)
        entries = _bounded(existing, new)
        try:
            fd, tmp = tempfile.mkstemp(prefix=".prompt_embeddings.", suffix=".npz",
                                       dir=directory)
        except OSError:
            return 0  # read-only: the cache stays in memory
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **encode_file(entries))
            os.replace(tmp, path)
        except OSError:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            return 0
        return len(entries)


def clear_memory() -> None:
    """Forget the in-memory cache and the operator's prompt list (tests)."""
    with _LOCK:
        _CACHE.clear()
        _PERSIST.clear()
