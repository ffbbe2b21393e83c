"""Instruction encoding: a hashed word tokenizer and a learned embedding (no pretrained model).

A pretrained sentence encoder is not used because none installs offline here without pulling
in a second torch build; see the README's models section. Words are lower-cased alphanumeric
runs hashed (CRC32, stable across processes) into ``vocab_size - 1`` buckets; id 0 is padding.
"""
from __future__ import annotations

import re
import zlib

import torch
from torch import nn

_WORD = re.compile(r"[a-z0-9]+")


def tokenize(prompt: str, vocab_size: int, max_tokens: int) -> list[int]:
    """Map an instruction to ``max_tokens`` ids in ``[0, vocab_size)`` (0-padded).

    Raises:
        TypeError: ``prompt`` is not a str.
    """
    if not isinstance(prompt, str):
        raise TypeError(f"prompt must be a str, got {type(prompt).__name__}")
    words = _WORD.findall(prompt.lower())[:max_tokens]
    ids = [1 + zlib.crc32(w.encode()) % (vocab_size - 1) for w in words]
    return ids + [0] * (max_tokens - len(ids))


class TextEncoder(nn.Module):
    """Mean of learned word embeddings (padding excluded) -> one ``d_model`` context token."""

    def __init__(self, vocab_size: int, d_model: int) -> None:
        super().__init__()
        self.embed = nn.Embedding(vocab_size, d_model, padding_idx=0)
        self.proj = nn.Linear(d_model, d_model)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """tokens (B, L) long -> (B, 1, d_model)."""
        mask = (tokens > 0).to(self.embed.weight.dtype).unsqueeze(-1)
        summed = (self.embed(tokens) * mask).sum(1)
        mean = summed / mask.sum(1).clamp(min=1.0)
        return self.proj(mean).unsqueeze(1)
