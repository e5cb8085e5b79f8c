import numpy as np
import pytest
import torch
from scipy import stats

import torchpromp as tp
from torchpromp.distributions import GaussianMixture, MultivariateStudentT, StudentTMixture

DT = torch.float64


def random_spd(gen, *shape, d, jitter=0.5):
    A = torch.randn(*shape, d, d, generator=gen, dtype=DT)
    return A @ A.transpose(-1, -2) / d + jitter * torch.eye(d, dtype=DT)


def random_t_mixture(gen, K=3, d=5, batch=(), df_low=3.0):
    weights = torch.softmax(torch.randn(*batch, K, generator=gen, dtype=DT), -1)
    df = df_low + 10 * torch.rand(*batch, K, generator=gen, dtype=DT)
    loc = 2 * torch.randn(*batch, K, d, generator=gen, dtype=DT)
    scale = random_spd(gen, *batch, K, d=d)
    return StudentTMixture(weights, df, loc, torch.linalg.cholesky(scale))


def scipy_mixture_logpdf(mix, x):
    """Reference: log Σ_k π_k t(x | m_k, S_k, ν_k) with scipy, unbatched mixture."""
    out = np.zeros(x.shape[0])
    dens = [
        mix.weights[k].item()
        * stats.multivariate_t(mix.loc[k].numpy(), mix.scale[k].numpy(), df=mix.df[k].item()).pdf(
            x.numpy()
        )
        for k in range(mix.n_components)
    ]
    out = np.log(np.sum(dens, axis=0))
    return out


# ------------------------------------------------------------------ MultivariateStudentT
@pytest.mark.parametrize("d, df", [(1, 0.7), (3, 2.5), (6, 30.0)])
def test_student_t_matches_scipy(d, df):
    gen = torch.Generator().manual_seed(d)
    S = random_spd(gen, d=d)
    loc = torch.randn(d, generator=gen, dtype=DT)
    t = MultivariateStudentT(torch.tensor(df, dtype=DT), loc, torch.linalg.cholesky(S))
    ref = stats.multivariate_t(loc.numpy(), S.numpy(), df=df)
    x = 3 * torch.randn(20, d, generator=gen, dtype=DT)
    np.testing.assert_allclose(t.log_prob(x).numpy(), ref.logpdf(x.numpy()), rtol=0, atol=1e-10)
    np.testing.assert_allclose(t.entropy().item(), ref.entropy(), rtol=1e-10)
    assert t.batch_shape == () and t.event_shape == (d,)


def test_student_t_batch_shapes_and_broadcasting():
    gen = torch.Generator().manual_seed(0)
    S = random_spd(gen, 4, d=3)
    t = MultivariateStudentT(
        torch.tensor([3.0, 4.0, 5.0, 6.0], dtype=DT),
        torch.zeros(3, dtype=DT),
        torch.linalg.cholesky(S),
    )
    assert t.batch_shape == (4,)
    x = torch.randn(7, 1, 3, generator=gen, dtype=DT)
    lp = t.log_prob(x)
    assert lp.shape == (7, 4)
    ref = stats.multivariate_t(np.zeros(3), S[2].numpy(), df=5.0).logpdf(x[:, 0].numpy())
    np.testing.assert_allclose(lp[:, 2].numpy(), ref, atol=1e-10)


def test_student_t_sample_moments_and_generator():
    gen = torch.Generator().manual_seed(1)
    S = random_spd(gen, d=3)
    t = MultivariateStudentT(
        torch.tensor(8.0, dtype=DT),
        torch.tensor([1.0, -2.0, 0.5], dtype=DT),
        torch.linalg.cholesky(S),
    )
    a = t.sample((200_000,), generator=torch.Generator().manual_seed(5))
    b = t.sample((200_000,), generator=torch.Generator().manual_seed(5))
    assert torch.equal(a, b)
    torch.testing.assert_close(a.mean(0), t.mean, atol=0.02, rtol=0)
    torch.testing.assert_close(torch.cov(a.T), t.covariance_matrix, atol=0.05, rtol=0.05)


def test_student_t_rsample_is_differentiable_in_loc_and_scale():
    loc = torch.zeros(2, dtype=DT, requires_grad=True)
    tril = torch.eye(2, dtype=DT, requires_grad=True)
    t = MultivariateStudentT(torch.tensor(5.0, dtype=DT), loc, tril)
    t.rsample((10,), generator=torch.Generator().manual_seed(0)).sum().backward()
    assert loc.grad is not None and torch.isfinite(tril.grad).all()


