"""How many examples a property test draws: its full count, or at most
:data:`QUICK_EXAMPLES` under the quick tier's hypothesis profile (``quick``, which
``scripts/test.sh --quick`` selects with ``--hypothesis-profile quick``; registered in
conftest.py). Tests that size their own ``max_examples`` pass it through :func:`examples`, since
an explicit count in ``@settings`` overrides any profile."""
from __future__ import annotations

from hypothesis import settings

QUICK_PROFILE = "quick"
QUICK_EXAMPLES = 10
"""Examples per property in the quick tier (the edit-test loop; CI runs the full counts)."""


def examples(full: int) -> int:
    """``full`` in the full suite; ``min(full, QUICK_EXAMPLES)`` under the quick profile."""
    if settings.get_current_profile_name() == QUICK_PROFILE:
        return min(full, QUICK_EXAMPLES)
    return full
