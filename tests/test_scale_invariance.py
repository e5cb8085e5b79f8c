"""The default priors follow the data's units: fitting ``c·X`` gives means ``× c`` and log densities
shifted by exactly ``−d log c`` (BayesianGMM and BayesianProMP), and they equal scikit-learn's
BayesianGaussianMixture given the same (data-scaled) priors."""

import math

import numpy as np
import pytest
import torch
from scipy.special import multigammaln
from sklearn.mixture import BayesianGaussianMixture

import torchpromp as tp
from torchpromp.bgmm import BayesianGMM
from torchpromp.promp import PAPER_MODEL

SCALES = [1e-3, 1e3]


def clusters(n_per=6, d=5, seed=0):
    rng = np.random.RandomState(seed)
    centres = rng.randn(3, d) * 4.0
    return np.concatenate([c + rng.randn(n_per, d) for c in centres]), rng.randn(4, d) * 3.0


def trajectories(n=8, n_steps=30, seed=0):
    """Two styles of 2-D movements (arch / dip) with small per-demo changes: (n, T, 2)."""
    rng = np.random.RandomState(seed)
    t = np.linspace(0, 1, n_steps)
    out = [
        np.stack([t, (1 if i % 2 else -1) * np.sin(np.pi * t)], -1) * (1 + 0.03 * rng.randn())
        + 0.03 * rng.randn(2)
        for i in range(n)
    ]
    return torch.as_tensor(np.stack(out))


@pytest.mark.parametrize("c", SCALES)
@pytest.mark.parametrize(
    "covariance_prior,shape",
    [
        (None, (6, 5)),
        ("diagonal", (6, 5)),
        ("empirical", (6, 5)),  # N = 18 > d
        (None, (3, 20)),
        ("diagonal", (3, 20)),  # N = 9 < d: the data covariance is singular
    ],
)
def test_bgmm_fit_of_scaled_data_is_the_scaled_fit(c, covariance_prior, shape):
    n_per, d = shape
    X, Y = clusters(n_per, d)
    kw = dict(n_components=3, covariance_prior=covariance_prior, random_state=0, tol=1e-8)
    a, b = BayesianGMM(**kw).fit(X), BayesianGMM(**kw).fit(c * X)
    assert a.n_iter_ == b.n_iter_ and np.array_equal(a.predict(X), b.predict(c * X))
    torch.testing.assert_close(b.means_, c * a.means_, rtol=1e-10, atol=1e-12 * c)
    torch.testing.assert_close(b.covariances_, c**2 * a.covariances_, rtol=1e-9, atol=1e-12 * c**2)
    torch.testing.assert_close(b.covariance_prior_, c**2 * a.covariance_prior_, rtol=1e-12, atol=0)
    torch.testing.assert_close(b.weights_, a.weights_, rtol=1e-10, atol=1e-12)
    shift = -d * math.log(c)
    pa, pb = a.predictive(), b.predictive()
    torch.testing.assert_close(
        pb.log_prob(torch.as_tensor(c * Y)),
        pa.log_prob(torch.as_tensor(Y)) + shift,
        rtol=1e-10,
        atol=1e-9,
    )
    np.testing.assert_allclose(
        b.score_samples(c * Y), a.score_samples(Y) + shift, rtol=1e-10, atol=1e-9
    )
    assert b.evidence_lower_bound_ == pytest.approx(
        a.evidence_lower_bound_ + len(X) * shift, rel=1e-10
    )


def test_paper_settings_are_not_scale_invariant():
    """The fixed 0.01·I prior and absolute reg_covar are in squared data units: the check above can fail."""
    X, Y = clusters(3, 20)
    kw = dict(n_components=3, covariance_prior=0.01, reg_covar=1e-6, random_state=0)
    a, b = BayesianGMM(**kw).fit(X), BayesianGMM(**kw).fit(1e-3 * X)
    shifted = a.predictive().log_prob(torch.as_tensor(Y)) - 20 * math.log(1e-3)
    assert (b.predictive().log_prob(torch.as_tensor(1e-3 * Y)) - shifted).abs().max() > 1.0


@pytest.mark.parametrize("c", [1e-3, 1.0, 1e3])
@pytest.mark.parametrize("covariance_prior", [None, "diagonal"])
def test_data_scaled_priors_equal_sklearn_given_the_same_priors(c, covariance_prior):
    X, Y = clusters(3, 20, seed=1)
    X, Y = c * X, c * Y
    ours = BayesianGMM(
        n_components=3, covariance_prior=covariance_prior, random_state=0, tol=1e-8
    ).fit(X)
    var = X.var(0, ddof=1)
    scale = var.mean()
    spherical = scale * np.eye(X.shape[1])  # the mean per-dimension variance
    prior = spherical if covariance_prior is None else np.diag(np.maximum(var, 1e-3 * scale))
    sk = BayesianGaussianMixture(
        n_components=3, covariance_prior=prior, reg_covar=1e-6 * scale, random_state=0, tol=1e-8
    ).fit(X)
    np.testing.assert_allclose(ours.covariance_prior_.numpy(), prior, rtol=1e-12)
    np.testing.assert_allclose(ours.mean_prior_.numpy(), sk.mean_prior_, rtol=1e-12)
    assert ours.n_iter_ == sk.n_iter_
    assert ours.lower_bound_ == pytest.approx(sk.lower_bound_, rel=1e-9)
    np.testing.assert_allclose(ours.means_.numpy(), sk.means_, rtol=1e-9, atol=1e-12 * c)
    np.testing.assert_allclose(ours.score_samples(Y), sk.score_samples(Y), rtol=1e-9)


