"""Entropy bounds, Monte-Carlo estimate and the fast epistemic bound, against independent references:
Monte Carlo (bound ordering), closed forms (scipy), numerical integration, finite differences and a
per-query numpy / scipy conditioning pipeline."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats
from torch.distributions import Categorical, MixtureSameFamily, MultivariateNormal

from torchpromp.distributions import GaussianMixture, StudentTMixture
from torchpromp import entropy as E

F64 = torch.float64


def random_spd(n, d, gen, jitter=0.3):
    A = torch.randn(n, d, d, generator=gen, dtype=F64) / math.sqrt(d)
    return A @ A.mT + jitter * torch.eye(d, dtype=F64)


def random_gmm(K, d, gen, batch=(), spread=0.7):
    """Overlapping Gaussian mixture in any dimension: covariances a shared random SPD matrix times
    per-component factors in [0.6, 1.4] plus a small random part, means ~spread std apart."""
    n = int(np.prod(batch, dtype=int))
    base = random_spd(1, d, gen)[0]
    factor = 0.6 + 0.8 * torch.rand(*batch, K, 1, 1, generator=gen, dtype=F64)
    cov = factor * base + 0.1 * random_spd(n * K, d, gen, jitter=0.0).reshape(*batch, K, d, d)
    loc = (
        spread
        * torch.randn(*batch, K, d, generator=gen, dtype=F64)
        @ torch.linalg.cholesky(base).mT
    )
    w = torch.rand(*batch, K, generator=gen, dtype=F64) + 0.2
    return MixtureSameFamily(
        Categorical(probs=w / w.sum(-1, keepdim=True)), MultivariateNormal(loc, cov)
    )


def gaussian_entropy_scipy(cov):
    return stats.multivariate_normal(cov=cov).entropy()


# ----------------------------------------------------------------------------- bounds vs Monte Carlo


@pytest.mark.parametrize("d, K", [(1, 3), (2, 4), (5, 5), (20, 3), (50, 5)])
def test_lower_le_monte_carlo_le_upper(d, K):
    gen = torch.Generator().manual_seed(d * 10 + K)
    gmm = random_gmm(K, d, gen, batch=(3,), spread=1.0 / math.sqrt(d))
    mc, se = E.monte_carlo(gmm, 20000, torch.Generator().manual_seed(1), return_std_error=True)
    lower, upper = E.lower_bound(gmm), E.upper_bound(gmm)
    assert lower.shape == upper.shape == mc.shape == (3,)
    assert (lower <= mc + 4 * se).all(), (lower, mc, se)
    assert (mc <= upper + 4 * se).all(), (upper, mc, se)
    # the pairwise terms matter: both bounds beat the trivial ones by a margin
    log_w = gmm.mixture_distribution.logits
    h_comp = (log_w.exp() * gmm.component_distribution.entropy()).sum(-1)
    h_w = -(log_w.exp() * log_w).sum(-1)
    assert (upper < h_comp + h_w - 1e-3).all() and (lower > h_comp + 1e-3).all()


@pytest.mark.parametrize("alpha", [0.1, 0.3, 0.7, 0.95])
def test_lower_bound_any_alpha_below_monte_carlo(alpha):
    gmm = random_gmm(4, 3, torch.Generator().manual_seed(5), batch=(2,), spread=0.6)
    mc, se = E.monte_carlo(gmm, 20000, torch.Generator().manual_seed(2), return_std_error=True)
    assert (E.lower_bound(gmm, alpha) <= mc + 4 * se).all()


def test_bhattacharyya_is_tightest_for_shared_covariance():
    gen = torch.Generator().manual_seed(3)
    cov = random_spd(1, 3, gen)[0]
    gmm = MixtureSameFamily(
        Categorical(probs=torch.tensor([0.3, 0.3, 0.4], dtype=F64)),
        MultivariateNormal(torch.randn(3, 3, generator=gen, dtype=F64), cov.expand(3, 3, 3)),
    )
    half = E.lower_bound(gmm, 0.5)
    for alpha in (0.1, 0.3, 0.7, 0.9):
        assert E.lower_bound(gmm, alpha) < half


# ----------------------------------------------------------------------------- closed forms


def test_one_component_both_bounds_exact():
    gen = torch.Generator().manual_seed(0)
    for d in (1, 4, 30):
        cov = random_spd(2, d, gen).reshape(2, 1, d, d)
        gmm = MixtureSameFamily(
            Categorical(probs=torch.ones(2, 1, dtype=F64)),
            MultivariateNormal(torch.randn(2, 1, d, generator=gen, dtype=F64), cov),
        )
        exact = torch.tensor([gaussian_entropy_scipy(c[0].numpy()) for c in cov], dtype=F64)
        torch.testing.assert_close(E.lower_bound(gmm, 0.3), exact, rtol=0, atol=1e-10)
        torch.testing.assert_close(E.upper_bound(gmm), exact, rtol=0, atol=1e-10)


def test_identical_components_are_one_gaussian():
    gen = torch.Generator().manual_seed(1)
    cov = random_spd(1, 5, gen)[0]
    gmm = MixtureSameFamily(
        Categorical(probs=torch.tensor([0.1, 0.6, 0.3], dtype=F64)),
        MultivariateNormal(torch.ones(3, 5, dtype=F64), cov.expand(3, 5, 5)),
    )
    exact = gaussian_entropy_scipy(cov.numpy())
    assert E.lower_bound(gmm).item() == pytest.approx(exact, abs=1e-10)
    assert E.upper_bound(gmm).item() == pytest.approx(exact, abs=1e-10)


def test_separated_homoscedastic_components_add_weight_entropy():
    cov = torch.diag(torch.tensor([1.0, 2.0], dtype=F64))
    loc = torch.tensor([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]], dtype=F64)
    w = torch.tensor([0.2, 0.5, 0.3], dtype=F64)
    gmm = MixtureSameFamily(Categorical(probs=w), MultivariateNormal(loc, cov.expand(3, 2, 2)))
    exact = gaussian_entropy_scipy(cov.numpy()) + stats.entropy(w.numpy())
    assert E.lower_bound(gmm).item() == pytest.approx(exact, abs=1e-10)
    assert E.upper_bound(gmm).item() == pytest.approx(exact, abs=1e-10)


def test_equal_means_scaled_covariances_closed_form():
    # two components N(0, σ1² I) and N(0, σ2² I): C_α and KL are scalar formulas
    d, s1, s2, alpha = 3, 0.7, 1.9, 0.3
    loc = torch.zeros(2, d, dtype=F64)
    cov = torch.stack([s1**2 * torch.eye(d, dtype=F64), s2**2 * torch.eye(d, dtype=F64)])
    w = np.array([0.4, 0.6])
    gmm = MixtureSameFamily(Categorical(probs=torch.tensor(w)), MultivariateNormal(loc, cov))
    v = np.array([s1**2, s2**2])
    ch = (
        0.5
        * d
        * (
            np.log((1 - alpha) * v[:, None] + alpha * v[None, :])
            - (1 - alpha) * np.log(v[:, None])
            - alpha * np.log(v[None, :])
        )
    )
    klm = 0.5 * d * (v[:, None] / v[None, :] - 1 + np.log(v[None, :] / v[:, None]))
    h = 0.5 * d * np.log(2 * np.pi * np.e * v)

    def kt(div):
        return float(np.sum(w * h) - np.sum(w * np.log((w[None, :] * np.exp(-div)).sum(1))))

    assert E.lower_bound(gmm, alpha).item() == pytest.approx(kt(ch), abs=1e-12)
    assert E.upper_bound(gmm).item() == pytest.approx(kt(klm), abs=1e-12)


def _pair_mixture(m, v):
    cov = torch.as_tensor(v, dtype=F64).reshape(2, 1, 1)
    return MixtureSameFamily(
        Categorical(probs=torch.tensor([0.5, 0.5], dtype=F64)),
        MultivariateNormal(torch.as_tensor(m, dtype=F64).reshape(2, 1), cov),
    )


@pytest.mark.parametrize("alpha", [0.2, 0.5, 0.8])
def test_chernoff_and_kl_terms_match_numerical_integration(alpha):
    # 1-D pair (asymmetric variances): the bound's pairwise term is −log ∫ p_i^α p_j^{1−α}
    m, v = [0.3, -0.5], [0.6, 2.5]
    p = [stats.norm(m[k], math.sqrt(v[k])) for k in range(2)]
    coeff = integrate.quad(
        lambda t: p[0].pdf(t) ** alpha * p[1].pdf(t) ** (1 - alpha), -40, 40, epsabs=1e-13
    )[0]
    kl01 = integrate.quad(
        lambda t: p[0].pdf(t) * (p[0].logpdf(t) - p[1].logpdf(t)), -40, 40, epsabs=1e-13
    )[0]
    from torchpromp.entropy._gaussian import chernoff, kl

    loc = torch.tensor(m, dtype=F64).reshape(2, 1)
    tril = torch.tensor(v, dtype=F64).sqrt().reshape(2, 1, 1)
    assert chernoff(loc, tril, alpha)[0, 1].item() == pytest.approx(-math.log(coeff), abs=1e-9)
    assert kl(loc, tril)[0, 1].item() == pytest.approx(kl01, abs=1e-9)
    assert chernoff(loc, tril, alpha)[0, 0].item() == pytest.approx(0.0, abs=1e-14)


def test_chernoff_term_2d_numerical_integration():
    gen = torch.Generator().manual_seed(4)
    cov = random_spd(2, 2, gen, jitter=0.5)
    loc = 0.5 * torch.randn(2, 2, generator=gen, dtype=F64)
    alpha = 0.35
    p = [stats.multivariate_normal(loc[k].numpy(), cov[k].numpy()) for k in range(2)]
    coeff = integrate.dblquad(
        lambda b, a: p[0].pdf([a, b]) ** alpha * p[1].pdf([a, b]) ** (1 - alpha),
        -12,
        12,
        -12,
        12,
        epsabs=1e-11,
    )[0]
    from torchpromp.entropy._gaussian import chernoff

    value = chernoff(loc, torch.linalg.cholesky(cov), alpha)[0, 1].item()
    assert value == pytest.approx(-math.log(coeff), abs=1e-7)


@settings(max_examples=30, deadline=None)
@given(
    K=st.integers(1, 4),
    d=st.integers(1, 6),
    alpha=st.floats(0.05, 0.95),
    seed=st.integers(0, 2**31),
)
def test_pairwise_term_properties(K, d, alpha, seed):
    # C_α(p_i, p_j) = C_{1−α}(p_j, p_i); Bhattacharyya is symmetric; 0 ≤ C_α ≤ (1−α) KL (Rényi ≤ KL),
    # hence lower bound ≤ upper bound for every mixture
    from torchpromp.entropy._gaussian import chernoff, kl

    gmm = random_gmm(K, d, torch.Generator().manual_seed(seed), spread=1.5)
    loc, tril = gmm.component_distribution.loc, gmm.component_distribution.scale_tril
    c = chernoff(loc, tril, alpha)
    torch.testing.assert_close(c, chernoff(loc, tril, 1 - alpha).mT, rtol=1e-10, atol=1e-12)
    bhat = chernoff(loc, tril, 0.5)
    torch.testing.assert_close(bhat, bhat.mT, rtol=1e-10, atol=1e-12)
    assert (c >= -1e-12).all() and (c <= (1 - alpha) * kl(loc, tril) + 1e-10).all()
    assert E.lower_bound(gmm, alpha) <= E.upper_bound(gmm) + 1e-10


def test_monte_carlo_student_t_mixture_with_generator():
    # generator-aware sampler of torchpromp's mixtures; one component: scipy's t entropy
    tril = torch.linalg.cholesky(random_spd(1, 3, torch.Generator().manual_seed(2)))
    mix = StudentTMixture(
        torch.ones(1, dtype=F64), torch.tensor([4.0], dtype=F64), torch.zeros(1, 3, dtype=F64), tril
    )
    est, se = E.monte_carlo(mix, 20000, torch.Generator().manual_seed(0), return_std_error=True)
    assert torch.equal(est, E.monte_carlo(mix, 20000, torch.Generator().manual_seed(0)))
    exact = stats.multivariate_t(np.zeros(3), (tril[0] @ tril[0].T).numpy(), df=4.0).entropy()
    assert abs(est.item() - exact) < 4 * se.item()


# ----------------------------------------------------------------------------- gradients


def test_bounds_gradcheck():
    gen = torch.Generator().manual_seed(7)
    loc = (0.5 * torch.randn(3, 2, generator=gen, dtype=F64)).requires_grad_()
    raw = (torch.randn(3, 2, 2, generator=gen, dtype=F64) * 0.3).requires_grad_()
    logits = torch.randn(3, generator=gen, dtype=F64).requires_grad_()

    def make(loc, raw, logits):
        tril = raw.tril(-1) + torch.diag_embed(raw.diagonal(dim1=-2, dim2=-1).exp())
        return MixtureSameFamily(
            Categorical(logits=logits), MultivariateNormal(loc, scale_tril=tril)
        )

    for alpha in (0.5, 0.3):
        assert torch.autograd.gradcheck(
            lambda *a: E.lower_bound(make(*a), alpha), (loc, raw, logits)
        )
    assert torch.autograd.gradcheck(lambda *a: E.upper_bound(make(*a)), (loc, raw, logits))


# ----------------------------------------------------------------------------- Monte Carlo


def test_monte_carlo_reproducible_and_matches_closed_form():
    cov = random_spd(1, 3, torch.Generator().manual_seed(0))
    gmm = MixtureSameFamily(
        Categorical(probs=torch.ones(1, dtype=F64)),
        MultivariateNormal(torch.zeros(1, 3, dtype=F64), cov),
    )
    a, se = E.monte_carlo(
        gmm, 5000, torch.Generator().manual_seed(3), return_std_error=True, chunk_size=999
    )
    b = E.monte_carlo(gmm, 5000, torch.Generator().manual_seed(3), chunk_size=999)
    assert torch.equal(a, b)
    assert abs(a.item() - gaussian_entropy_scipy(cov[0].numpy())) < 4 * se.item()
    with pytest.raises(ValueError, match="n_samples"):
        E.monte_carlo(gmm, 1)


# ----------------------------------------------------------------------------- fast epistemic path


def random_t_mixture(K, d, gen, batch=(), df_low=3.0):
    n = int(np.prod(batch, dtype=int))
    scale = random_spd(n * K, d, gen).reshape(*batch, K, d, d)
    w = torch.rand(*batch, K, generator=gen, dtype=F64) + 0.2
    w = w / w.sum(-1, keepdim=True)
    return SimpleNamespace(
        weights=w,
        log_weights=w.log(),
        df=df_low + 5 * torch.rand(*batch, K, generator=gen, dtype=F64),
        loc=0.6 * torch.randn(*batch, K, d, generator=gen, dtype=F64),
        scale=scale,
        scale_tril=torch.linalg.cholesky(scale),
    )


def numpy_epistemic_bound(w, df, loc, scale, idx, x, alpha, eps=E.epistemic.DEFAULT_EPS):
    """Per-query reference: numpy inverses for conditioning, scipy t densities, numpy bound."""
    d = loc.shape[-1]
    o = np.setdiff1d(np.arange(d), idx)
    d_i, d_o, K = len(idx), len(o), len(w)
    log_pi, mus, covs = np.empty(K), [], []
    for k in range(K):
        S = scale[k]
        inv = np.linalg.inv(S[np.ix_(idx, idx)])
        gain = S[np.ix_(o, idx)] @ inv
        r = x - loc[k, idx]
        delta = r @ inv @ r
        mus.append(loc[k, o] + gain @ r)
        covs.append(
            max(delta, eps) / (df[k] + d_i - 2) * (S[np.ix_(o, o)] - gain @ S[np.ix_(idx, o)])
        )
        log_pi[k] = np.log(w[k]) + stats.multivariate_t(
            loc[k, idx], S[np.ix_(idx, idx)], df=df[k]
        ).logpdf(x)
    log_pi -= np.logaddexp.reduce(log_pi)
    pi = np.exp(log_pi)
    ent = np.array([0.5 * (d_o * np.log(2 * np.pi * np.e) + np.linalg.slogdet(c)[1]) for c in covs])
    div = np.zeros((K, K))
    for i in range(K):
        for j in range(K):
            ca = (1 - alpha) * covs[i] + alpha * covs[j]
            diff = mus[i] - mus[j]
            div[i, j] = 0.5 * alpha * (1 - alpha) * diff @ np.linalg.solve(ca, diff) + 0.5 * (
                np.linalg.slogdet(ca)[1]
                - (1 - alpha) * np.linalg.slogdet(covs[i])[1]
                - alpha * np.linalg.slogdet(covs[j])[1]
            )
    inner = np.log((pi[None, :] * np.exp(-div)).sum(1))
    return float(np.sum(pi * (ent - inner)))


def reference_grid(mix, idx, x, alpha):
    """numpy reference over broadcast batch: mix batch B, x (..., d_i)."""
    B = mix.weights.shape[:-1]
    shape = torch.broadcast_shapes(x.shape[:-1], B)
    xs = x.expand(*shape, x.shape[-1]).reshape(-1, *B, x.shape[-1]).numpy()
    out = np.empty(xs.shape[:-1])
    for q in np.ndindex(*out.shape):
        b = q[1:]
        out[q] = numpy_epistemic_bound(
            mix.weights[b].numpy(),
            mix.df[b].numpy(),
            mix.loc[b].numpy(),
            mix.scale[b].numpy(),
            np.asarray(idx),
            xs[q],
            alpha,
        )
    return torch.as_tensor(out).reshape(shape)


@pytest.mark.parametrize(
    "K, d, idx, batch, xshape, alpha",
    [
        (3, 5, [0, 1], (), (6,), 0.5),
        (4, 6, [4, 1], (), (2, 3), 0.5),
        (5, 7, [2], (), (5,), 0.3),
        (3, 6, [5, 0, 3], (2,), (4, 1), 0.5),
        (2, 4, [3, 1], (2,), (2,), 0.8),
        (1, 4, [1], (), (3,), 0.5),
    ],
)
def test_fast_path_matches_numpy_pipeline(K, d, idx, batch, xshape, alpha):
    gen = torch.Generator().manual_seed(K * 100 + d)
    mix = random_t_mixture(K, d, gen, batch)
    x = 0.8 * torch.randn(*xshape, len(idx), generator=gen, dtype=F64)
    fast = E.EpistemicLowerBound(mix, idx, alpha, block_size=2)(x)
    ref = reference_grid(mix, idx, x, alpha)
    assert fast.shape == ref.shape
    torch.testing.assert_close(fast, ref, rtol=0, atol=1e-8)


def to_student_t_mixture(mix):
    return StudentTMixture(mix.weights, mix.df, mix.loc, mix.scale_tril)


@pytest.mark.parametrize(
    "K, d, idx, batch, xshape, alpha",
    [
        (5, 12, [0, 1], (), (20,), 0.5),
        (4, 10, [9, 3, 5], (), (3, 4), 0.25),
        (3, 8, [6, 2], (2,), (5, 1), 0.5),
        (3, 8, [7], (2, 3), (3,), 0.6),
    ],
)
def test_fast_path_matches_naive_torch_path(K, d, idx, batch, xshape, alpha):
    gen = torch.Generator().manual_seed(K + d)
    mix = to_student_t_mixture(random_t_mixture(K, d, gen, batch))
    x = (0.8 * torch.randn(*xshape, len(idx), generator=gen, dtype=F64)).requires_grad_()
    fast = E.EpistemicLowerBound(mix, idx, alpha)(x)
    naive = E.naive_epistemic_lower_bound(mix, idx, x, alpha)
    torch.testing.assert_close(fast, naive, rtol=0, atol=1e-8)
    (g_fast,) = torch.autograd.grad(fast.sum(), x)
    (g_naive,) = torch.autograd.grad(naive.sum(), x)
    torch.testing.assert_close(g_fast, g_naive, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize("alpha", [0.5, 0.3])
def test_fast_path_many_inputs_matches_naive(alpha):
    # d_i > 4 takes the plain-tensor pair sums instead of the quadratic-feature kernel
    gen = torch.Generator().manual_seed(21)
    mix = to_student_t_mixture(random_t_mixture(4, 11, gen, df_low=0.5))
    idx = [10, 0, 3, 7, 5, 1]
    x = (0.5 * torch.randn(6, 6, generator=gen, dtype=F64)).requires_grad_()
    bound = E.EpistemicLowerBound(mix, idx, alpha)
    assert not bound.pairs.quadratic
    fast, naive = bound(x), E.naive_epistemic_lower_bound(mix, idx, x, alpha)
    torch.testing.assert_close(fast, naive, rtol=0, atol=1e-8)
    torch.testing.assert_close(
        torch.autograd.grad(fast.sum(), x)[0],
        torch.autograd.grad(naive.sum(), x)[0],
        rtol=1e-7,
        atol=1e-8,
    )


@pytest.mark.parametrize("alpha", [0.5, 0.2])
def test_fast_path_extreme_scale_ratios(alpha):
    # x at a component's input mean with a tiny floor: ratios a_j / a_i ~ 1e40, beyond the chunked
    # products' safe range, so the log-sum falls back to one log per term
    gen = torch.Generator().manual_seed(8)
    mix = to_student_t_mixture(random_t_mixture(3, 7, gen))
    idx = [2, 5]
    x = torch.stack([mix.loc[0, idx], mix.loc[1, idx] + 0.3]).requires_grad_()
    fast = E.EpistemicLowerBound(mix, idx, alpha, eps=1e-40)(x)
    naive = E.naive_epistemic_lower_bound(mix, idx, x, alpha, eps=1e-40)
    torch.testing.assert_close(fast, naive, rtol=1e-12, atol=1e-8)
    torch.testing.assert_close(
        torch.autograd.grad(fast.sum(), x)[0],
        torch.autograd.grad(naive.sum(), x)[0],
        rtol=1e-7,
        atol=1e-8,
    )


@pytest.mark.parametrize("alpha", [0.5, 0.3])
def test_fast_path_merges_shared_prior_eigenvalues(alpha):
    # BGMM-predictive-like scales c_k (0.05 I + low-rank scatter): most generalised eigenvalues of a
    # pair coincide (= c_j / c_i) and are merged; the result must not change
    gen = torch.Generator().manual_seed(31)
    K, d = 4, 30
    z = torch.randn(K, 3, d, generator=gen, dtype=F64)
    c = 0.5 + torch.rand(K, 1, 1, generator=gen, dtype=F64)
    scale = c * (0.05 * torch.eye(d, dtype=F64) + z.mT @ z)
    w = torch.full((K,), 1.0 / K, dtype=F64)
    mix = StudentTMixture(
        w,
        torch.full((K,), 5.0, dtype=F64),
        torch.randn(K, d, generator=gen, dtype=F64),
        torch.linalg.cholesky(scale),
    )
    idx = [29, 3]
    bound = E.EpistemicLowerBound(mix, idx, alpha)
    assert bound.pairs.counts is not None and bound.pairs.n_values < 15
    x = (2 * torch.randn(9, 2, generator=gen, dtype=F64)).requires_grad_()
    fast, naive = bound(x), E.naive_epistemic_lower_bound(mix, idx, x, alpha)
    torch.testing.assert_close(fast, naive, rtol=0, atol=1e-8)
    torch.testing.assert_close(
        torch.autograd.grad(fast.sum(), x)[0],
        torch.autograd.grad(naive.sum(), x)[0],
        rtol=1e-7,
        atol=1e-8,
    )
    assert torch.autograd.gradcheck(bound, (x[:3].detach().requires_grad_(),))


def test_fast_path_low_rank_plus_ridge_mixes_single_and_repeated_eigenvalues():
    # different low-rank-plus-ridge scales A_k A_kᵀ + 0.01 I: a pair's generalised eigenvalues are
    # single on the ~2·rank directions the low-rank parts span and repeated (one shared value) on
    # the rest; pairs differ in how many single values they have, so padding must be exact
    gen = torch.Generator().manual_seed(12)
    K, d = 4, 40
    a = torch.randn(K, d, 5, generator=gen, dtype=F64)
    a[0, :, 3:] = 0.0  # component 0 of rank 3: its pairs have fewer single values
    scale = a @ a.mT / 5 + 0.01 * torch.eye(d, dtype=F64)
    mix = StudentTMixture(
        torch.full((K,), 1.0 / K, dtype=F64),
        torch.full((K,), 7.0, dtype=F64),
        torch.randn(K, d, generator=gen, dtype=F64),
        torch.linalg.cholesky(scale),
    )
    idx = [0, 17]
    bound = E.EpistemicLowerBound(mix, idx)
    pairs = bound.pairs
    assert pairs.counts is not None and pairs.n_single > 0
    assert not bool(
        (pairs.log_c_coef == pairs.log_c_coef.flatten()[0]).all()
    )  # padding differs per pair
    x = torch.randn(11, 2, generator=gen, dtype=F64).requires_grad_()
    fast, naive = bound(x), E.naive_epistemic_lower_bound(mix, idx, x)
    torch.testing.assert_close(fast, naive, rtol=1e-12, atol=1e-9)
    torch.testing.assert_close(
        torch.autograd.grad(fast.sum(), x)[0],
        torch.autograd.grad(naive.sum(), x)[0],
        rtol=1e-7,
        atol=1e-8,
    )


def test_fast_path_on_bgmm_predictive():
    # a genuine BGMM posterior predictive (prior + scatter of 6 points per component in 40-D)
    from torchpromp.bgmm import BayesianGMM

    gen = torch.Generator().manual_seed(0)
    X = torch.cat([0.3 * torch.randn(6, 40, generator=gen, dtype=F64) + 2.0 * k for k in range(3)])
    mix = (
        BayesianGMM(
            n_components=3, covariance_prior=0.01, mean_precision_prior=1e-4, random_state=0
        )
        .fit(X)
        .predictive()
    )
    for idx in ([39, 5], [0, 7, 9, 11, 20, 30]):
        bound = E.EpistemicLowerBound(mix, idx)
        x = X[:, idx] + 0.3
        torch.testing.assert_close(
            bound(x), E.naive_epistemic_lower_bound(mix, idx, x), rtol=0, atol=1e-8
        )
    assert E.EpistemicLowerBound(mix, [39, 5]).pairs.n_values < 20  # 38 outputs, mostly merged


def test_fast_path_inputs_far_from_origin():
    # inputs around 1e4: the quadratic expansion is centred inside the data, so no cancellation
    gen = torch.Generator().manual_seed(3)
    raw = random_t_mixture(3, 8, gen)
    raw.loc = raw.loc + torch.zeros(8, dtype=F64).index_fill(0, torch.tensor([1, 6]), 1e4)
    mix = to_student_t_mixture(raw)
    x = mix.loc[0, [1, 6]] + 0.5 * torch.randn(20, 2, generator=gen, dtype=F64)
    torch.testing.assert_close(
        E.EpistemicLowerBound(mix, [1, 6])(x),
        E.naive_epistemic_lower_bound(mix, [1, 6], x),
        rtol=0,
        atol=1e-11,
    )


def test_fast_path_after_via_point_affine_map():
    # the Alg-1 set-up: joint of [w ; A w] (A a via-point map), condition on the via-point values
    gen = torch.Generator().manual_seed(9)
    mix = to_student_t_mixture(random_t_mixture(3, 6, gen))
    A = torch.randn(2, 6, generator=gen, dtype=F64)
    joint = mix.affine(torch.cat([torch.eye(6, dtype=F64), A]), noise=1e-3)
    x = torch.randn(7, 2, generator=gen, dtype=F64)
    torch.testing.assert_close(
        E.epistemic_lower_bound(joint, [6, 7], x),
        E.naive_epistemic_lower_bound(joint, [6, 7], x),
        rtol=0,
        atol=1e-8,
    )


def test_fast_path_blocks_and_function_agree():
    mix = random_t_mixture(4, 8, torch.Generator().manual_seed(11))
    x = torch.randn(1000, 2, generator=torch.Generator().manual_seed(1), dtype=F64)
    whole = E.EpistemicLowerBound(mix, [6, 2], block_size=5000)(x)
    torch.testing.assert_close(E.epistemic_lower_bound(mix, [6, 2], x), whole, rtol=0, atol=1e-12)
    torch.testing.assert_close(
        E.EpistemicLowerBound(mix, [6, 2], block_size=7)(x), whole, rtol=0, atol=1e-12
    )


def test_fast_path_gradcheck_in_x():
    mix = random_t_mixture(3, 5, torch.Generator().manual_seed(2))
    bound = E.EpistemicLowerBound(mix, [3, 0], alpha=0.4)
    x = torch.randn(4, 2, generator=torch.Generator().manual_seed(3), dtype=F64).requires_grad_()
    assert torch.autograd.gradcheck(bound, (x,))


def test_fast_path_finite_at_component_input_mean():
    mix = random_t_mixture(3, 5, torch.Generator().manual_seed(2))
    idx = [1, 4]
    x = mix.loc[1, idx].clone().requires_grad_()
    value = E.EpistemicLowerBound(mix, idx)(x)
    value.backward()
    assert torch.isfinite(value) and torch.isfinite(x.grad).all()


@pytest.mark.parametrize(
    "K, d, n_in, q, batch, alpha",
    [
        (4, 14, 8, 2, (), 0.5),  # many inputs, a plane: the pairs switch to the quadratic path
        (3, 10, 6, 1, (), 0.3),  # a line
        (3, 9, 5, 3, (2,), 0.5),  # batched mixture, batched planes
        (2, 7, 3, 5, (), 0.6),  # more directions than inputs (rank-deficient map)
    ],
)
def test_affine_restriction_matches_naive_path_at_lifted_points(K, d, n_in, q, batch, alpha):
    gen = torch.Generator().manual_seed(K * 10 + d)
    mix = to_student_t_mixture(random_t_mixture(K, d, gen, batch))
    idx = torch.randperm(d, generator=gen)[:n_in].tolist()
    offset = 0.3 * torch.randn(*batch, n_in, generator=gen, dtype=F64)
    directions = torch.randn(*batch, n_in, q, generator=gen, dtype=F64)
    bound = E.EpistemicLowerBound(mix, idx, alpha)
    plane = bound.on_affine_inputs(offset, directions)
    z = (0.4 * torch.randn(6, *batch, q, generator=gen, dtype=F64)).requires_grad_()
    x = offset + (directions @ z.unsqueeze(-1)).squeeze(-1)
    fast, naive = plane(z), E.naive_epistemic_lower_bound(mix, idx, x, alpha)
    torch.testing.assert_close(fast, naive, rtol=0, atol=1e-8)
    torch.testing.assert_close(
        torch.autograd.grad(fast.sum(), z)[0],
        torch.autograd.grad(naive.sum(), z)[0],
        rtol=1e-7,
        atol=1e-8,
    )
    assert plane.pairs.quadratic == (q <= 4)
    torch.testing.assert_close(
        bound(x.detach()), naive.detach(), rtol=0, atol=1e-8
    )  # the original is unchanged


def test_affine_restriction_on_bgmm_predictive_plane_far_from_origin():
    # Alg 2's set-up: a BGMM predictive in 60-D, conditioned on 40 "robot" dims moved to ~1e3,
    # searched along a PCA plane of the data; eigenvalues merge and nothing cancels
    from torchpromp.bgmm import BayesianGMM

    gen = torch.Generator().manual_seed(5)
    X = (
        torch.cat([0.3 * torch.randn(7, 60, generator=gen, dtype=F64) + 1.5 * k for k in range(3)])
        + 1e3
    )
    mix = (
        BayesianGMM(
            n_components=3, covariance_prior=0.01, mean_precision_prior=1e-4, random_state=0
        )
        .fit(X)
        .predictive()
    )
    robot = list(range(40))
    mean = X[:, robot].mean(0)
    directions = torch.linalg.svd(X[:, robot] - mean, full_matrices=False).Vh[:2].T
    plane = E.EpistemicLowerBound(mix, robot).on_affine_inputs(mean, directions)
    assert plane.pairs.n_values < 20
    z = 0.5 * torch.randn(12, 2, generator=gen, dtype=F64)
    x = mean + z @ directions.T
    torch.testing.assert_close(
        plane(z), E.naive_epistemic_lower_bound(mix, robot, x), rtol=0, atol=1e-7
    )


def test_affine_restriction_gradcheck_and_bad_input():
    mix = to_student_t_mixture(random_t_mixture(3, 8, torch.Generator().manual_seed(2)))
    bound = E.EpistemicLowerBound(mix, [0, 2, 4, 6, 7])
    plane = bound.on_affine_inputs(torch.zeros(5, dtype=F64), torch.eye(5, 2, dtype=F64))
    z = torch.tensor([[0.3, -0.2], [0.1, 0.4]], dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(plane, (z,))
    with pytest.raises(ValueError, match="x must have trailing dimension 2 .number of directions"):
        plane(torch.zeros(3, 5, dtype=F64))
    with pytest.raises(ValueError, match="offset must have trailing dimension 5"):
        bound.on_affine_inputs(torch.zeros(4, dtype=F64), torch.eye(5, 2, dtype=F64))
    with pytest.raises(ValueError, match="directions must be"):
        bound.on_affine_inputs(torch.zeros(5, dtype=F64), torch.eye(4, 2, dtype=F64))
    with pytest.raises(ValueError, match="directions contains"):
        bound.on_affine_inputs(
            torch.zeros(5, dtype=F64), torch.full((5, 2), float("nan"), dtype=F64)
        )
    with pytest.raises(ValueError, match="already restricted"):
        plane.on_affine_inputs(torch.zeros(2, dtype=F64), torch.eye(2, 1, dtype=F64))


def test_fast_path_bad_input():
    mix = random_t_mixture(3, 5, torch.Generator().manual_seed(0))
    for alpha in (0.0, 1.0, -0.5, float("nan")):
        with pytest.raises(ValueError, match="alpha"):
            E.EpistemicLowerBound(mix, [0], alpha)
    with pytest.raises(TypeError, match="alpha"):
        E.EpistemicLowerBound(mix, [0], "half")
    bound = E.EpistemicLowerBound(mix, [0, 2])
    with pytest.raises(ValueError, match="x must have trailing dimension 2"):
        bound(torch.zeros(4, 3, dtype=F64))
    with pytest.raises(ValueError, match="x contains"):
        bound(torch.tensor([[0.0, float("nan")]], dtype=F64))
    with pytest.raises(ValueError, match="idx"):
        E.EpistemicLowerBound(mix, [0, 7])
    with pytest.raises(ValueError, match="idx"):
        E.EpistemicLowerBound(mix, [0, 0])
    with pytest.raises(ValueError, match="output dimension"):
        E.EpistemicLowerBound(mix, range(5))
    low = SimpleNamespace(**{**vars(mix), "df": torch.tensor([3.0, 0.5, 4.0], dtype=F64)})
    with pytest.raises(ValueError, match="component 1 has df 0.5"):
        E.EpistemicLowerBound(low, [2])
    E.EpistemicLowerBound(low, [2, 3])  # df + d_i = 2.5 > 2 is fine
    with pytest.raises(ValueError, match="eps"):
        E.EpistemicLowerBound(mix, [0], eps=0.0)


def test_bounds_bad_input():
    gmm = random_gmm(2, 2, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="alpha"):
        E.lower_bound(gmm, 1.5)
    with pytest.raises(TypeError, match="gmm"):
        E.lower_bound(torch.zeros(3))
    bad = GaussianMixture(
        torch.tensor([0.5, 0.5], dtype=F64),
        torch.tensor([[0.0, float("nan")], [1.0, 1.0]], dtype=F64),
        torch.eye(2, dtype=F64).expand(2, 2, 2),
        validate_args=False,
    )
    with pytest.raises(ValueError, match="gmm.loc contains"):
        E.upper_bound(bad)


def test_zero_weight_component_drops_out():
    gmm = random_gmm(3, 4, torch.Generator().manual_seed(6))
    comp = gmm.component_distribution
    loc, cov = comp.loc, comp.covariance_matrix
    with_zero = GaussianMixture(torch.tensor([0.4, 0.0, 0.6], dtype=F64), loc, cov)
    without = GaussianMixture(torch.tensor([0.4, 0.6], dtype=F64), loc[[0, 2]], cov[[0, 2]])
    for fn in (E.lower_bound, E.upper_bound):
        torch.testing.assert_close(fn(with_zero), fn(without), rtol=0, atol=1e-12)


def _counting_setups(monkeypatch):
    """Count the bound's per-model set-ups (``_setup``) from here on."""
    calls = []
    original = E.EpistemicLowerBound._setup

    def counted(self, *args):
        calls.append(1)
        return original(self, *args)

    monkeypatch.setattr(E.EpistemicLowerBound, "_setup", counted)
    return calls


