"""Property-based tests (hypothesis) for the entropy bounds and the fast epistemic path."""

import math

import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from torchpromp import entropy
from torchpromp.distributions import GaussianMixture, StudentTMixture
from torchpromp.entropy._gaussian import chernoff

DT = torch.float64
SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _spd(gen, *shape, d):
    A = torch.randn(*shape, d, d, generator=gen, dtype=DT)
    return A @ A.transpose(-1, -2) / d + 0.2 * torch.eye(d, dtype=DT)


@st.composite
def gaussian_mixtures(draw):
    d, K = draw(st.integers(1, 6)), draw(st.integers(1, 5))
    batch = tuple(draw(st.lists(st.integers(1, 3), max_size=2)))
    gen = torch.Generator().manual_seed(draw(st.integers(0, 2**31 - 1)))
    spread = draw(st.floats(0.0, 4.0))
    return GaussianMixture(
        torch.softmax(torch.randn(*batch, K, generator=gen, dtype=DT), -1),
        spread * torch.randn(*batch, K, d, generator=gen, dtype=DT),
        _spd(gen, *batch, K, d=d),
    )


def _component_entropies(gmm):
    d = gmm.event_shape[0]
    return (
        0.5 * d * (math.log(2 * math.pi) + 1)
        + torch.linalg.slogdet(gmm.covariance_matrix).logabsdet / 2
    )


@SETTINGS
@given(gaussian_mixtures(), st.floats(0.05, 0.95))
def test_bound_ordering(gmm, alpha):
    lower, upper = entropy.lower_bound(gmm, alpha=alpha), entropy.upper_bound(gmm)
    conditional = (gmm.weights * _component_entropies(gmm)).sum(-1)  # Σ w_i H_i ≤ H
    weight_entropy = -(gmm.weights * gmm.log_weights).sum(-1)
    tol = 1e-9
    assert (conditional <= lower + tol).all()
    assert (lower <= upper + tol).all()
    assert (upper <= conditional + weight_entropy + tol).all()  # H ≤ Σ w_i H_i + H(w)


@SETTINGS
@given(gaussian_mixtures())
def test_bhattacharyya_is_symmetric_and_zero_on_the_diagonal(gmm):
    c = chernoff(gmm.loc, gmm.scale_tril, 0.5)
    torch.testing.assert_close(c, c.transpose(-1, -2), atol=1e-10, rtol=1e-10)
    torch.testing.assert_close(
        c.diagonal(dim1=-2, dim2=-1), torch.zeros_like(c[..., 0]), atol=1e-10, rtol=0
    )
    assert (c >= -1e-10).all()


@SETTINGS
@given(gaussian_mixtures(), st.randoms(use_true_random=False))
def test_bounds_invariant_to_component_order(gmm, rnd):
    perm = list(range(gmm.n_components))
    rnd.shuffle(perm)
    shuffled = GaussianMixture(
        gmm.weights[..., perm], gmm.loc[..., perm, :], scale_tril=gmm.scale_tril[..., perm, :, :]
    )
    torch.testing.assert_close(
        entropy.lower_bound(shuffled), entropy.lower_bound(gmm), atol=1e-10, rtol=1e-10
    )
    torch.testing.assert_close(
        entropy.upper_bound(shuffled), entropy.upper_bound(gmm), atol=1e-10, rtol=1e-10
    )


@st.composite
def conditioning_cases(draw):
    d = draw(st.integers(2, 7))
    K = draw(st.integers(1, 4))
    perm = draw(st.permutations(range(d)))
    n_in = draw(st.integers(1, d - 1))
    gen = torch.Generator().manual_seed(draw(st.integers(0, 2**31 - 1)))
    mix = StudentTMixture(
        torch.softmax(torch.randn(K, generator=gen, dtype=DT), -1),
        3.0 + 20 * torch.rand(K, generator=gen, dtype=DT),
        torch.randn(K, d, generator=gen, dtype=DT),
        torch.linalg.cholesky(_spd(gen, K, d=d)),
    )
    x = 2 * torch.randn(4, n_in, generator=gen, dtype=DT)
    return mix, list(perm[:n_in]), x


@SETTINGS
@given(conditioning_cases())
def test_fast_epistemic_path_equals_naive_path(case):
    mix, idx, x = case
    fast = entropy.epistemic_lower_bound(mix, idx, x)
    naive = entropy.lower_bound(mix.condition(idx, x, part="epistemic").moment_match())
    torch.testing.assert_close(fast, naive, atol=1e-8, rtol=1e-8)
