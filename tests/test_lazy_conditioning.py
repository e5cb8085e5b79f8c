"""Conditioned mixtures keep their scales factored (one shared factor per component, one scalar
per query): checked against a dense per-query computation written out here, against closed
forms (joint over marginal, conditioning in two steps) and against scipy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import stats

from torchpromp.distributions import GaussianMixture, StudentTMixture

DT = torch.float64


def random_mixture(family: str, seed: int, K: int = 3, d: int = 6):
    g = torch.Generator().manual_seed(seed)
    weights = torch.softmax(torch.randn(K, generator=g, dtype=DT), -1)
    loc = torch.randn(K, d, generator=g, dtype=DT)
    a = torch.randn(K, d, d, generator=g, dtype=DT)
    tril = torch.linalg.cholesky(a @ a.mT / d + 0.3 * torch.eye(d, dtype=DT))
    if family == "t":
        df = 3.0 + 8 * torch.rand(K, generator=g, dtype=DT)
        return StudentTMixture(weights, df, loc, tril)
    return GaussianMixture(weights, loc, scale_tril=tril)


def dense_condition(mix, idx, x, part="full"):
    """The dense per-query conditional, written out in numpy (the computation before the
    factored form): per query and component the Schur complement scaled by its own factor."""
    idx = list(idx)
    d = mix.event_shape[0]
    out = [j for j in range(d) if j not in idx]
    S = mix.scale.numpy()
    m = mix.loc.numpy()
    x = np.asarray(x)
    M, K = x.shape[0], mix.n_components
    t = isinstance(mix, StudentTMixture)
    loc = np.empty((M, K, len(out)))
    tril = np.empty((M, K, len(out), len(out)))
    log_w = np.empty((M, K))
    df = np.empty((M, K))
    for k in range(K):
        Sii, Sio, Soo = S[k][np.ix_(idx, idx)], S[k][np.ix_(idx, out)], S[k][np.ix_(out, out)]
        gain = np.linalg.solve(Sii, Sio).T
        schur = Soo - gain @ Sio
        for n in range(M):
            r = x[n] - m[k, idx]
            delta = r @ np.linalg.solve(Sii, r)
            loc[n, k] = m[k, out] + gain @ r
            if t:
                nu = float(mix.df[k])
                factor = {"full": (nu + delta), "aleatoric": nu, "epistemic": max(delta, 1e-12)}[
                    part
                ] / (nu + len(idx))
                df[n, k] = nu + len(idx)
                log_w[n, k] = np.log(float(mix.weights[k])) + stats.multivariate_t(
                    m[k, idx], Sii, df=nu
                ).logpdf(x[n])
            else:
                factor = 1.0
                log_w[n, k] = np.log(float(mix.weights[k])) + stats.multivariate_normal(
                    m[k, idx], Sii
                ).logpdf(x[n])
            tril[n, k] = np.linalg.cholesky(factor * schur)
    log_w -= np.logaddexp.reduce(log_w, axis=1, keepdims=True)
    args = [torch.tensor(v) for v in (log_w, loc, tril)]
    if t:
        return StudentTMixture(None, torch.tensor(df), args[1], args[2], log_weights=args[0])
    return GaussianMixture(None, args[1], scale_tril=args[2], log_weights=args[0])


CASES = [("t", "full"), ("t", "aleatoric"), ("t", "epistemic"), ("gauss", "full")]


@pytest.mark.parametrize("family, part", CASES)
def test_factored_conditional_matches_dense_per_query_computation(family, part):
    mix = random_mixture(family, 0)
    x = torch.randn(7, 2, generator=torch.Generator().manual_seed(1), dtype=DT)
    cond = mix.condition([4, 1], x, part=part)
    ref = dense_condition(mix, [4, 1], x.numpy(), part)
    shared, root = cond.scale_tril_factors
    assert shared.shape == (3, 4, 4) and root.shape == (7, 3)  # nothing per query but a scalar
    torch.testing.assert_close(cond.log_weights, ref.log_weights, rtol=0, atol=1e-12)
    torch.testing.assert_close(cond.loc, ref.loc, rtol=0, atol=1e-12)
    torch.testing.assert_close(cond.scale_tril, ref.scale_tril, rtol=0, atol=1e-12)
    torch.testing.assert_close(cond.scale, ref.scale, rtol=0, atol=1e-12)
    torch.testing.assert_close(
        cond.covariance_matrix, ref.covariance_matrix, rtol=1e-12, atol=1e-12
    )
    torch.testing.assert_close(
        cond.mixture_covariance, ref.mixture_covariance, rtol=1e-12, atol=1e-12
    )
    y = torch.randn(5, 7, 4, generator=torch.Generator().manual_seed(2), dtype=DT)
    torch.testing.assert_close(cond.log_prob(y), ref.log_prob(y), rtol=0, atol=1e-11)
    # the same generator gives the same draws from both forms
    a = cond.sample((6,), generator=torch.Generator().manual_seed(3))
    b = ref.sample((6,), generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(a, b, rtol=0, atol=1e-12)


@pytest.mark.parametrize("family, part", CASES)
def test_operations_on_a_conditional_match_the_dense_path(family, part):
    mix = random_mixture(family, 4, d=7)
    x = torch.randn(5, 2, generator=torch.Generator().manual_seed(5), dtype=DT)
    cond = mix.condition([0, 3], x, part=part)
    ref = dense_condition(mix, [0, 3], x.numpy(), part)
    y = torch.randn(5, 3, generator=torch.Generator().manual_seed(6), dtype=DT)
    for lazy, dense in [
        (cond.marginal([0, 1, 2]), ref.marginal([0, 1, 2])),  # prefix
        (cond.marginal([3, 1, 4]), ref.marginal([3, 1, 4])),
    ]:
        torch.testing.assert_close(lazy.log_prob(y), dense.log_prob(y), rtol=0, atol=1e-11)
    A = torch.randn(3, 5, generator=torch.Generator().manual_seed(7), dtype=DT)
    b = torch.randn(3, dtype=DT)
    for noise in (0.0, 0.1):
        lazy, dense = cond.affine(A, b, noise=noise), ref.affine(A, b, noise=noise)
        torch.testing.assert_close(lazy.log_prob(y), dense.log_prob(y), rtol=0, atol=1e-11)
        torch.testing.assert_close(lazy.scale_tril, dense.scale_tril, rtol=0, atol=1e-12)
    z = torch.randn(5, 2, generator=torch.Generator().manual_seed(8), dtype=DT)
    lazy = cond.condition([2, 4], z, part=part if family == "t" else "full")
    dense = ref.condition([2, 4], z, part=part if family == "t" else "full")
    torch.testing.assert_close(lazy.scale_tril, dense.scale_tril, rtol=0, atol=1e-12)
    torch.testing.assert_close(lazy.log_prob(y), dense.log_prob(y), rtol=0, atol=1e-10)
    y5 = torch.randn(5, 5, generator=torch.Generator().manual_seed(9), dtype=DT)
    if family == "t":
        lazy, dense = cond.moment_match(), ref.moment_match()
        torch.testing.assert_close(lazy.scale_tril, dense.scale_tril, rtol=0, atol=1e-12)
        torch.testing.assert_close(lazy.log_prob(y5), dense.log_prob(y5), rtol=0, atol=1e-11)
    expanded = cond.expand((2, 5))
    torch.testing.assert_close(
        expanded.log_prob(y5), ref.log_prob(y5).expand(2, 5), rtol=0, atol=1e-11
    )


@pytest.mark.parametrize("family", ["t", "gauss"])
def test_conditional_density_is_joint_over_marginal_for_many_queries(family):
    # the closed form p(y | x) = p(x, y) / p(x), evaluated by scipy on the unconditioned mixture
    mix = random_mixture(family, 9, K=2, d=4)
    g = torch.Generator().manual_seed(10)
    x, y = torch.randn(6, 1, generator=g, dtype=DT), torch.randn(6, 3, generator=g, dtype=DT)
    lp = mix.condition([2], x).log_prob(y)

    def logpdf(k, idx, v):
        m, S = mix.loc[k, idx].numpy(), mix.scale[k][np.ix_(idx, idx)].numpy()
        if family == "t":
            return stats.multivariate_t(m, S, df=float(mix.df[k])).logpdf(v)
        return stats.multivariate_normal(m, S).logpdf(v)

    joint = np.stack(
        [
            np.log(float(mix.weights[k]))
            + logpdf(k, [0, 1, 2, 3], torch.cat([y[:, :2], x, y[:, 2:]], 1).numpy())
            for k in range(2)
        ]
    )
    marg = np.stack([np.log(float(mix.weights[k])) + logpdf(k, [2], x.numpy()) for k in range(2)])
    ref = np.logaddexp.reduce(joint, 0) - np.logaddexp.reduce(marg, 0)
    np.testing.assert_allclose(lp.numpy(), ref, rtol=0, atol=1e-10)


def test_conditioning_in_two_steps_equals_conditioning_once():
    # t: conditioning on x_a then x_b equals conditioning on (x_a, x_b) (closed form of the family)
    mix = random_mixture("t", 11, d=6)
    g = torch.Generator().manual_seed(12)
    x = torch.randn(4, 2, generator=g, dtype=DT)
    once = mix.condition([1, 4], x)
    twice = mix.condition([1], x[:, :1]).condition([3], x[:, 1:])  # dim 4 is index 3 after step 1
    torch.testing.assert_close(twice.loc, once.loc, rtol=0, atol=1e-12)
    torch.testing.assert_close(twice.df, once.df, rtol=0, atol=1e-12)
    torch.testing.assert_close(twice.log_weights, once.log_weights, rtol=0, atol=1e-12)
    torch.testing.assert_close(twice.scale_tril, once.scale_tril, rtol=0, atol=1e-12)


def test_large_conditional_mean_stays_small_in_memory():
    # d = 300, 10,000 queries: a dense (M, K, d_o, d_o) scale would take 35 GB
    K, d, M = 5, 300, 10_000
    g = torch.Generator().manual_seed(0)
    a = torch.randn(K, d, 40, generator=g, dtype=DT)
    tril = torch.linalg.cholesky(a @ a.mT / 40 + 0.01 * torch.eye(d, dtype=DT))
    mix = StudentTMixture(
        torch.full((K,), 1 / K, dtype=DT),
        torch.full((K,), 10.0, dtype=DT),
        torch.randn(K, d, generator=g, dtype=DT),
        tril,
    )
    x = torch.randn(M, 2, generator=g, dtype=DT)
    cond = mix.condition([0, 1], x)
    mean = cond.mean
    assert mean.shape == (M, d - 2) and bool(torch.isfinite(mean).all())
    shared, root = cond.scale_tril_factors
    assert shared.shape == (K, d - 2, d - 2) and root.shape == (M, K)
    assert "scale_tril" not in cond.__dict__  # the dense factor was never formed
    # spot check against the dense computation at three queries
    ref = dense_condition(mix, [0, 1], x[[0, 4321, M - 1]].numpy())
    torch.testing.assert_close(mean[[0, 4321, M - 1]], ref.mean, rtol=0, atol=1e-10)


@pytest.mark.parametrize("family", ["t", "gauss"])
@pytest.mark.parametrize("x_shape", [(4, 2, 2), (2, 2), (4, 1, 2)])
def test_conditional_mean_of_batched_mixtures_matches_dense_path(family, x_shape):
    # the mean is formed from weighted inputs and stacked gains, without the per-query
    # locations; batched mixtures and queries that broadcast into the batch take the same route
    parts = [random_mixture(family, seed) for seed in (20, 21)]
    extra = {"df": torch.stack([p.df for p in parts])} if family == "t" else {}
    weights, loc = torch.stack([p.weights for p in parts]), torch.stack([p.loc for p in parts])
    tril = torch.stack([p.scale_tril for p in parts])
    mix = (
        StudentTMixture(weights, extra["df"], loc, tril)
        if family == "t"
        else GaussianMixture(weights, loc, scale_tril=tril)
    )
    x = torch.randn(*x_shape, generator=torch.Generator().manual_seed(22), dtype=DT)
    mean = mix.condition([5, 2], x).mean
    xb = x.expand(*torch.broadcast_shapes(x.shape[:-1], (2,)), 2)
    assert mean.shape == (*xb.shape[:-1], 4)
    for b, part in enumerate(parts):
        ref = dense_condition(part, [5, 2], xb[..., b, :].reshape(-1, 2).numpy())
        torch.testing.assert_close(mean[..., b, :].reshape(-1, 4), ref.mean, rtol=0, atol=1e-12)


def test_conditional_mean_when_queries_broadcast_into_a_unit_batch():
    # a mixture of batch (1,) given 7 queries: the queries take the batch axis itself
    mix = random_mixture("t", 23).expand((1,))
    x = torch.randn(7, 2, generator=torch.Generator().manual_seed(24), dtype=DT)
    ref = dense_condition(random_mixture("t", 23), [0, 3], x.numpy())
    torch.testing.assert_close(mix.condition([0, 3], x).mean, ref.mean, rtol=0, atol=1e-12)