def test_student_t_validation():
    with pytest.raises(ValueError, match="scale_tril"):
        MultivariateStudentT(torch.tensor(3.0), torch.zeros(3), torch.eye(2))
    with pytest.raises(ValueError):
        MultivariateStudentT(torch.tensor(-1.0), torch.zeros(2), torch.eye(2), validate_args=True)
    with pytest.raises(ValueError, match="df"):
        MultivariateStudentT(torch.tensor(float("inf")), torch.zeros(2), torch.eye(2))
    with pytest.raises(ValueError, match="loc"):
        MultivariateStudentT(torch.tensor(3.0), torch.tensor([0.0, float("-inf")]), torch.eye(2))


# ------------------------------------------------------------------ mixtures: densities
def test_mixture_log_prob_matches_scipy():
    gen = torch.Generator().manual_seed(2)
    mix = random_t_mixture(gen, K=3, d=4)
    x = 2 * torch.randn(15, 4, generator=gen, dtype=DT)
    np.testing.assert_allclose(mix.log_prob(x).numpy(), scipy_mixture_logpdf(mix, x), atol=1e-10)


def test_gaussian_mixture_log_prob_matches_scipy():
    gen = torch.Generator().manual_seed(3)
    K, d = 4, 3
    cov = random_spd(gen, K, d=d)
    loc = torch.randn(K, d, generator=gen, dtype=DT)
    w = torch.softmax(torch.randn(K, generator=gen, dtype=DT), -1)
    gmm = GaussianMixture(w, loc, cov)
    x = torch.randn(11, d, generator=gen, dtype=DT)
    ref = np.log(
        sum(
            w[k].item() * stats.multivariate_normal(loc[k].numpy(), cov[k].numpy()).pdf(x.numpy())
            for k in range(K)
        )
    )
    np.testing.assert_allclose(gmm.log_prob(x).numpy(), ref, atol=1e-10)
    torch.testing.assert_close(gmm.covariance_matrix, cov)


def test_mixture_sample_moments():
    gen = torch.Generator().manual_seed(4)
    mix = random_t_mixture(gen, K=2, d=2, df_low=6.0)
    x = mix.sample((300_000,), generator=torch.Generator().manual_seed(0))
    assert x.shape == (300_000, 2)
    torch.testing.assert_close(x.mean(0), mix.mean, atol=0.03, rtol=0)
    torch.testing.assert_close(torch.cov(x.T), mix.mixture_covariance, atol=0.1, rtol=0.05)
    again = mix.sample((300_000,), generator=torch.Generator().manual_seed(0))
    assert torch.equal(x, again)


def test_mixture_batched_sample_shape():
    gen = torch.Generator().manual_seed(5)
    mix = random_t_mixture(gen, K=3, d=2, batch=(4,))
    assert mix.sample((6, 2)).shape == (6, 2, 4, 2)


# ------------------------------------------------------------------ marginal / affine
def test_marginal_matches_scipy_on_arbitrary_index():
    gen = torch.Generator().manual_seed(6)
    mix = random_t_mixture(gen, K=3, d=5)
    idx = [3, 0, 4]
    marg = mix.marginal(idx)
    x = torch.randn(9, 3, generator=gen, dtype=DT)
    dens = sum(
        mix.weights[k].item()
        * stats.multivariate_t(
            mix.loc[k, idx].numpy(), mix.scale[k][np.ix_(idx, idx)].numpy(), df=mix.df[k].item()
        ).pdf(x.numpy())
        for k in range(3)
    )
    np.testing.assert_allclose(marg.log_prob(x).numpy(), np.log(dens), atol=1e-10)


def test_affine_matches_change_of_variables():
    # for an invertible A, p_y(y) = p_x(A⁻¹(y - b)) / |det A|
    gen = torch.Generator().manual_seed(7)
    mix = random_t_mixture(gen, K=2, d=3)
    A = torch.randn(3, 3, generator=gen, dtype=DT) + 2 * torch.eye(3, dtype=DT)
    b = torch.randn(3, generator=gen, dtype=DT)
    y = torch.randn(8, 3, generator=gen, dtype=DT)
    x = torch.linalg.solve(A, (y - b).T).T
    expected = mix.log_prob(x) - torch.linalg.slogdet(A).logabsdet
    torch.testing.assert_close(mix.affine(A, b).log_prob(y), expected, atol=1e-10, rtol=0)


