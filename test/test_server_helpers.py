"""Shared pieces of the server tests: a tiny torch policy (real computation, not a canned
answer) implementing :class:`policy_server.policy.Policy` with ``infer_batch``.

No tests live here; the module is imported by ``test_server_protocol.py`` and
``test_server_client.py``.
"""
from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import torch

from policy_server.policy import Policy


class TinyTorchPolicy:
    """A seeded two-layer MLP from (per-camera channel means, state, prompt length) to a
    T x D chunk. Deterministic: the same observation always gives the same chunk.

    Args:
        T, D: chunk size.
        cameras: camera names; images are ``hw + (3,)`` uint8.
        hw: image height and width, pixels.
        delay_s: extra sleep per forward pass (to make concurrency observable), seconds.
        seed: parameter init seed.
    """

    def __init__(self, T: int = 10, D: int = 7, cameras: tuple[str, ...] = ("scene", "wrist"),
                 hw: tuple[int, int] = (16, 16), delay_s: float = 0.0, seed: int = 0) -> None:
        self.T, self.D, self.cameras, self.hw, self.delay_s = T, D, cameras, hw, delay_s
        gen = torch.Generator().manual_seed(seed)
        n_in = 3 * len(cameras) + 8 + 1
        self.w1 = torch.randn(n_in, 32, generator=gen) * 0.5
        self.w2 = torch.randn(32, T * D, generator=gen) * 0.1
        self.batch_sizes: list[int] = []
        self.threads: set[str] = set()
        self._lock = threading.Lock()

    @property
    def metadata(self) -> dict[str, Any]:
        h, w = self.hw
        return {"variant": "tiny",
                "action_spec": {"T": self.T, "D": self.D, "dt": 0.1, "variant": "tiny",
                                "channels": [f"c{i}" for i in range(self.D)]},
                "observation_spec": {
                    "images": {c: {"shape": [h, w, 3], "dtype": "uint8"} for c in self.cameras},
                    "state": {"shape": [8], "dtype": "float32"},
                    "prompt": {"shape": [], "dtype": "str"}}}

    def _features(self, obs: dict[str, Any]) -> torch.Tensor:
        means = [torch.from_numpy(np.asarray(obs["images"][c]).reshape(-1, 3).mean(0) / 255.0)
                 for c in self.cameras]
        return torch.cat(means + [torch.from_numpy(np.array(obs["state"])).double(),
                                  torch.tensor([len(obs["prompt"]) / 100.0])]).float()

    def infer_batch(self, observations: list[dict[str, Any]]) -> list[dict[str, Any]]:
        t0 = time.perf_counter()
        with self._lock:
            self.batch_sizes.append(len(observations))
            self.threads.add(threading.current_thread().name)
        if self.delay_s:
            time.sleep(self.delay_s)
        with torch.inference_mode():
            x = torch.stack([self._features(o) for o in observations])
            out = torch.tanh(x @ self.w1) @ self.w2
        acts = out.reshape(len(observations), self.T, self.D).numpy().astype(np.float32)
        ms = (time.perf_counter() - t0) * 1e3
        return [{"actions": acts[i], "policy_timing": {"infer_ms": ms}}
                for i in range(len(observations))]

    def infer(self, observation: dict[str, Any]) -> dict[str, Any]:
        return self.infer_batch([observation])[0]

    def reset(self) -> None:
        pass


assert isinstance(TinyTorchPolicy(), Policy)


def make_obs(policy: TinyTorchPolicy, seed: int, prompt: str = "stack the cubes") -> dict:
    rng = np.random.default_rng(seed)
    h, w = policy.hw
    return {"images": {c: rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
                       for c in policy.cameras},
            "state": rng.uniform(-1, 1, 8).astype(np.float32), "prompt": prompt}


def wait_until(pred, timeout: float = 10.0, poll_s: float = 0.01) -> None:
    """Poll ``pred`` every ``poll_s`` s until it is truthy; fail the test after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(poll_s)
