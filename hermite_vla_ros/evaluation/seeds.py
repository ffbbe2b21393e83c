"""Held-out scene seeds of ``hermite-vla eval``.

Demonstrations (``hermite-vla demos``) use scene seeds from ``driver.mujoco.seed`` (0 in the
bundled configs) or ``--seed`` upward, up to 2 N for N episodes; evaluation defaults to
``EVAL_SEED_START`` upward, far from both (the bundled checkpoint's demos used 100..147).
"""
from __future__ import annotations

import re

__all__ = ["EVAL_SEED_START", "default_seeds", "parse_seeds"]

EVAL_SEED_START = 10000
_RANGE = re.compile(r"^(\d+)-(\d+)$")


def default_seeds(n: int) -> list[int]:
    """``EVAL_SEED_START .. EVAL_SEED_START + n - 1``."""
    return list(range(EVAL_SEED_START, EVAL_SEED_START + n))


def parse_seeds(text: str) -> list[int]:
    """``"10000-10019"``, ``"5,7,9"`` or a mix (``"1-3,8"``) -> seeds in the order given.

    Raises:
        ValueError: an item that is not ``<int>`` or ``<lo>-<hi>`` with lo <= hi, or a seed
            given twice (each is named).
    """
    out: list[int] = []
    for item in (p.strip() for p in text.split(",")):
        m = _RANGE.match(item)
        if m and int(m.group(1)) <= int(m.group(2)):
            out += list(range(int(m.group(1)), int(m.group(2)) + 1))
        elif item.isdigit():
            out.append(int(item))
        else:
            raise ValueError(f"--seeds item {item!r} is not a seed (e.g. 10000) or an inclusive "
                             "range lo-hi (e.g. 10000-10019)")
    dup = sorted({s for s in out if out.count(s) > 1})
    if dup:
        raise ValueError(f"--seeds lists seeds more than once: {dup}")
    return out
