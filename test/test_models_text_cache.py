"""The prompt-embedding cache stays bounded, and only the prompts that matter reach the disk.

Embeddings here are random unit vectors stored through the cache's own API (no text
encoder), so a thousand long prompts take a fraction of a second. The encoder path itself is
covered by test_models_text.py.
"""
from __future__ import annotations

import numpy as np
import pytest

from policy_server.models import text_cache
from policy_server.models.text_cache import CACHE_FILE, PromptCache, entry_bytes


def _emb(seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=384).astype(np.float32)
    v /= np.linalg.norm(v)
    v.setflags(write=False)
    return v


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("HERMITE_PROMPT_CACHE", str(tmp_path / "user"))
    text_cache.clear_memory()
    text_cache.configure()
    yield tmp_path / "user"
    text_cache.clear_memory()
    text_cache.configure()


def test_the_cache_stays_within_its_bounds_after_a_thousand_distinct_long_prompts(fresh_cache):
    def long(i: int, word: str) -> str:
        return f"{i:04d} " + word * (2043 // len(word))  # about 2,048 characters

    for i in range(1000):
        text_cache.store(long(i, "long prompt "), _emb(i))
    stats = text_cache.cache_stats()
    assert stats.entries == 1000 and stats.bytes <= text_cache.DEFAULT_MAX_BYTES
    for i in range(1000, 1100):  # the entry bound: the oldest go first
        text_cache.store(long(i, "long prompt "), _emb(i))
    stats = text_cache.cache_stats()
    assert stats.entries == 1000 and stats.evicted == 100
    assert text_cache.lookup(long(99, "long prompt ")) is None
    assert text_cache.lookup(long(100, "long prompt ")) is not None
    for i in range(1000):  # 5,000 CJK characters (2 bytes each): the byte bound bites
        text_cache.store(f"{i:04d} " + "\u6293\u4f4f\u7ea2\u8272\u65b9\u5757" * 833, _emb(i))
    stats = text_cache.cache_stats()
    assert stats.bytes <= text_cache.DEFAULT_MAX_BYTES
    assert 800 < stats.entries < 900
    assert not fresh_cache.exists() or not any(fresh_cache.iterdir())  # nothing on disk


def test_least_recently_used_goes_first_and_a_lookup_counts_as_use():
    cache = PromptCache(max_entries=3, max_bytes=10**9)
    for p in "abc":
        cache.put(p, _emb(ord(p)))
    assert cache.get("a") is not None  # a is now the most recent
    cache.put("d", _emb(4))
    assert cache.get("b") is None and all(cache.get(p) is not None for p in "acd")
    assert cache.stats().entries == 3 and cache.stats().evicted == 1


def test_the_byte_bound_counts_text_and_embedding_and_skips_an_oversized_entry():
    one = entry_bytes("x" * 1000, _emb(0))
    assert one >= 1000 + 384 * 4
    cache = PromptCache(max_entries=100, max_bytes=2 * one)
    for i in range(5):
        cache.put(f"{i}" + "x" * 999, _emb(i))
    assert cache.stats().entries == 2 and cache.stats().bytes <= 2 * one
    cache.put("y" * 10_000, _emb(9))  # larger than the whole bound: not cached at all
    assert cache.get("y" * 10_000) is None and cache.stats().entries == 2


def test_kept_entries_are_never_evicted(tmp_path, fresh_cache):
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    np.savez(ckpt / CACHE_FILE, **text_cache.encode_file({"open the pot": _emb(1)}))
    text_cache.configure(max_entries=2, max_bytes=10**6)
    assert text_cache.use_checkpoint(ckpt) == 1
    for i in range(10):
        text_cache.store(f"client prompt {i}", _emb(10 + i))
    assert text_cache.lookup("open the pot") is not None  # the checkpoint's own
    stats = text_cache.cache_stats()
    assert stats.kept == 1 and stats.entries == 2


def test_only_operator_prompts_are_written_and_the_file_grows_with_its_content(fresh_cache):
    assert text_cache.persist_prompts(["stack the blocks"]) == ["stack the blocks"]
    text_cache.store("a client's prompt " + "z" * 2000, _emb(1))
    assert not (fresh_cache / CACHE_FILE).exists()  # client prompts stay in memory
    text_cache.store("stack the blocks", _emb(2))
    path = fresh_cache / CACHE_FILE
    assert path.exists()
    small = path.stat().st_size
    text_cache.persist_prompts(["q" * 2000])
    text_cache.store("q" * 2000, _emb(3))
    grown = path.stat().st_size - small
    text_cache.persist_prompts(["pour"])
    text_cache.store("pour", _emb(4))
    # a short prompt after a long one costs its own bytes plus an embedding, not the
    # longest prompt's width (the old fixed-width layout added 4 bytes x 2000 here)
    assert path.stat().st_size - small - grown < 2000
    assert 2000 <= grown < 2000 + 384 * 4 + 1000
    text_cache.clear_memory()
    assert text_cache.use_checkpoint(fresh_cache.parent / "no-checkpoint") == 3
    np.testing.assert_array_equal(text_cache.lookup("stack the blocks"), _emb(2))
    assert text_cache.lookup("a client's prompt " + "z" * 2000) is None


def test_a_file_of_the_earlier_fixed_width_layout_is_still_read(tmp_path, fresh_cache):
    np.savez(tmp_path / CACHE_FILE, prompts=np.array(["warm up", "open the pot"]),
             embeddings=np.stack([_emb(1), _emb(2)]),
             encoder=np.array(text_cache.ENCODER_NAME))
    assert text_cache.use_checkpoint(tmp_path) == 2
    np.testing.assert_array_equal(text_cache.lookup("open the pot"), _emb(2))


def test_a_rewrite_of_an_oversized_user_file_keeps_only_what_the_bounds_allow(fresh_cache):
    fresh_cache.mkdir()
    old = {f"{i} " + "w" * 3000: _emb(i) for i in range(50)}  # 50 x 12 KB as '<U' text
    np.savez(fresh_cache / CACHE_FILE, prompts=np.array(list(old)),
             embeddings=np.stack(list(old.values())), encoder=np.array(text_cache.ENCODER_NAME))
    text_cache.configure(max_entries=10, max_bytes=10**6)
    assert text_cache.use_checkpoint(fresh_cache.parent / "none") == 50
    assert text_cache.cache_stats().entries == 10  # read into the bounded part
    text_cache.persist_prompts(["pick"])
    text_cache.store("pick", _emb(99))
    kept = text_cache._read(fresh_cache / CACHE_FILE)
    assert "pick" in kept and len(kept) == 10


def test_broken_or_foreign_files_only_cost_speed(tmp_path, fresh_cache):
    np.savez(tmp_path / CACHE_FILE, **dict(text_cache.encode_file({"a": _emb(0)}),
                                         encoder=np.array("another-encoder")))
    assert text_cache.use_checkpoint(tmp_path) == 0
    bad = dict(text_cache.encode_file({"a": _emb(0), "b": _emb(1)}))
    bad["prompt_ends"] = np.array([5, 1])
    np.savez(tmp_path / CACHE_FILE, **bad)
    assert text_cache.use_checkpoint(tmp_path) == 0
    (tmp_path / CACHE_FILE).write_bytes(b"not an npz")
    assert text_cache.use_checkpoint(tmp_path) == 0


def test_the_batchers_prompt_memo_keeps_only_the_recent_prompts():
    import torch

    from policy_server.models.inputs import PROMPT_MEMO_ENTRIES, ObservationBatcher
    from test_models_fixtures import SPEC, tiny_model

    batcher = ObservationBatcher(SPEC, tiny_model("flow"), None, torch.device("cpu"))
    first = batcher.prompt("pick up the block").copy()
    for i in range(3 * PROMPT_MEMO_ENTRIES):
        batcher.prompt(f"prompt number {i} " + "x" * 500)
        batcher.prompt("pick up the block")  # the robot's own prompt, used all along
    assert len(batcher._prompts) == PROMPT_MEMO_ENTRIES
    assert "pick up the block" in batcher._prompts
    assert "prompt number 0 " + "x" * 500 not in batcher._prompts
    np.testing.assert_array_equal(batcher.prompt("pick up the block"), first)
