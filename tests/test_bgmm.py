"""BayesianGMM against scikit-learn and an independent Bishop 10.81 predictive (scipy.stats)."""

import warnings

import numpy as np
import pytest
import torch
from scipy import stats
from scipy.special import logsumexp
from sklearn.exceptions import ConvergenceWarning, NotFittedError
from sklearn.mixture import BayesianGaussianMixture

from torchpromp.bgmm import BayesianGMM

PRIOR_TYPES = ["dirichlet_process", "dirichlet_distribution"]
#: sklearn's covariance prior and regulariser (ours default to the data's scale instead)
SKLEARN_DEFAULTS = dict(covariance_prior="empirical", reg_covar=1e-6)


def clusters(n_per=20, d=4, n_clusters=3, spread=8.0, seed=0):
    """Well-separated Gaussian clusters (a unique VB optimum) and held-out points near them."""
    rng = np.random.RandomState(seed)
    centres = rng.randn(n_clusters, d) * spread
    X = np.concatenate([c + rng.randn(n_per, d) for c in centres])
    held_out = np.concatenate([c + 1.5 * rng.randn(3, d) for c in centres])
    return X, held_out


def bishop_predictive_logpdf(model, Y):
    """Bishop 10.81 from sklearn's attributes, with scipy's multivariate t and explicit inverses."""
    d = model.means_.shape[1]
    terms = []
    for k in range(model.n_components):
        nu, beta = model.degrees_of_freedom_[k], model.mean_precision_[k]
        W = model.precisions_[k] / nu
        L = (nu + 1 - d) * beta / (1 + beta) * W
        t = stats.multivariate_t(model.means_[k], np.linalg.inv(L), df=nu + 1 - d)
        terms.append(np.log(model.weights_[k]) + t.logpdf(Y))
    return logsumexp(np.stack(terms), axis=0)


class FixedInitBGMM(BayesianGaussianMixture):
    """sklearn's estimator started from given responsibilities."""

    def _initialize_parameters(self, X, random_state, xp=None):
        self._initialize(X, self.resp0)


def assert_matches_sklearn(ours, sk, Y, rtol):
    ref = bishop_predictive_logpdf(sk, Y)
    np.testing.assert_allclose(
        ours.predictive().log_prob(torch.as_tensor(Y)).numpy(), ref, rtol=rtol
    )


