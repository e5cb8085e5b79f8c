"""Property-based tests (hypothesis) for the mixtures: random dimensions, index sets, batch shapes."""

import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from torchpromp.distributions import StudentTMixture

DT = torch.float64
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def mixture_and_split(draw):
    d = draw(st.integers(2, 7))
    K = draw(st.integers(1, 4))
    batch = tuple(draw(st.lists(st.integers(1, 3), max_size=2)))
    seed = draw(st.integers(0, 2**31 - 1))
    perm = draw(st.permutations(range(d)))
    n_in = draw(st.integers(1, d - 1))
    gen = torch.Generator().manual_seed(seed)
    A = torch.randn(*batch, K, d, d, generator=gen, dtype=DT)
    scale = A @ A.transpose(-1, -2) / d + 0.3 * torch.eye(d, dtype=DT)
    mix = StudentTMixture(
        torch.softmax(torch.randn(*batch, K, generator=gen, dtype=DT), -1),
        2.5 + 20 * torch.rand(*batch, K, generator=gen, dtype=DT),
        torch.randn(*batch, K, d, generator=gen, dtype=DT),
        torch.linalg.cholesky(scale),
    )
    x = 1.5 * torch.randn(3, *batch, d, generator=gen, dtype=DT)
    return mix, list(perm[:n_in]), sorted(perm[n_in:]), x


@SETTINGS
@given(mixture_and_split())
def test_density_ratio_identity(case):
    mix, idx, out, x = case
    cond = mix.condition(idx, x[..., idx])
    ratio = mix.log_prob(x) - mix.marginal(idx).log_prob(x[..., idx])
    torch.testing.assert_close(cond.log_prob(x[..., out]), ratio, atol=1e-8, rtol=1e-8)


@SETTINGS
@given(mixture_and_split())
def test_split_sums_to_full_and_weights_normalised(case):
    mix, idx, _, x = case
    full = mix.condition(idx, x[..., idx])
    al = mix.condition(idx, x[..., idx], part="aleatoric")
    ep = mix.condition(idx, x[..., idx], part="epistemic")
    torch.testing.assert_close(al.scale + ep.scale, full.scale, atol=1e-10, rtol=1e-8)
    torch.testing.assert_close(full.weights.sum(-1), torch.ones(full.batch_shape, dtype=DT))
    assert full.batch_shape == torch.broadcast_shapes(x.shape[:-1], mix.batch_shape)


@SETTINGS
@given(mixture_and_split())
def test_marginal_of_marginal_is_marginal(case):
    mix, idx, _, x = case
    sub = idx[:1]
    torch.testing.assert_close(
        mix.marginal(idx).marginal([0]).log_prob(x[..., sub]),
        mix.marginal(sub).log_prob(x[..., sub]),
        atol=1e-10,
        rtol=1e-10,
    )