def test_functional_bound_prepares_each_mixture_once(monkeypatch):
    gen = torch.Generator().manual_seed(31)
    mix = to_student_t_mixture(random_t_mixture(3, 7, gen))
    x = 0.8 * torch.randn(4, 2, generator=gen, dtype=F64)
    calls = _counting_setups(monkeypatch)
    first = E.epistemic_lower_bound(mix, [1, 4], x)
    second = E.epistemic_lower_bound(mix, [1, 4], x[:2])
    assert len(calls) == 1
    assert E.prepare_epistemic_lower_bound(
        mix, torch.tensor([1, 4])
    ) is E.prepare_epistemic_lower_bound(mix, (1, 4))
    torch.testing.assert_close(second, first[:2], rtol=0, atol=0)
    naive = E.naive_epistemic_lower_bound(mix, [1, 4], x)
    torch.testing.assert_close(first, naive, rtol=0, atol=1e-8)
    E.epistemic_lower_bound(mix, [1, 4], x, alpha=0.3)  # other settings: own entries
    E.epistemic_lower_bound(mix, [1, 4], x, eps=1e-6)
    assert len(calls) == 3 and len(E.epistemic._PREPARED[mix]) == 3


def test_functional_bound_cache_is_invalidated_by_another_mixture_index_set_or_inplace_change(
    monkeypatch,
):
    gen = torch.Generator().manual_seed(32)
    mix = to_student_t_mixture(random_t_mixture(3, 7, gen))
    other = to_student_t_mixture(random_t_mixture(3, 7, gen))
    x = 0.8 * torch.randn(5, 2, generator=gen, dtype=F64)
    calls = _counting_setups(monkeypatch)
    E.epistemic_lower_bound(mix, [1, 4], x)
    for m, idx in (
        (other, [1, 4]),
        (mix, [4, 1]),
        (mix, [0, 6]),
    ):  # each a new set-up, right values
        torch.testing.assert_close(
            E.epistemic_lower_bound(m, idx, x),
            E.naive_epistemic_lower_bound(m, idx, x),
            rtol=0,
            atol=1e-8,
        )
    assert len(calls) == 4
    with torch.no_grad():
        mix.loc.add_(0.3)  # in place: torch's version counter moves
    torch.testing.assert_close(
        E.epistemic_lower_bound(mix, [1, 4], x),
        E.naive_epistemic_lower_bound(mix, [1, 4], x),
        rtol=0,
        atol=1e-8,
    )
    assert len(calls) == 5