@pytest.mark.parametrize("prior", [0.7, "spherical", "diagonal"])
def test_evidence_lower_bound_is_the_normal_wishart_marginal_likelihood_for_one_component(prior):
    """K = 1, Dirichlet distribution, reg_covar = 0: the VB bound is exact, log p(X) in closed form."""
    X = np.random.RandomState(0).randn(20, 3) * [2.0, 0.5, 1.0] + 1.0
    N, d = X.shape
    beta0 = 0.3
    model = BayesianGMM(
        1,
        weight_concentration_prior_type="dirichlet_distribution",
        reg_covar=0.0,
        covariance_prior=prior,
        mean_precision_prior=beta0,
    ).fit(X)
    var = X.var(0, ddof=1)
    L0 = {
        0.7: 0.7 * np.eye(d),
        "spherical": var.mean() * np.eye(d),
        "diagonal": np.diag(np.maximum(var, 1e-3 * var.mean())),
    }[prior]
    xbar, nu0 = X.mean(0), d
    beta, nu = beta0 + N, nu0 + N
    LN = L0 + (X - xbar).T @ (X - xbar)  # the mean prior is the data mean: no shift term
    ref = (
        -N * d / 2 * math.log(math.pi)
        + multigammaln(nu / 2, d)
        - multigammaln(nu0 / 2, d)
        + nu0 / 2 * np.linalg.slogdet(L0)[1]
        - nu / 2 * np.linalg.slogdet(LN)[1]
        + d / 2 * (math.log(beta0) - math.log(beta))
    )
    assert model.evidence_lower_bound_ == pytest.approx(ref, rel=1e-12)


@pytest.mark.parametrize("c", SCALES)
def test_promp_default_fit_follows_the_units(c):
    basis = tp.RBFBasis(n_basis=6, n_steps=30)
    traj = trajectories()
    a = tp.BayesianProMP(basis, blocks={"xy": 2}).fit(traj)
    b = tp.BayesianProMP(basis, blocks={"xy": 2}).fit(c * traj)
    assert a.n_components_ == b.n_components_ == 2
    d = a.weights_.shape[-1]
    torch.testing.assert_close(b.predictive_.loc, c * a.predictive_.loc, rtol=1e-10, atol=1e-12 * c)
    w = a.weights_[:3] + 0.01
    torch.testing.assert_close(
        b.predictive_.log_prob(c * w),
        a.predictive_.log_prob(w) - d * math.log(c),
        rtol=1e-10,
        atol=1e-8,
    )
    phase = torch.linspace(0, 1, 7, dtype=torch.float64)
    ma, mb = a.trajectory_moments(phase), b.trajectory_moments(phase)
    torch.testing.assert_close(mb.mean, c * ma.mean, rtol=1e-10, atol=1e-12 * c)
    torch.testing.assert_close(mb.std, c * ma.std, rtol=1e-9, atol=1e-12 * c)
    start, end = traj[0, 0], traj[0, -1]  # condition on demo 0's start and end: the same answer × c
    via_a = a.condition_on_via_points(
        [tp.ViaPoint("xy", start, phase=0.0), tp.ViaPoint("xy", end, phase=1.0)]
    )
    via_b = b.condition_on_via_points(
        [tp.ViaPoint("xy", c * start, phase=0.0), tp.ViaPoint("xy", c * end, phase=1.0)]
    )
    mid_a, mid_b = via_a.moments(phase), via_b.moments(phase)
    torch.testing.assert_close(mid_b.mean, c * mid_a.mean, rtol=1e-8, atol=1e-10 * c)
    # at the two exact via points the std is the square root of round-off: ~sqrt(eps) of the scale
    torch.testing.assert_close(mid_b.std, c * mid_a.std, rtol=1e-7, atol=1e-7 * c)


def test_paper_model_preset_gives_the_papers_priors_and_rule():
    basis = tp.RBFBasis(n_basis=4, n_steps=30)
    model = tp.BayesianProMP(basis, blocks={"xy": 2}, **PAPER_MODEL).fit(trajectories(n=4))
    assert model.n_components_ == 3  # paper_n_components(4)
    assert model.bgmm_.mean_precision_prior_ == 1e-4 and model.bgmm_.reg_covar == 1e-6
    torch.testing.assert_close(
        model.bgmm_.covariance_prior_, 0.01 * torch.eye(8, dtype=torch.float64)
    )


def test_evidence_lower_bound_survives_the_saved_state_and_is_unknown_from_sklearn():
    X, _ = clusters(3, 20)
    model = BayesianGMM(n_components=2, random_state=0).fit(X)
    back = BayesianGMM.from_state(*model.get_state())
    assert back.evidence_lower_bound_ == model.evidence_lower_bound_
    assert math.isfinite(model.evidence_lower_bound_)
    sk = BayesianGaussianMixture(n_components=2, random_state=0).fit(X)
    assert math.isnan(BayesianGMM.from_sklearn(sk).evidence_lower_bound_)
