"""Exact at the extremes: conditioning, densities and the entropy bounds at inputs so large that
their squares overflow float64, against mpmath references and exact scaling properties."""

import math

import mpmath as mp
import pytest
import torch

from torchpromp import entropy as E
from torchpromp.distributions import GaussianMixture, StudentTMixture

F64 = torch.float64
HUGE = [1e30, 1e154, 1e155, 1e200, 1e300, 1.7e308, -1.7e308]


def make_mix(d=4, K=3, seed=0):
    gen = torch.Generator().manual_seed(seed)
    A = torch.randn(K, d, d, generator=gen, dtype=F64)
    tril = torch.linalg.cholesky(A @ A.mT + torch.eye(d, dtype=F64))
    loc = torch.randn(K, d, generator=gen, dtype=F64)
    return StudentTMixture(
        torch.tensor([0.3, 0.3, 0.4], dtype=F64),
        torch.tensor([5.0, 6.0, 7.0], dtype=F64),
        loc,
        tril,
    )


def mp_dominant_epistemic_entropy(mix, idx, x):
    """mpmath entropy of the moment-matched epistemic part of the heaviest-tailed component: at
    inputs this far out the other components' weights are below 1e-25 relative."""
    mp.mp.dps = 40
    k = int(mix.df.argmin())
    S = mp.matrix(mix.scale[k].tolist())
    m = [mp.mpf(v) for v in mix.loc[k].tolist()]
    d = len(m)
    out = [j for j in range(d) if j not in idx]
    Sii = mp.matrix([[S[a, b] for b in idx] for a in idx])
    Sio = mp.matrix([[S[a, b] for b in out] for a in idx])
    Soo = mp.matrix([[S[a, b] for b in out] for a in out])
    r = mp.matrix([mp.mpf(v) for v in x]) - mp.matrix([m[a] for a in idx])
    delta = (r.T * mp.inverse(Sii) * r)[0]
    C = Soo - Sio.T * mp.inverse(Sii) * Sio
    nu = mp.mpf(float(mix.df[k]))
    d_o = len(out)
    cov = C * (delta / (nu + len(idx) - 2))
    return mp.mpf(d_o) / 2 * mp.log(2 * mp.pi * mp.e) + mp.log(mp.det(cov)) / 2


@pytest.mark.parametrize("idx", [[0], [0, 2, 3]])
@pytest.mark.parametrize("q", HUGE)
def test_epistemic_bound_exact_and_finite_for_huge_queries(idx, q):
    mix = make_mix()
    direction = torch.tensor([1.0, -0.5, 0.25][: len(idx)], dtype=F64)
    x = (q * direction / direction.abs().max()).unsqueeze(0).requires_grad_(True)
    ref = mp_dominant_epistemic_entropy(mix, idx, x[0].tolist())
    fast = E.EpistemicLowerBound(mix, idx)(x)
    naive = E.naive_epistemic_lower_bound(mix, idx, x.detach())
    for value in (fast, naive):
        assert torch.isfinite(value).all()
        assert abs(float(value.detach()) - float(ref)) <= 1e-12 * abs(float(ref)), (value, ref)
    # H grows as d_o log|x| along a ray: x · ∇H = d_o (an exact property of the limit)
    (grad,) = torch.autograd.grad(fast.sum(), x)
    assert torch.isfinite(grad).all()
    assert abs(float((grad * x.detach()).sum()) - (4 - len(idx))) < 1e-9


def test_epistemic_bound_on_affine_inputs_at_huge_queries():
    mix = make_mix()
    bound = E.EpistemicLowerBound(mix, [0, 1])
    offset = torch.tensor([0.5, -1.0], dtype=F64)
    directions = torch.tensor([[1.0], [2.0]], dtype=F64)
    plane = bound.on_affine_inputs(offset, directions)
    z = torch.tensor([[1e10], [1e155], [1e300]], dtype=F64)
    lifted = offset + z @ directions.T
    assert torch.isfinite(plane(z)).all()
    torch.testing.assert_close(plane(z), bound(lifted), rtol=1e-12, atol=0)


@pytest.mark.parametrize("part", ["full", "aleatoric", "epistemic"])
def test_condition_finite_and_homogeneous_for_huge_inputs(part):
    mix = make_mix()
    x0 = torch.tensor([[0.7, -0.3]], dtype=F64)
    c1, c2 = (mix.condition([1, 2], c * x0, part=part) for c in (1e100, 1e250))
    for c in (c1, c2):
        for tensor in (c.loc, c.scale_tril, c.log_weights.exp(), c.df):
            assert not torch.isnan(tensor).any()
    # far out the conditional means are linear in x and the full / epistemic scales grow as |x|
    torch.testing.assert_close(c2.loc, c1.loc * 1e150, rtol=1e-12, atol=0)
    growth = 1.0 if part == "aleatoric" else 1e150
    torch.testing.assert_close(c2.scale_tril, c1.scale_tril * growth, rtol=1e-12, atol=0)
    torch.testing.assert_close(c2.weights.sum(-1), torch.ones(1, dtype=F64))


def test_gaussian_mixture_condition_at_huge_input_takes_the_nearest_component():
    gmm = make_mix().moment_match()
    cond = gmm.condition([0], torch.tensor([[1e200], [-1e200], [3.0]], dtype=F64))
    assert torch.isfinite(cond.loc).all() and torch.isfinite(cond.scale_tril).all()
    assert not torch.isnan(cond.weights).any()
    torch.testing.assert_close(cond.weights.sum(-1), torch.ones(3, dtype=F64))
    # the nearest component in Mahalanobis terms (the widest along dimension 0) takes all the weight
    widest = int(gmm.covariance_matrix[:, 0, 0].argmax())
    assert float(cond.weights[0, widest]) == float(cond.weights[1, widest]) == 1.0


@pytest.mark.parametrize("c", [1e200, 1e-200, 2.0**70])
def test_gaussian_bounds_scale_equivariant_beyond_float_covariances(c):
    gmm = make_mix().moment_match()
    scaled = GaussianMixture(gmm.weights, gmm.loc * c, scale_tril=gmm.scale_tril * c)
    shift = gmm.event_shape[0] * math.log(c)
    for bound in (E.lower_bound, E.upper_bound):
        torch.testing.assert_close(bound(scaled), bound(gmm) + shift, rtol=1e-13, atol=1e-12)


def test_gaussian_bounds_means_overflowing_apart_are_separated_components():
    loc = torch.tensor([[-1.5e308, 0.0], [1.5e308, 0.0]], dtype=F64)
    eye = torch.eye(2, dtype=F64).expand(2, 2, 2)
    gmm = GaussianMixture(torch.tensor([0.5, 0.5], dtype=F64), loc, eye)
    expected = 0.5 * 2 * (math.log(2 * math.pi) + 1) + math.log(2)  # Σ w H + H(w)
    torch.testing.assert_close(E.lower_bound(gmm), torch.tensor(expected, dtype=F64))
    torch.testing.assert_close(E.upper_bound(gmm), torch.tensor(expected, dtype=F64))