def test_functional_bound_cache_goes_with_its_mixture():
    import gc

    gen = torch.Generator().manual_seed(33)
    mix = to_student_t_mixture(random_t_mixture(2, 5, gen))
    E.epistemic_lower_bound(mix, [0], torch.zeros(1, 1, dtype=F64))
    n = len(E.epistemic._PREPARED)
    del mix
    gc.collect()
    assert len(E.epistemic._PREPARED) == n - 1


def test_functional_bound_rejects_bad_index_through_the_cache():
    gen = torch.Generator().manual_seed(34)
    mix = to_student_t_mixture(random_t_mixture(2, 5, gen))
    x = torch.zeros(1, 1, dtype=F64)
    for bad in ([7], [0, 0], "a"):
        with pytest.raises((ValueError, TypeError), match="idx"):
            E.epistemic_lower_bound(mix, bad, x)


def test_fast_path_gradient_through_one_thread_regions_matches_naive_and_restores_threads(
    monkeypatch,
):
    gen = torch.Generator().manual_seed(35)
    mix = to_student_t_mixture(random_t_mixture(3, 7, gen))
    x = (0.8 * torch.randn(5, 2, generator=gen, dtype=F64)).requires_grad_()
    seen = []
    original = E.epistemic.EpistemicLowerBound._block

    def block(self, xt):
        seen.append(torch.get_num_threads())
        return original(self, xt)

    monkeypatch.setattr(E.epistemic.EpistemicLowerBound, "_block", block)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        fast = E.EpistemicLowerBound(mix, [1, 4])(x)
        (first,) = torch.autograd.grad(fast.sum(), x, retain_graph=True)
        (again,) = torch.autograd.grad(fast.sum(), x)  # a retained graph runs the backward again
        assert torch.get_num_threads() == 2 and seen == [1]
    finally:
        torch.set_num_threads(threads)
    naive = E.naive_epistemic_lower_bound(mix, [1, 4], x)
    (expected,) = torch.autograd.grad(naive.sum(), x)
    torch.testing.assert_close(first, expected, rtol=1e-7, atol=1e-8)
    torch.testing.assert_close(again, first, rtol=0, atol=0)
