"""Prompts of a request: their length limit, and encoding the unseen ones off the inference
thread.

A policy may expose two optional methods (``LocalPolicy`` does):

- ``prompt_ready(prompt) -> bool``: cheap; True when inference on ``prompt`` will not run
  the text encoder;
- ``prepare_prompt(prompt) -> None``: slow; computes and caches the prompt's features.

:class:`PromptWorker` calls ``prepare_prompt`` on a thread of its own for each prompt that
is not ready, before the request joins the inference queue. A request with a known prompt
never waits for it: only the request with the unseen prompt waits for its embedding (and
unseen prompts of several clients wait for each other, one at a time). A policy without the
methods (a Ray fleet, a test policy) is served as before.

:func:`apply_prompt_settings` applies the server's prompt-cache settings
(``prompt_cache_entries``, ``prompt_cache_bytes``, ``persist_prompts``) to the process's
embedding cache (:mod:`policy_server.models.text_cache`); the server does so when built.
"""
from __future__ import annotations

import asyncio
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from policy_server.models import text_cache
from policy_server.policy import Policy
from policy_server.server.config import ServerConfig
from policy_server.server.schema import leaf_paths

__all__ = ["PromptWorker", "apply_prompt_settings", "text_paths", "text_values", "too_long"]


def apply_prompt_settings(policy: Policy, cfg: ServerConfig) -> int:
    """Bound the embedding cache by ``cfg.prompt_cache_entries`` / ``prompt_cache_bytes``,
    keep the ``persist_prompts`` for good and embed those not embedded yet (with the
    policy's ``prepare_prompt``, when it has one). Idempotent; returns how many prompts it
    embedded.

    Raises:
        RuntimeError: the policy's text encoder cannot be loaded (its packages missing).
    """
    text_cache.configure(cfg.prompt_cache_entries, cfg.prompt_cache_bytes)
    missing = text_cache.persist_prompts(cfg.persist_prompts)
    prepare = getattr(policy, "prepare_prompt", None)
    if not callable(prepare):
        return 0
    for prompt in missing:
        prepare(prompt)
    return len(missing)


def text_paths(spec: Mapping[str, Any]) -> list[tuple[str, ...]]:
    """Key paths of the ``"str"`` leaves of an ``observation_spec`` (the prompts)."""
    return [tuple(path.split("/")) for path, leaf in leaf_paths(spec).items()
            if leaf["dtype"] == "str"]


def text_values(obs: Mapping[str, Any], paths: list[tuple[str, ...]]) -> list[tuple[str, str]]:
    """``(slash path, text)`` of each checked observation's text leaf."""
    out = []
    for path in paths:
        node: Any = obs
        for key in path:
            node = node[key]
        out.append(("/".join(path), node))
    return out


def too_long(texts: list[tuple[str, str]], max_chars: int) -> str | None:
    """The refusal for the first text over ``max_chars`` characters, or None."""
    for path, text in texts:
        if len(text) > max_chars:
            return (f"observation key {path!r}: prompt of {len(text)} characters is over the "
                    f"limit of {max_chars} (server max_prompt_chars); send a shorter "
                    f"instruction")
    return None


class PromptWorker:
    """Embed unseen prompts on one worker thread of their own.

    Args:
        policy: the served policy; without ``prompt_ready`` / ``prepare_prompt`` the worker
            does nothing.
    """

    def __init__(self, policy: Policy) -> None:
        ready = getattr(policy, "prompt_ready", None)
        prepare = getattr(policy, "prepare_prompt", None)
        self.enabled = callable(ready) and callable(prepare)
        self._ready, self._prepare = ready, prepare
        self._pool = (ThreadPoolExecutor(max_workers=1, thread_name_prefix="prompt-encode")
                      if self.enabled else None)
        self.prepared = 0  # prompts embedded on the worker since start

    async def prepare(self, prompts: list[str]) -> float:
        """Make every prompt ready; returns the milliseconds spent waiting for the worker
        (0 when all were ready). The policy's exceptions propagate."""
        if not self.enabled:
            return 0.0
        t0 = time.perf_counter()
        waited = False
        loop = asyncio.get_running_loop()
        for prompt in prompts:
            if not self._ready(prompt):
                waited = True
                await loop.run_in_executor(self._pool, self._prepare, prompt)
                self.prepared += 1
        return (time.perf_counter() - t0) * 1e3 if waited else 0.0

    def stop(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
