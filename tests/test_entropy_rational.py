"""The fast epistemic bound on general scales (no shared eigenvalues): each pair's sums are
compressed to a few poles once per model; checked against the per-query naive path, the
uncompressed sums and the exact sums at extreme arguments."""

from __future__ import annotations

import math

import pytest
import torch

from torchpromp import entropy as E
from torchpromp.distributions import StudentTMixture
from torchpromp.entropy import _pairs

F64 = torch.float64


def general_mixture(kind: str, K: int = 4, d: int = 120, seed: int = 0) -> StudentTMixture:
    g = torch.Generator().manual_seed(seed)
    if kind == "spd":  # random SPD scales
        a = torch.randn(K, d, d, generator=g, dtype=F64) / math.sqrt(d)
        scale = a @ a.mT + 0.1 * torch.eye(d, dtype=F64)
    else:  # different low-rank-plus-ridge matrices per component (rank 40)
        a = torch.randn(K, d, 40, generator=g, dtype=F64) / math.sqrt(40)
        scale = a @ a.mT + 0.01 * torch.eye(d, dtype=F64)
    w = torch.rand(K, generator=g, dtype=F64) + 0.5
    return StudentTMixture(
        w / w.sum(),
        4.0 + 6 * torch.rand(K, generator=g, dtype=F64),
        torch.randn(K, d, generator=g, dtype=F64),
        torch.linalg.cholesky(scale),
    )


def uncompressed(mix, idx, alpha):
    bound = E.EpistemicLowerBound(mix, idx, alpha, compress=False)
    assert not bound.pairs.compressed
    return bound


@pytest.mark.parametrize("kind, alpha", [("spd", 0.5), ("lowrank", 0.5), ("spd", 0.3)])
def test_compressed_bound_matches_naive_path_with_gradients(kind, alpha):
    mix = general_mixture(kind)
    idx = [7, 100]
    bound = E.EpistemicLowerBound(mix, idx, alpha, compress=True)
    if kind == "spd":
        assert bound.pairs.compressed and bound.pairs.n_values <= 48
    else:  # ridge directions shared by a pair merge (2 × 40 + 2 + 1 values); poles or merged
        assert bound.pairs.quadratic and bound.pairs.n_values <= 84
    g = torch.Generator().manual_seed(1)
    x = torch.cat(
        [mix.loc[:2, idx], mix.loc[:, idx].mean(0) + 2 * torch.randn(6, 2, generator=g, dtype=F64)]
    )
    x = x.requires_grad_()  # two queries at component input means: extreme scale ratios
    fast, naive = bound(x), E.naive_epistemic_lower_bound(mix, idx, x, alpha)
    torch.testing.assert_close(fast, naive, rtol=1e-12, atol=0)
    torch.testing.assert_close(
        torch.autograd.grad(fast.sum(), x)[0],
        torch.autograd.grad(naive.sum(), x)[0],
        rtol=1e-8,
        atol=1e-10,
    )


@pytest.mark.parametrize("kind", ["spd", "lowrank"])
def test_compressed_bound_matches_uncompressed_sums_over_many_queries(kind):
    mix = general_mixture(kind, K=5, d=150, seed=3)
    idx = [149, 0]
    bound = E.EpistemicLowerBound(mix, idx, compress=True)
    assert bound.pairs.compressed == (kind == "spd")
    exact = uncompressed(mix, idx, 0.5)
    g = torch.Generator().manual_seed(4)
    lo, hi = mix.loc[:, idx].amin(0) - 4, mix.loc[:, idx].amax(0) + 4
    x = lo + (hi - lo) * torch.rand(3000, 2, generator=g, dtype=F64)
    x = torch.cat([x, mix.loc[:, idx], 1e4 * torch.randn(5, 2, generator=g, dtype=F64)])
    torch.testing.assert_close(bound(x), exact(x), rtol=1e-12, atol=0)


def test_pole_fit_holds_far_outside_its_grid():
    g = torch.Generator().manual_seed(5)
    lam = torch.exp(3 * torch.rand(2, 90, generator=g, dtype=F64) - 1.5).sort(-1).values
    q = torch.randn(2, 3, 90, generator=g, dtype=F64)
    mu, rho, rho_log, error = _pairs.RationalFit(lam, q).fit(32)
    assert error <= _pairs.RATIONAL_RTOL
    t = torch.tensor([1e-30, 1e-12, 3e-5, 0.7, 2.0, 5e3, 1e11, 1e30], dtype=F64)
    for p in range(2):
        terms = 1 / (1 + t[:, None] * lam[p])
        approx = 1 / (1 + t[:, None] * mu[p])
        scale = terms @ q[p].abs().T
        assert float(((approx @ rho[p].T - terms @ q[p].T).abs() / scale).max()) < 1e-12
        log_exact = torch.log1p(t[:, None] * lam[p]).sum(-1)
        log_approx = torch.log1p(t[:, None] * mu[p]) @ rho_log[p]
        assert float(((log_approx - log_exact).abs() / log_exact).max()) < 1e-12


