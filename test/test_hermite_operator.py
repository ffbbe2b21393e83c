"""Properties of the Hermite operator (docs/method.md section 2), in the numpy and torch implementations."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from policy_server.hermite import dequantize, hermite_operator, knot_grid, quantize, spectrum
from policy_server.hermite import operator_torch as ht
from policy_server.hermite.basis import hermite_basis, hermite_basis_derivative

CASES = [(10, 2), (50, 2), (13, 3), (17, 4), (9, 2), (30, 1)]


def test_knots_round_half_to_even():
    # T=10, K=2: 4.5 rounds to 4 (half to even); T=12, K=2: 5.5 -> 6.
    assert knot_grid(10, 2).knots == (0, 4, 9)
    assert knot_grid(12, 2).knots == (0, 6, 11)
    assert knot_grid(10, 2).spans == (4, 5)
    g = knot_grid(10, 2)
    assert g.segment_of[-1] == 1 and g.local_u[-1] == 1.0
    assert g.segment_of[4] == 1 and g.local_u[4] == 0.0


@pytest.mark.parametrize("T,K", [(1, 1), (5, 0), (3, 3)])
def test_bad_grid_is_rejected(T, K):
    with pytest.raises(ValueError, match="T|K"):
        knot_grid(T, K)


def test_endpoint_cardinality():
    b0, b1 = hermite_basis(np.array(0.0)), hermite_basis(np.array(1.0))
    d0, d1 = hermite_basis_derivative(np.array(0.0)), hermite_basis_derivative(np.array(1.0))
    np.testing.assert_array_equal(b0, [1, 0, 0, 0])
    np.testing.assert_array_equal(b1, [0, 0, 1, 0])
    np.testing.assert_array_equal(d0, [0, 1, 0, 0])
    np.testing.assert_array_equal(d1, [0, 0, 0, 1])


@pytest.mark.parametrize("T,K", CASES)
def test_encoded_targets_exact_at_knots_and_c0(T, K):
    rng = np.random.default_rng(T * 100 + K)
    op = hermite_operator(T, K)
    a = rng.normal(size=(T, 5))
    theta = op.encode(a)
    decoded = op.decode(theta)
    for k in range(K):
        i0, i1 = op.grid.knots[k], op.grid.knots[k + 1]
        np.testing.assert_allclose(theta[4 * k], a[i0], atol=1e-12)
        np.testing.assert_allclose(theta[4 * k + 2], a[i1], atol=1e-12)
        np.testing.assert_allclose(decoded[i0], a[i0], atol=1e-12)
    np.testing.assert_allclose(decoded[-1], a[-1], atol=1e-12)
    for k in range(K - 1):  # C0: end of segment k equals start of segment k+1
        np.testing.assert_allclose(theta[4 * k + 2], theta[4 * (k + 1)], atol=1e-12)


@pytest.mark.parametrize("T,K", CASES)
def test_affine_sequence_reproduced(T, K):
    rng = np.random.default_rng(7)
    op = hermite_operator(T, K)
    t = np.arange(T)[:, None]
    a = rng.normal(size=(1, 4)) + rng.normal(size=(1, 4)) * t
    np.testing.assert_allclose(op.decode(op.encode(a)), a, atol=1e-10)


@pytest.mark.parametrize("T,K", [(10, 2), (50, 2), (31, 3)])
def test_interpolation_error_bound_for_c2_functions(T, K):
    rng = np.random.default_rng(11)
    op = hermite_operator(T, K)
    t = np.arange(T, dtype=float)
    for _ in range(20):
        w, phase, amp = rng.uniform(0.05, 0.6), rng.uniform(0, 6), rng.uniform(0.1, 3)
        a = (amp * np.sin(w * t + phase))[:, None]
        theta_gt = op.encode(a)
        err = np.max(np.abs(op.decode(theta_gt) - a))
        bound = 3 / 8 * max(op.grid.spans) ** 2 * amp * w**2
        assert err <= bound + 1e-12


@pytest.mark.parametrize("T,K", CASES)
def test_piecewise_constant_third_derivative(T, K):
    rng = np.random.default_rng(3)
    op = hermite_operator(T, K)
    theta = rng.normal(size=(4 * K, 2))
    for k in range(K):  # within a segment the cubic's 3rd difference (uniform steps) is constant
        i0, i1 = op.grid.knots[k], op.grid.knots[k + 1]
        seg = op.decode(theta)[i0 : i1 + (1 if k == K - 1 else 0)]
        if k < K - 1:  # the knot i1 belongs to the next segment: evaluate own cubic at u=1
            seg = np.vstack([seg, theta[4 * k + 2]])
        if len(seg) >= 4:
            d3 = np.diff(seg, n=3, axis=0)
            np.testing.assert_allclose(d3, np.broadcast_to(d3[0], d3.shape), atol=1e-9)
    # the whole decoded sequence: 3rd differences take at most K distinct values away from
    # the windows that straddle a knot
    full = op.decode(theta)[:, 0]
    d3 = np.diff(full, n=3)
    inside = [j for j in range(T - 3)
              if op.grid.segment_of[j] == op.grid.segment_of[min(j + 3, T - 1)]
              and not (j + 3 == T - 1 and op.grid.segment_of[j] != K - 1)]
    assert len({round(float(d3[j]), 8) for j in inside}) <= K


def test_full_rank_iff_four_samples_per_segment():
    for T, K in itertools.product(range(2, 26), range(1, 6)):
        if K > T - 1:
            continue
        g = knot_grid(T, K)
        rank = np.linalg.matrix_rank(hermite_operator(T, K).H)
        assert (rank == 4 * K) == g.identifiable == all(n >= 4 for n in g.segment_samples), (T, K)
        if 4 * K > T:
            assert not g.identifiable


def test_spectrum_reports_rank_deficiency():
    s = spectrum(7, 2)
    assert s.segment_samples == (3, 4) and not s.identifiable
    assert s.sigma_min == 0.0 and s.cond == float("inf")
    good = spectrum(10, 2)
    sv = np.linalg.svd(hermite_operator(10, 2).H, compute_uv=False)
    assert good.identifiable and good.sigma_min == pytest.approx(sv[-1])
    assert good.cond == pytest.approx(sv[0] / sv[-1])
    tsv = ht.svdvals(10, 2).numpy()
    np.testing.assert_allclose(tsv, sv, atol=1e-10)


@pytest.mark.parametrize("T,K", CASES)
def test_supervision_identity(T, K):
    rng = np.random.default_rng(5)
    op = hermite_operator(T, K)
    a = rng.normal(size=(T, 3))
    theta = rng.normal(size=(4 * K, 3))
    theta_ls = op.lstsq(a)
    lhs = np.sum((op.H @ theta - a) ** 2)
    d = theta - theta_ls
    rhs = np.trace(d.T @ op.H.T @ op.H @ d) + np.sum((a - op.project(a)) ** 2)
    assert lhs == pytest.approx(rhs, rel=1e-10)


def test_lstsq_refuses_rank_deficient():
    with pytest.raises(ValueError, match="rank deficient"):
        hermite_operator(7, 2).lstsq(np.zeros((7, 1)))
    with pytest.raises(ValueError, match="rank deficient"):
        ht.lstsq(torch.zeros(7, 1, dtype=torch.float64), 2)


@pytest.mark.parametrize("T,K", CASES)
def test_velocity_rows_match_finite_differences(T, K):
    op = hermite_operator(T, K)
    rng = np.random.default_rng(9)
    theta = rng.normal(size=(4 * K, 2))
    # velocity at u=0 of segment k equals v_s / s_k
    vel = op.velocity(theta)
    for k in range(K):
        np.testing.assert_allclose(vel[op.grid.knots[k]], theta[4 * k + 1] / op.grid.spans[k])
    np.testing.assert_allclose(vel[-1], theta[4 * (K - 1) + 3] / op.grid.spans[-1])


@pytest.mark.parametrize("T,K", CASES)
def test_numpy_and_torch_agree_f64(T, K):
    rng = np.random.default_rng(T + K)
    op = hermite_operator(T, K)
    H, H_dot = ht.basis_matrices(T, K, "cpu", torch.float64)
    np.testing.assert_allclose(H.numpy(), op.H, atol=1e-10)
    np.testing.assert_allclose(H_dot.numpy(), op.H_dot, atol=1e-10)
    a = rng.normal(size=(3, T, 4))
    theta = rng.normal(size=(3, 4 * K, 4))
    at, tt = torch.from_numpy(a), torch.from_numpy(theta)
    np.testing.assert_allclose(ht.encode(at, K).numpy(), op.encode(a), atol=1e-10)
    np.testing.assert_allclose(ht.decode(tt, T, K).numpy(), op.decode(theta), atol=1e-10)
    np.testing.assert_allclose(ht.velocity(tt, T, K).numpy(), op.velocity(theta), atol=1e-10)
    if op.grid.identifiable:
        np.testing.assert_allclose(ht.lstsq(at, K).numpy(), op.lstsq(a), atol=1e-10)


def test_torch_matrices_are_cached():
    a = ht.basis_matrices(10, 2, "cpu", torch.float32)
    b = ht.basis_matrices(10, 2, "cpu", torch.float32)
    assert a[0] is b[0]


def test_quantize_roundtrip_within_half_bin_both_backends():
    rng = np.random.default_rng(1)
    lo, hi = rng.uniform(-2, -1, size=6), rng.uniform(1, 3, size=6)
    theta = rng.uniform(lo, hi, size=(200, 6))
    for bins in (2, 16, 256):
        q = quantize(theta, lo, hi, bins)
        assert q.min() >= 0 and q.max() <= bins - 1
        err = np.abs(dequantize(q, lo, hi, bins) - theta)
        assert np.all(err <= (hi - lo) / (2 * (bins - 1)) + 1e-12)
        qt = quantize(torch.from_numpy(theta), torch.from_numpy(lo), torch.from_numpy(hi), bins)
        np.testing.assert_array_equal(qt.numpy(), q)
        np.testing.assert_allclose(
            dequantize(qt, torch.from_numpy(lo), torch.from_numpy(hi), bins).numpy(),
            dequantize(q, lo, hi, bins), atol=1e-12)
    # out of range values clip to the end bins
    assert quantize(np.array([hi + 5]), lo[None], hi[None], 256).max() == 255
    with pytest.raises(ValueError, match="bins"):
        quantize(theta, lo, hi, 1)
