"""The certified pair screen of the fast epistemic bound: its lower bounds against the exact
pairwise Chernoff terms of the per-query conditional (``_gaussian.chernoff`` on
``mix.condition(...).moment_match()``), and the screened bound against the naive per-query path,
on models where the screen drops every pair, some pairs or none."""

from __future__ import annotations

import math

import pytest
import torch

from torchpromp import entropy as E
from torchpromp._threads import one_thread
from torchpromp.distributions import StudentTMixture
from torchpromp.entropy._gaussian import chernoff

F64 = torch.float64


def mixture(K: int, d: int, spread: float, seed: int, batch=()) -> StudentTMixture:
    """Random SPD scales ``A Aᵀ / d + 0.1 I``, means ``spread · N(0, I)``, df in [4, 10]."""
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(*batch, K, d, d, generator=g, dtype=F64) / math.sqrt(d)
    w = torch.rand(*batch, K, generator=g, dtype=F64) + 0.5
    return StudentTMixture(
        w / w.sum(-1, keepdim=True),
        4.0 + 6.0 * torch.rand(*batch, K, generator=g, dtype=F64),
        spread * torch.randn(*batch, K, d, generator=g, dtype=F64),
        torch.linalg.cholesky(a @ a.mT + 0.1 * torch.eye(d, dtype=F64)),
    )


def queries(mix, idx, n: int, seed: int) -> torch.Tensor:
    """Uniform over the box of the input means ± 3 input std, plus the input means themselves."""
    g = torch.Generator().manual_seed(seed)
    centre = mix.loc[..., idx]
    std = mix.scale[..., idx, idx].sqrt()  # (..., K, d_i): the input variances
    lo = (centre - 3 * std).flatten(end_dim=-2).amin(0)
    hi = (centre + 3 * std).flatten(end_dim=-2).amax(0)
    x = lo + (hi - lo) * torch.rand(n, len(idx), generator=g, dtype=F64)
    return torch.cat([x, mix.loc[..., idx].flatten(end_dim=-2)])


def log_scale_factors(mix, idx, x, eps=E.epistemic.DEFAULT_EPS) -> torch.Tensor:
    """``log a_k(x) = log(max(δ_k, eps) / (ν_k + d_i − 2))`` by explicit inverses -> (K, N)."""
    s_ii = mix.scale[:, idx][:, :, idx]
    r = x.T.unsqueeze(0) - mix.loc[:, idx].unsqueeze(-1)  # (K, d_i, N)
    delta = (r * torch.linalg.solve(s_ii, r)).sum(-2)
    return (delta.clamp_min(eps) / (mix.df + len(idx) - 2).unsqueeze(-1)).log()


@pytest.mark.parametrize("spread, alpha", [(0.3, 0.5), (0.3, 0.3), (1.0, 0.5), (1.0, 0.7)])
def test_screen_lower_bounds_never_exceed_the_exact_chernoff_terms(spread, alpha):
    mix, idx = mixture(4, 30, spread, seed=int(10 * spread)), [3, 17]
    x = queries(mix, idx, 400, seed=1)
    bound = E.EpistemicLowerBound(mix, idx, alpha)
    conditional = mix.condition(idx, x, part="epistemic").moment_match()
    exact = chernoff(conditional.loc, conditional.scale_tril, alpha)  # (N, K, K): C_α(p_i, p_j)
    xc = (x - bound.centre).T
    bounds = bound._screen.lower_bounds(xc, log_scale_factors(mix, idx, x))
    assert len(bounds) == (1 if alpha == 0.5 else 2)
    i, j = bound.pair_i, bound.pair_j
    for beta, lb in bounds:
        for first, second in (
            ((i, j), (j, i)) if alpha == 0.5 else [((i, j), (j, i))[beta != alpha]]
        ):
            c = exact[:, first, second].T  # (P, N)
            assert (lb <= c).all(), float((lb - c).max())
            if spread == 1.0:  # separated components: the bound is informative, not just ≥ 0
                assert float((lb / c).median()) > 0.3


@pytest.mark.parametrize("alpha", [0.5, 0.3])
def test_screened_bound_matches_naive_path_where_no_pair_matters(alpha):
    # well separated components in 148 outputs: every pair term is far below rounding
    mix, idx = mixture(4, 150, 3.0, seed=3), [0, 75]
    g = torch.Generator().manual_seed(1)
    near = mix.loc[:, idx].unsqueeze(1) + torch.randn(4, 2, 2, generator=g, dtype=F64)
    x = torch.cat([near.reshape(-1, 2), mix.loc[:, idx]]).requires_grad_()
    bound = E.EpistemicLowerBound(mix, idx, alpha)
    with one_thread():  # the naive path's batched Choleskys stall on a busy machine otherwise
        fast, naive = bound(x), E.naive_epistemic_lower_bound(mix, idx, x[:3], alpha)
        assert bound._terms[0] == ()  # no pair was prepared (no generalised eigendecomposition)
        torch.testing.assert_close(
            fast.detach(),
            E.naive_epistemic_lower_bound(mix, idx, x.detach(), alpha),
            rtol=1e-12,
            atol=1e-12,
        )
        torch.testing.assert_close(
            torch.autograd.grad(fast[:3].sum(), x)[0][:3],
            torch.autograd.grad(naive.sum(), x)[0][:3],
            rtol=1e-8,
            atol=1e-10,
        )


@pytest.mark.parametrize("spread", [0.05, 0.4])
def test_screened_bound_matches_naive_path_where_pairs_matter(spread):
    mix, idx = mixture(4, 40, spread, seed=4, batch=(2,)), [5, 6]
    x = queries(mix, idx, 200, seed=3)
    bound = E.EpistemicLowerBound(mix, idx)
    torch.testing.assert_close(
        bound(x.unsqueeze(-2)),
        E.naive_epistemic_lower_bound(mix, idx, x.unsqueeze(-2)),
        rtol=1e-12,
        atol=1e-12,
    )
    assert len(bound._terms[0]) > 0  # overlapping components keep exact pair terms


def test_screened_affine_restriction_matches_naive_path():
    mix, idx = mixture(3, 60, 1.0, seed=5), [1, 2, 30, 31]
    g = torch.Generator().manual_seed(6)
    offset = mix.loc[:, idx].mean(0)
    directions = torch.randn(4, 2, generator=g, dtype=F64)
    plane = E.EpistemicLowerBound(mix, idx).on_affine_inputs(offset, directions)
    z = 2.0 * torch.randn(50, 2, generator=g, dtype=F64)
    torch.testing.assert_close(
        plane(z),
        E.naive_epistemic_lower_bound(mix, idx, offset + z @ directions.T),
        rtol=1e-12,
        atol=1e-12,
    )


def test_zero_weight_component_drops_out_of_the_screened_bound():
    mix, idx = mixture(3, 150, 3.0, seed=7), [0, 75]
    zero = StudentTMixture(
        torch.tensor([0.4, 0.6, 0.0], dtype=F64), mix.df, mix.loc, mix.scale_tril
    )
    two = StudentTMixture(
        torch.tensor([0.4, 0.6], dtype=F64), mix.df[:2], mix.loc[:2], mix.scale_tril[:2]
    )
    x = queries(mix, idx, 30, seed=8)
    with one_thread():
        expected = E.naive_epistemic_lower_bound(two, idx, x)
    torch.testing.assert_close(
        E.EpistemicLowerBound(zero, idx)(x), expected, rtol=1e-12, atol=1e-12
    )