def test_compression_falls_back_to_exact_sums_when_tolerance_unmet(monkeypatch):
    mix = general_mixture("spd", K=3, d=100, seed=6)
    monkeypatch.setattr(_pairs, "RATIONAL_RTOL", 1e-30)
    bound = E.EpistemicLowerBound(mix, [3, 50], compress=True)
    assert not bound.pairs.compressed and bound.pairs.quadratic
    x = mix.loc[:, [3, 50]] + 0.5
    torch.testing.assert_close(
        bound(x), E.naive_epistemic_lower_bound(mix, [3, 50], x), rtol=1e-12, atol=0
    )


def test_many_inputs_take_the_quadratic_path_when_values_merge():
    # > 4 inputs: quadratic features pay off when few distinct eigenvalues remain (BGMM-like)
    g = torch.Generator().manual_seed(7)
    K, d = 3, 60
    z = torch.randn(K, 3, d, generator=g, dtype=F64)
    scale = (0.5 + torch.rand(K, 1, 1, generator=g, dtype=F64)) * (
        0.05 * torch.eye(d, dtype=F64) + z.mT @ z
    )
    mix = StudentTMixture(
        torch.full((K,), 1 / K, dtype=F64),
        torch.full((K,), 6.0, dtype=F64),
        torch.randn(K, d, generator=g, dtype=F64),
        torch.linalg.cholesky(scale),
    )
    idx = [0, 5, 9, 13, 40, 59]
    bound = E.EpistemicLowerBound(mix, idx)
    assert bound.pairs.quadratic and bound.pairs.n_values < 10
    x = (mix.loc[:, idx].mean(0) + torch.randn(5, 6, generator=g, dtype=F64)).requires_grad_()
    fast, naive = bound(x), E.naive_epistemic_lower_bound(mix, idx, x)
    torch.testing.assert_close(fast, naive, rtol=1e-12, atol=1e-10)
    torch.testing.assert_close(
        torch.autograd.grad(fast.sum(), x)[0],
        torch.autograd.grad(naive.sum(), x)[0],
        rtol=1e-8,
        atol=1e-10,
    )


def test_block_size_is_chosen_from_the_problem_size():
    small = E.EpistemicLowerBound(general_mixture("spd", K=3, d=10), [0, 1])
    large = uncompressed(general_mixture("spd", K=6, d=150, seed=2), [0, 1], 0.5)
    assert small.block_size > large.block_size >= 64
    assert (
        E.EpistemicLowerBound(general_mixture("spd", K=3, d=10), [0, 1], block_size=7).block_size
        == 7
    )


def test_automatic_compression_waits_for_the_break_even_query_count(monkeypatch):
    mix = general_mixture("spd", K=3, d=100, seed=8)
    monkeypatch.setattr(E.epistemic, "COMPRESS_AFTER", 50)
    bound, exact = E.EpistemicLowerBound(mix, [3, 50]), uncompressed(mix, [3, 50], 0.5)
    assert bound.pairs.compressible
    g = torch.Generator().manual_seed(9)
    x = mix.loc[:, [3, 50]].mean(0) + torch.randn(60, 2, generator=g, dtype=F64)
    few = bound(x[:30])
    assert not bound.pairs.compressed and bound.n_queries == 30
    torch.testing.assert_close(few, exact(x[:30]), rtol=0, atol=0)
    rest = bound(x[30:])  # 30 + 30 >= 50: compressed before this call
    assert bound.pairs.compressed and bound.n_queries == 60
    torch.testing.assert_close(rest, exact(x[30:]), rtol=1e-12, atol=0)
    plane = bound.on_affine_inputs(x[0], torch.eye(2, dtype=F64))  # counts its own queries
    assert not plane.pairs.compressed and plane.n_queries == 0


def test_compress_flag_is_validated():
    with pytest.raises(ValueError, match="compress"):
        E.EpistemicLowerBound(general_mixture("spd", K=2, d=10), [0, 1], compress="yes")