def test_affine_rank_deficient_needs_noise():
    gen = torch.Generator().manual_seed(8)
    mix = random_t_mixture(gen, K=2, d=2)
    A = torch.tensor([[1.0, 1.0], [2.0, 2.0], [0.0, 1.0]], dtype=DT)
    with pytest.raises(ValueError, match="noise"):
        mix.affine(A)
    out = mix.affine(A, noise=1e-4)
    expected = A @ mix.scale @ A.T + 1e-4 * torch.eye(3, dtype=DT)
    torch.testing.assert_close(out.scale, expected)


# ------------------------------------------------------------------ conditioning
@pytest.mark.parametrize("family", ["t", "gauss"])
def test_conditional_density_equals_joint_over_marginal(family):
    gen = torch.Generator().manual_seed(9)
    mix = random_t_mixture(gen, K=4, d=6)
    if family == "gauss":
        mix = mix.moment_match()
    idx = [5, 1, 3]
    out = [0, 2, 4]
    x = 2 * torch.randn(12, 6, generator=gen, dtype=DT)
    cond = mix.condition(idx, x[:, idx])
    assert cond.batch_shape == (12,) and cond.event_shape == (3,)
    ratio = mix.log_prob(x) - mix.marginal(idx).log_prob(x[:, idx])
    torch.testing.assert_close(cond.log_prob(x[:, out]), ratio, atol=1e-10, rtol=0)


def test_conditioning_against_sklearn_free_closed_form_one_component():
    # one Gaussian component: the conditional is the textbook Schur-complement Gaussian
    gen = torch.Generator().manual_seed(10)
    d = 4
    cov = random_spd(gen, d=d)
    mu = torch.randn(d, generator=gen, dtype=DT)
    gmm = GaussianMixture(torch.ones(1, dtype=DT), mu[None], cov[None])
    xi = torch.tensor([0.3, -1.2], dtype=DT)
    i, o = [0, 1], [2, 3]
    c = gmm.condition(i, xi)
    Sii, Soi, Soo = cov[np.ix_(i, i)], cov[np.ix_(o, i)], cov[np.ix_(o, o)]
    m_ref = mu[o] + Soi @ np.linalg.solve(Sii, xi - mu[i])
    C_ref = Soo - Soi @ np.linalg.solve(Sii, Soi.T)
    torch.testing.assert_close(c.loc[0], torch.as_tensor(m_ref))
    torch.testing.assert_close(c.covariance_matrix[0], torch.as_tensor(C_ref))


def test_aleatoric_plus_epistemic_equals_full_scale():
    gen = torch.Generator().manual_seed(11)
    mix = random_t_mixture(gen, K=3, d=5, batch=(2,))
    x = torch.randn(7, 2, 2, generator=gen, dtype=DT)
    full = mix.condition([1, 4], x)
    al = mix.condition([1, 4], x, part="aleatoric")
    ep = mix.condition([1, 4], x, part="epistemic")
    assert full.batch_shape == (7, 2)
    torch.testing.assert_close(al.scale + ep.scale, full.scale, atol=1e-12, rtol=1e-10)
    torch.testing.assert_close(full.df, mix.df.expand(7, 2, 3) + 2)
    torch.testing.assert_close(al.loc, ep.loc)
    torch.testing.assert_close(al.weights, full.weights)


def test_epistemic_scale_grows_quadratically_and_is_floored_at_the_mean():
    gen = torch.Generator().manual_seed(12)
    mix = random_t_mixture(gen, K=1, d=3)
    m_i = mix.loc[0, :1]
    ep = mix.condition([0], torch.stack([m_i, m_i + 1.0, m_i + 2.0]), part="epistemic")
    tr = ep.scale.diagonal(dim1=-2, dim2=-1).sum(-1)[:, 0]
    assert torch.isfinite(ep.scale_tril).all() and tr[0] > 0 and tr[0] < 1e-10
    torch.testing.assert_close(tr[2] / tr[1], torch.tensor(4.0, dtype=DT))


def test_condition_is_differentiable_in_x():
    gen = torch.Generator().manual_seed(13)
    mix = random_t_mixture(gen, K=2, d=4)
    x = torch.randn(3, 2, generator=gen, dtype=DT, requires_grad=True)
    y = torch.randn(3, 2, generator=gen, dtype=DT)
    torch.autograd.gradcheck(lambda v: mix.condition([0, 2], v).log_prob(y), (x,))


