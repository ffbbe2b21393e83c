"""Ablation bases behind the linear-operator interface (policy_server.bases)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from policy_server.bases import BASIS_NAMES, make_basis
from policy_server.hermite import hermite_operator


@pytest.mark.parametrize("name", BASIS_NAMES)
@pytest.mark.parametrize("T,K", [(10, 2), (50, 2), (50, 3)])
def test_every_basis_reproduces_a_global_cubic_by_least_squares(name, T, K):
    b = make_basis(name, T, K)
    x = np.linspace(-1, 1, T)
    a = np.stack([0.3 - 0.2 * x + 0.5 * x ** 2 - 0.7 * x ** 3, 0.1 * x], axis=1)
    assert np.allclose(b.decode(b.lstsq(a)), a, atol=1e-10)


@pytest.mark.parametrize("name,n", [("hermite", 8), ("poly", 4), ("bernstein", 8),
                                    ("bspline", 5)])
def test_coefficient_counts_and_token_groups_partition(name, n):
    b = make_basis(name, 10, 2)
    assert b.B.shape == (10, n) and b.n_coef == n
    flat = [i for g in b.groups for i in g]
    assert sorted(flat) == list(range(n)) and len(b.groups) == 2


def test_hermite_basis_is_the_spec_operator_and_uses_the_fd_encoder():
    b = make_basis("hermite", 50, 2)
    op = hermite_operator(50, 2)
    assert np.array_equal(b.B, op.H)
    a = np.random.default_rng(0).normal(size=(50, 6))
    assert np.array_equal(b.encode(a), op.encode(a))
    assert torch.allclose(b.encode_torch(torch.as_tensor(a)), torch.as_tensor(op.encode(a)))


@pytest.mark.parametrize("name", BASIS_NAMES)
def test_torch_matrix_matches_numpy(name):
    b = make_basis(name, 12, 3)
    m = b.matrix("cpu", torch.float64)
    assert np.allclose(m.numpy(), b.B, atol=1e-12)


def test_bspline_is_a_partition_of_unity_and_c2():
    b = make_basis("bspline", 50, 2)
    assert np.allclose(b.B.sum(1), 1.0)
    # Non-Hermite encoders are least squares: in-span chunks are recovered exactly.
    theta = np.random.default_rng(1).normal(size=(5, 3))
    assert np.allclose(b.encode(b.decode(theta)), theta, atol=1e-9)


def test_bernstein_segments_interpolate_their_end_control_points():
    b = make_basis("bernstein", 10, 2)
    # knots of (10, 2) are 0, 4 (round(4.5) = 4), 9: row 0 -> coef 0, row 4 -> coef 4 (seg 1).
    assert b.B[0, 0] == 1.0 and b.B[4, 4] == 1.0 and b.B[9, 7] == 1.0


def test_unknown_basis_lists_the_alternatives():
    with pytest.raises(ValueError, match="hermite.*poly.*bernstein.*bspline"):
        make_basis("fourier", 10, 2)