# ----------------------------------------------------------------------------- parity with sklearn
@pytest.mark.parametrize("prior_type", PRIOR_TYPES)
@pytest.mark.parametrize("init_params", ["kmeans", "random", "k-means++", "random_from_data"])
def test_same_init_matches_sklearn(prior_type, init_params):
    X, Y = clusters()
    kw = dict(
        n_components=4,
        weight_concentration_prior_type=prior_type,
        init_params=init_params,
        random_state=3,
        tol=1e-6,
        max_iter=300,
    )
    sk = BayesianGaussianMixture(**kw).fit(X)
    ours = BayesianGMM(**kw, **SKLEARN_DEFAULTS).fit(X)
    assert ours.n_iter_ == sk.n_iter_ and ours.converged_ == sk.converged_
    np.testing.assert_allclose(ours.lower_bound_, sk.lower_bound_, rtol=1e-10)
    np.testing.assert_allclose(ours.lower_bounds_, sk.lower_bounds_, rtol=1e-10)
    np.testing.assert_allclose(ours.weights_.numpy(), sk.weights_, atol=1e-10)
    np.testing.assert_allclose(
        ours.precisions_cholesky_.numpy(), sk.precisions_cholesky_, atol=1e-9
    )
    np.testing.assert_allclose(ours.precisions_.numpy(), sk.precisions_, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(ours.covariances_.numpy(), sk.covariances_, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ours.score_samples(Y), sk.score_samples(Y), rtol=1e-9)
    np.testing.assert_allclose(ours.predict_proba(Y), sk.predict_proba(Y), atol=1e-9)
    assert ours.score(Y) == pytest.approx(sk.score(Y), rel=1e-9)
    np.testing.assert_array_equal(ours.predict(Y), sk.predict(Y))
    assert_matches_sklearn(ours, sk, Y, rtol=1e-6)


@pytest.mark.parametrize("cache_elements", [1, 200])
def test_components_taken_a_few_at_a_time_match_sklearn(monkeypatch, cache_elements):
    """The dense E- and M-steps split the components into cache-sized blocks (one and a few
    components per block here): the fit still equals sklearn's."""
    from torchpromp.bgmm import covariance

    monkeypatch.setattr(covariance, "CACHE_ELEMENTS", cache_elements)
    X, Y = clusters(n_per=10, d=2)  # 30 points: 60 elements per component
    assert len(covariance.component_blocks(5, X.size)) == (5 if cache_elements == 1 else 2)
    kw = dict(n_components=5, random_state=1, tol=1e-6, max_iter=300)
    sk = BayesianGaussianMixture(**kw).fit(X)
    ours = BayesianGMM(**kw, **SKLEARN_DEFAULTS).fit(X)
    assert ours.n_iter_ == sk.n_iter_
    np.testing.assert_allclose(ours.lower_bounds_, sk.lower_bounds_, rtol=1e-10)
    np.testing.assert_allclose(ours.covariances_.numpy(), sk.covariances_, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ours.score_samples(Y), sk.score_samples(Y), rtol=1e-9)


@pytest.mark.parametrize("prior_type", PRIOR_TYPES)
def test_given_responsibilities_low_rank_path_matches_sklearn(prior_type):
    # 12 points in 40-D with a c·I prior: the low-rank (Woodbury) path; soft initial responsibilities
    X, Y = clusters(n_per=4, d=40, n_clusters=3, spread=3.0, seed=1)
    resp0 = np.random.RandomState(0).dirichlet(np.ones(3), size=len(X))
    kw = dict(
        n_components=3,
        weight_concentration_prior_type=prior_type,
        mean_precision_prior=1e-4,
        tol=1e-8,
        max_iter=200,
    )
    sk = FixedInitBGMM(covariance_prior=0.01 * np.eye(40), **kw)
    sk.resp0 = resp0
    sk.fit(X)
    ours = BayesianGMM(covariance_prior=0.01, reg_covar=1e-6, **kw).fit(X, init_resp=resp0)
    assert ours._params["covariance"].kind == "low_rank"  # the low-rank representation was used
    assert ours.n_iter_ == sk.n_iter_
    np.testing.assert_allclose(ours.lower_bound_, sk.lower_bound_, rtol=1e-9)
    np.testing.assert_allclose(
        ours.precisions_cholesky_.numpy(), sk.precisions_cholesky_, rtol=1e-6, atol=1e-8
    )
    assert_matches_sklearn(ours, sk, Y, rtol=1e-6)


def test_own_initialisations_agree_with_sklearn():
    # different inits find the same partition; the Dirichlet-distribution prior makes the optimum
    # unique up to relabelling (the stick-breaking prior is not symmetric in the component order)
    X, Y = clusters(seed=2)
    kw = dict(
        n_components=3,
        tol=1e-8,
        max_iter=500,
        weight_concentration_prior_type="dirichlet_distribution",
    )
    sk = BayesianGaussianMixture(init_params="kmeans", random_state=0, **kw).fit(X)
    ours = BayesianGMM(
        init_params="k-means++", n_init=4, random_state=11, **kw, **SKLEARN_DEFAULTS
    ).fit(X)
    assert_matches_sklearn(ours, sk, Y, rtol=1e-3)


@pytest.mark.parametrize("prior_type", PRIOR_TYPES)
def test_from_sklearn_predictive_is_bishop_10_81(prior_type):
    X, Y = clusters(seed=3)
    sk = BayesianGaussianMixture(
        n_components=3, weight_concentration_prior_type=prior_type, random_state=0
    ).fit(X)
    ours = BayesianGMM.from_sklearn(sk)
    assert_matches_sklearn(ours, sk, Y, rtol=1e-10)
    np.testing.assert_allclose(ours.score_samples(Y), sk.score_samples(Y), rtol=1e-10)
    assert ours.predictive().df.tolist() == pytest.approx(
        list(sk.degrees_of_freedom_ + 1 - X.shape[1])
    )


def test_warm_start_continues_like_sklearn():
    X, Y = clusters(seed=4)
    X2 = np.concatenate([X, Y])
    kw = dict(n_components=3, random_state=0, warm_start=True, max_iter=2, tol=1e-10)
    sk, ours = BayesianGaussianMixture(**kw), BayesianGMM(**kw, **SKLEARN_DEFAULTS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for data in (X, X2, X2):
            sk.fit(data)
            ours.fit(data)
    np.testing.assert_allclose(ours.lower_bound_, sk.lower_bound_, rtol=1e-10)
    assert_matches_sklearn(ours, sk, Y, rtol=1e-8)


def test_n_init_keeps_the_best_bound_like_sklearn():
    X, Y = clusters(seed=5)
    kw = dict(n_components=4, n_init=3, init_params="random", random_state=0, max_iter=300)
    sk, ours = BayesianGaussianMixture(**kw).fit(X), BayesianGMM(**kw, **SKLEARN_DEFAULTS).fit(X)
    np.testing.assert_allclose(ours.lower_bound_, sk.lower_bound_, rtol=1e-10)
    assert_matches_sklearn(ours, sk, Y, rtol=1e-6)


def test_low_rank_and_dense_paths_agree():
    X, Y = clusters(n_per=5, d=40, seed=6)
    kw = dict(n_components=3, mean_precision_prior=1e-4, random_state=0)
    low = BayesianGMM(covariance_prior=0.01, **kw).fit(X)
    dense = BayesianGMM(covariance_prior=0.01 * np.eye(40), **kw).fit(X)
    assert (
        low._params["covariance"].kind == "low_rank" and dense._params["covariance"].kind == "dense"
    )
    torch.testing.assert_close(low.covariances_, dense.covariances_, rtol=1e-10, atol=1e-13)
    torch.testing.assert_close(
        low.predictive().log_prob(torch.as_tensor(Y)),
        dense.predictive().log_prob(torch.as_tensor(Y)),
        rtol=1e-10,
        atol=0,
    )
    assert low.lower_bound_ == pytest.approx(dense.lower_bound_, rel=1e-12)


# ----------------------------------------------------------------------------- batches
@pytest.mark.parametrize("prior_type", PRIOR_TYPES)
@pytest.mark.parametrize("shape,cov_prior", [((4, 6), None), ((6, 40), 0.01)])
def test_batched_fit_equals_one_by_one(prior_type, shape, cov_prior):
    n_per, d = shape
    data = np.stack([clusters(n_per=n_per, d=d, spread=4.0, seed=s)[0] for s in range(3)])
    kw = dict(
        n_components=3,
        weight_concentration_prior_type=prior_type,
        covariance_prior=cov_prior,
        random_state=0,
        tol=1e-6,
    )
    batched = BayesianGMM(**kw).fit(torch.as_tensor(data))
    assert (batched._params["covariance"].kind == "low_rank") == (
        cov_prior is not None
    )  # both W⁻¹ representations
    Y = torch.as_tensor(clusters(n_per=n_per, d=d, spread=4.0, seed=9)[1])
    pred = batched.predictive()
    assert pred.batch_shape == (3,) and batched.means_.shape == (3, 3, d)
    lp = pred.log_prob(Y[:, None])  # (n, 3)
    for b in range(3):
        single = BayesianGMM(**kw).fit(data[b])
        assert int(batched.n_iter_[b]) == single.n_iter_
        assert float(batched.lower_bound_[b]) == pytest.approx(single.lower_bound_, rel=1e-12)
        assert batched.lower_bounds_[b] == pytest.approx(single.lower_bounds_, rel=1e-12)
        for name in (
            "weights_",
            "means_",
            "covariances_",
            "degrees_of_freedom_",
            "mean_precision_",
        ):
            torch.testing.assert_close(
                getattr(batched, name)[b], getattr(single, name), rtol=1e-10, atol=1e-12
            )
        torch.testing.assert_close(lp[:, b], single.predictive().log_prob(Y), rtol=1e-10, atol=0)
        torch.testing.assert_close(
            batched.predict_proba(Y)[b], single.predict_proba(Y), rtol=0, atol=1e-10
        )


def test_batched_n_init_picks_the_best_per_data_set():
    data = np.stack([clusters(seed=s)[0] for s in range(3)])
    kw = dict(n_components=4, n_init=3, init_params="random", random_state=0, max_iter=300)
    batched = BayesianGMM(**kw, **SKLEARN_DEFAULTS).fit(data)
    for b in range(3):
        sk = BayesianGaussianMixture(**kw).fit(data[b])
        assert float(batched.lower_bound_[b]) == pytest.approx(sk.lower_bound_, rel=1e-10)
        np.testing.assert_allclose(batched.means_[b].numpy(), sk.means_, rtol=1e-8, atol=1e-10)
        # sklearn's inits one by one (one random stream, as its n_init loop uses it): the chosen
        # init is one of those reaching the best bound; where two inits tie to round-off, either
        stream = np.random.RandomState(0)
        inits = [
            BayesianGaussianMixture(**{**kw, "n_init": 1, "random_state": stream}).fit(data[b])
            for _ in range(3)
        ]
        best = max(m.lower_bound_ for m in inits)
        tied = {m.n_iter_ for m in inits if m.lower_bound_ >= best - 1e-10 * abs(best)}
        assert int(batched.n_iter_[b]) in tied and sk.n_iter_ in tied


# ----------------------------------------------------------------------------- degenerate data
@pytest.mark.parametrize("case", ["duplicates", "two_demos_300d", "constant_dims"])
def test_near_singular_data_stays_finite(case):
    rng = np.random.RandomState(0)
    if case == "duplicates":
        base = rng.randn(4, 60)
        X, K = np.concatenate([base, base, base[:2]]), 3
    elif case == "two_demos_300d":
        X, K = rng.randn(2, 300), 1
    else:
        X, K = rng.randn(12, 20), 2
        X[:, 5:15] = 0.5
    model = BayesianGMM(
        n_components=K, covariance_prior=0.01, mean_precision_prior=1e-4, random_state=0
    ).fit(X)
    pred = model.predictive()
    lp = pred.log_prob(torch.as_tensor(np.concatenate([X, X + 0.1])))
    assert torch.isfinite(lp).all() and np.isfinite(model.lower_bound_)
    assert torch.isfinite(model.precisions_cholesky_).all()
    assert (pred.df > 0).all()


def test_constant_dims_with_the_empirical_prior_stay_finite():
    X = np.random.RandomState(1).randn(15, 6)
    X[:, 2] = 3.0
    model = BayesianGMM(n_components=2, random_state=0).fit(X)
    assert torch.isfinite(model.predictive().log_prob(torch.as_tensor(X))).all()


def test_two_demos_predictive_df_is_three():
    # one component on N = 2 points: df = N + 1 = 3 (DESIGN §4: tiny components have df near 2)
    X = np.random.RandomState(2).randn(2, 300)
    model = BayesianGMM(n_components=1, covariance_prior=0.01, mean_precision_prior=1e-4).fit(X)
    assert float(model.predictive().df) == pytest.approx(3.0)


# ----------------------------------------------------------------------------- other API
def test_sample_is_deterministic_and_matches_the_mixture_mean():
    X, _ = clusters(seed=7)
    model = BayesianGMM(n_components=3, random_state=0).fit(
        torch.as_tensor(X)
    )  # tensor in, tensors out
    s1, y1 = model.sample(20000, random_state=5)
    s2, _ = model.sample(20000, random_state=5)
    assert torch.equal(s1, s2) and s1.shape == (20000, 4) and y1.shape == (20000,)
    assert bool((y1[1:] >= y1[:-1]).all())  # grouped by component, as sklearn
    expected = (model.weights_[:, None] * model.means_).sum(0)
    torch.testing.assert_close(s1.mean(0), expected, atol=0.15, rtol=0)


def test_state_round_trip_is_exact():
    X, Y = clusters(seed=8)
    for kw in (
        dict(covariance_prior=0.5),
        dict(),
        dict(weight_concentration_prior_type="dirichlet_distribution"),
    ):
        model = BayesianGMM(n_components=3, random_state=0, **kw).fit(X)
        config, tensors = model.get_state()
        copy = BayesianGMM.from_state(config, tensors)
        assert torch.equal(
            copy.predictive().log_prob(torch.as_tensor(Y)),
            model.predictive().log_prob(torch.as_tensor(Y)),
        )
        assert copy.lower_bounds_ == model.lower_bounds_ and copy.n_iter_ == model.n_iter_


def test_fit_predict_and_tensor_input():
    X, _ = clusters(seed=9)
    labels = BayesianGMM(n_components=3, random_state=0, **SKLEARN_DEFAULTS).fit_predict(
        torch.as_tensor(X)
    )
    sk = BayesianGaussianMixture(n_components=3, random_state=0).fit_predict(X)
    np.testing.assert_array_equal(labels.numpy(), sk)


def test_inputs_are_not_modified():
    X, _ = clusters(seed=10)
    Xt = torch.as_tensor(X.copy())
    BayesianGMM(n_components=3, random_state=0).fit(Xt)
    assert torch.equal(Xt, torch.as_tensor(X))


# ----------------------------------------------------------------------------- bad input
def test_not_fitted():
    with pytest.raises(NotFittedError):
        BayesianGMM().predictive()
    with pytest.raises(NotFittedError):
        BayesianGMM().means_


@pytest.mark.parametrize(
    "X,kw,match",
    [
        (np.zeros((1, 3)), {}, "1 sample"),
        (np.array([[0.0, 1.0], [np.nan, 2.0], [1.0, 1.0]]), {}, "X contains NaN"),
        (np.zeros(5), {}, "Expected 2D array, got 1D array"),
        (np.zeros((2, 2, 2, 2)), {}, r"X must have shape \(N, d\)"),
        (np.random.randn(5, 2), {"n_components": 0}, "n_components"),
        (np.random.randn(5, 2), {"n_components": 6}, "n_components"),
        (np.random.randn(5, 2), {"init_params": "spectral"}, "init_params"),
        (
            np.random.randn(5, 2),
            {"weight_concentration_prior_type": "pitman_yor"},
            "weight_concentration_prior_type",
        ),
        (np.random.randn(5, 2), {"degrees_of_freedom_prior": 0.5}, "degrees_of_freedom_prior"),
        (np.random.randn(5, 2), {"degrees_of_freedom_prior": np.inf}, "degrees_of_freedom_prior"),
        (np.random.randn(5, 2), {"degrees_of_freedom_prior": np.nan}, "degrees_of_freedom_prior"),
        (np.random.randn(5, 2), {"covariance_prior": -1.0}, "covariance_prior"),
        (np.random.randn(5, 2), {"covariance_prior": np.eye(3)}, "covariance_prior"),
        (np.random.randn(5, 2), {"mean_prior": np.zeros(3)}, "mean_prior"),
        (np.random.randn(5, 2), {"covariance_type": "diag"}, "covariance_type"),
    ],
)
def test_bad_input_names_the_argument(X, kw, match):
    with pytest.raises(ValueError, match=match):
        BayesianGMM(**kw).fit(X)


def test_bad_query_shape():
    model = BayesianGMM(n_components=2, random_state=0).fit(np.random.RandomState(0).randn(10, 3))
    with pytest.raises(
        ValueError, match="X has 2 features, but BayesianGMM is expecting 3 features"
    ):
        model.score_samples(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="init_resp"):
        BayesianGMM(n_components=2).fit(
            np.zeros((10, 3)) + np.arange(3), init_resp=np.ones((10, 2))
        )


def test_kmeans_initialisation_is_scikit_learns_and_refuses_non_finite_data():
    from sklearn.cluster import KMeans

    from torchpromp.bgmm.initialisation import initial_resp

    X, _ = clusters(seed=3)
    resp = initial_resp(X, 3, "kmeans", np.random.RandomState(5))
    labels = KMeans(n_clusters=3, n_init=1, random_state=np.random.RandomState(5)).fit(X).labels_
    np.testing.assert_array_equal(resp.argmax(1), labels)
    assert set(resp.sum(1)) == {1.0}
    X[4, 1] = np.nan
    with pytest.raises(ValueError, match="X contains NaN or infinite"):
        initial_resp(X, 3, "kmeans", np.random.RandomState(5))