def test_moment_match_covariance_monte_carlo():
    gen = torch.Generator().manual_seed(14)
    mix = random_t_mixture(gen, K=1, d=2, df_low=7.0)
    gm = mix.moment_match()
    draws = mix.sample((400_000,), generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(torch.cov(draws.T), gm.covariance_matrix[0], atol=0.05, rtol=0.05)


def test_moment_match_rejects_small_df():
    mix = StudentTMixture(
        torch.tensor([0.5, 0.5], dtype=DT),
        torch.tensor([2.0, 5.0], dtype=DT),
        torch.zeros(2, 3, dtype=DT),
        torch.eye(3, dtype=DT).expand(2, 3, 3),
    )
    with pytest.raises(ValueError, match="df > 2"):
        mix.moment_match()


# ------------------------------------------------------------------ bad input
def test_bad_input_messages():
    eye = torch.eye(2, dtype=DT).expand(2, 2, 2)
    loc = torch.zeros(2, 2, dtype=DT)
    df = torch.tensor([3.0, 4.0], dtype=DT)
    with pytest.raises(ValueError, match="weights"):
        StudentTMixture(torch.tensor([0.5, 0.6], dtype=DT), df, loc, eye)
    with pytest.raises(ValueError, match="df"):
        StudentTMixture(
            torch.tensor([0.5, 0.5], dtype=DT), torch.tensor([3.0, -1.0], dtype=DT), loc, eye
        )
    with pytest.raises(ValueError, match="loc"):
        StudentTMixture(
            torch.tensor([0.5, 0.5], dtype=DT), df, torch.full((2, 2), float("nan"), dtype=DT), eye
        )
    with pytest.raises(ValueError, match="scale_tril"):
        StudentTMixture(torch.tensor([0.5, 0.5], dtype=DT), df, loc, -eye)
    with pytest.raises(ValueError, match="scale_tril"):
        StudentTMixture(
            torch.tensor([0.5, 0.5], dtype=DT), df, loc, torch.eye(3, dtype=DT).expand(2, 3, 3)
        )
    with pytest.raises(ValueError, match="covariance_matrix"):
        GaussianMixture(
            torch.tensor([1.0], dtype=DT),
            torch.zeros(1, 2, dtype=DT),
            torch.tensor([[[1.0, 2.0], [2.0, 1.0]]], dtype=DT),
        )
    mix = StudentTMixture(
        torch.tensor([0.5, 0.5], dtype=DT),
        df,
        torch.zeros(2, 3, dtype=DT),
        torch.eye(3, dtype=DT).expand(2, 3, 3),
    )
    with pytest.raises(ValueError, match="idx"):
        mix.condition([0, 3], torch.zeros(2))
    with pytest.raises(ValueError, match="idx"):
        mix.condition([1, 1], torch.zeros(2))
    with pytest.raises(ValueError, match="at least one output"):
        mix.condition([0, 1, 2], torch.zeros(3))
    with pytest.raises(ValueError, match="x must have trailing dimension"):
        mix.condition([0], torch.zeros(2))
    with pytest.raises(ValueError, match="x contains"):
        mix.condition([0], torch.tensor([float("inf")]))
    with pytest.raises(ValueError, match="part"):
        mix.condition([0], torch.zeros(1), part="both")
    with pytest.raises(ValueError, match="split"):
        mix.moment_match().condition([0], torch.zeros(1), part="epistemic")


def test_public_names():
    assert tp.StudentTMixture is StudentTMixture and tp.MultivariateStudentT is MultivariateStudentT


@pytest.mark.parametrize("d", [3, 70, 301])
def test_scale_matrices_are_the_products_of_their_factors(d):
    """The scale formed from the Cholesky factor (blocked past 64 dims) equals ``L Lᵀ`` in numpy."""
    g = torch.Generator().manual_seed(d)
    a = torch.randn(2, d, d, generator=g, dtype=torch.float64)
    tril = torch.linalg.cholesky(a @ a.mT / d + torch.eye(d, dtype=torch.float64))
    dense = np.einsum("kij,klj->kil", tril.numpy(), tril.numpy())
    mix = StudentTMixture(
        torch.tensor([0.4, 0.6], dtype=torch.float64),
        torch.tensor([5.0, 7.0], dtype=torch.float64),
        torch.zeros(2, d, dtype=torch.float64),
        tril,
    )
    for scale in (mix.scale, mix.component_distribution.scale):
        reference = dense
        np.testing.assert_allclose(
            scale.numpy(), reference, rtol=0, atol=1e-13 * np.abs(dense).max()
        )
        assert torch.equal(scale, scale.mT)
