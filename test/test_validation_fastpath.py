"""The chunk validator's fast path (``validate.surely_valid``) never accepts a chunk that the
exact checks refuse, and does accept ordinary chunks (so submission stays cheap)."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.validate import check_chunk, exact_value_checks, surely_valid
from property_examples import examples
from vla_contracts.chunk_spec import ChunkSpec

SPEC = ChunkSpec(T=10, W=5, K=2, rate_hz=30.0)
CFG = ExecutorConfig(blend="ruckig")


def _near_bounds(rng: np.random.Generator, scale: float) -> np.ndarray:
    """A chunk whose steps sit around the bounds (``scale`` ~ 1: at them)."""
    c = np.zeros((SPEC.T, 7))
    d = rng.normal(size=(SPEC.T, 3))
    c[:, 0:3] = d / np.linalg.norm(d, axis=-1, keepdims=True) * CFG.max_step_translation_m \
        * scale * rng.uniform(0.98, 1.02, (SPEC.T, 1))
    c[:, 3:6] = rng.uniform(-1, 1, (SPEC.T, 3)) * CFG.max_step_rotation_rad * scale
    c[:, 6] = rng.uniform(-0.01, 1.01, SPEC.T) if scale > 1 else rng.uniform(0, 1, SPEC.T)
    return c


@settings(max_examples=examples(300), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(0.5, 1.3))
def test_fast_path_accepts_only_what_the_exact_checks_accept(seed, scale):
    c = _near_bounds(np.random.default_rng(seed), scale)
    if surely_valid(c, c.reshape(SPEC.T, 1, 7), CFG):
        assert exact_value_checks(c, c.reshape(SPEC.T, 1, 7), SPEC, CFG) == ("", "")
    assert (check_chunk(c, SPEC, CFG) == ("", "")) == (
        exact_value_checks(c, c.reshape(SPEC.T, 1, 7), SPEC, CFG) == ("", ""))


def test_fast_path_decides_ordinary_chunks_and_defers_the_edge():
    rng = np.random.default_rng(0)
    ordinary = [_near_bounds(rng, 0.5) for _ in range(50)]
    assert all(surely_valid(c, c.reshape(SPEC.T, 1, 7), CFG) for c in ordinary)
    edge = np.zeros((SPEC.T, 7))
    edge[3, 0] = CFG.max_step_translation_m  # exactly at the bound: valid, but not "surely"
    assert not surely_valid(edge, edge.reshape(SPEC.T, 1, 7), CFG)
    assert check_chunk(edge, SPEC, CFG) == ("", "")
    rot = np.zeros((SPEC.T, 7))
    rot[2, 3:6] = 0.9 * CFG.max_step_rotation_rad  # every axis inside, the geodesic angle not
    assert not surely_valid(rot, rot.reshape(SPEC.T, 1, 7), CFG)
    assert check_chunk(rot, SPEC, CFG)[0] == "delta_too_large"
    for bad in (np.nan, np.inf):
        c = np.zeros((SPEC.T, 7))
        c[1, 2] = bad
        assert not surely_valid(c, c.reshape(SPEC.T, 1, 7), CFG)
        assert check_chunk(c, SPEC, CFG)[0] == "non_finite"
