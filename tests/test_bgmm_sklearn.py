"""BayesianGMM as a scikit-learn estimator: check_estimator, clone / Pipeline / GridSearchCV, the
type of its results, parameter errors, lazy import, and devices."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch
from sklearn.base import clone
from sklearn.mixture import BayesianGaussianMixture
from sklearn.model_selection import GridSearchCV, KFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

import torchpromp as tp
from torchpromp.bgmm import BayesianGMM


def blobs(n_per=20, d=3, seed=0):
    rng = np.random.RandomState(seed)
    return np.concatenate([c + rng.randn(n_per, d) for c in rng.randn(3, d) * 6.0])


def run_python(code: str, env: dict | None = None) -> str:
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, **(env or {})},
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_check_estimator_passes_every_check_with_none_skipped():
    # SCIPY_ARRAY_API=1 (read by scipy at import) lets the array-API input check run, not skip
    out = run_python(
        """
        from sklearn.utils.estimator_checks import check_estimator
        from torchpromp.bgmm import BayesianGMM
        res = check_estimator(BayesianGMM(), on_fail=None)
        for r in res:
            if r["status"] != "passed":
                print("NOT PASSED", r["check_name"], r["status"], repr(r["exception"])[:300])
        print("n_checks", len(res))
    """,
        env={"SCIPY_ARRAY_API": "1", "OMP_NUM_THREADS": "1"},
    )
    assert "NOT PASSED" not in out, out
    assert int(out.split("n_checks")[-1]) >= 40


def test_import_torchpromp_does_not_import_sklearn():
    out = run_python("""
        import sys, torchpromp as tp
        print(sorted(m for m in sys.modules if m.split(".")[0] == "sklearn"))
        tp.BayesianGMM, tp.BayesianProMP
        print("sklearn" in sys.modules)
    """)
    first, second = out.strip().splitlines()
    assert first == "[]" and second == "True"


def test_clone_and_pipeline():
    X = blobs()
    model = BayesianGMM(n_components=3, random_state=0, covariance_prior=np.eye(3))
    twin = clone(model)
    assert (
        twin is not model
        and twin.get_params()["n_components"] == 3
        and not hasattr(twin, "n_features_in_")
    )
    pipe = make_pipeline(
        StandardScaler(),
        BayesianGMM(n_components=3, random_state=0, covariance_prior="empirical", reg_covar=1e-6),
    ).fit(X)
    Z = StandardScaler().fit(X).transform(X)
    sk = BayesianGaussianMixture(n_components=3, random_state=0).fit(Z)
    assert pipe.score(X) == pytest.approx(sk.score(Z), rel=1e-9)
    np.testing.assert_array_equal(pipe.predict(X), sk.predict(Z))


def test_grid_search_over_n_components_equals_sklearn_cross_validation():
    X = blobs(n_per=15, d=2, seed=1)
    cv = KFold(3, shuffle=True, random_state=0)
    grid = {"n_components": [1, 2, 3, 4]}
    ours = GridSearchCV(
        BayesianGMM(random_state=0, tol=1e-6, covariance_prior="empirical", reg_covar=1e-6),
        grid,
        cv=cv,
    ).fit(X)
    ref = GridSearchCV(BayesianGaussianMixture(random_state=0, tol=1e-6), grid, cv=cv).fit(X)
    np.testing.assert_allclose(
        ours.cv_results_["mean_test_score"], ref.cv_results_["mean_test_score"], rtol=1e-8
    )
    assert ours.best_params_ == ref.best_params_
    assert (
        isinstance(ours.best_estimator_, BayesianGMM) and ours.best_estimator_.n_features_in_ == 2
    )


@pytest.mark.parametrize("batched", [False, True])
def test_results_are_numpy_for_numpy_and_tensors_for_tensors(batched):
    X = np.stack([blobs(seed=s) for s in range(2)]) if batched else blobs()
    Xt = torch.as_tensor(X)
    on_numpy = BayesianGMM(n_components=3, random_state=0).fit(X)
    on_torch = BayesianGMM(n_components=3, random_state=0).fit(Xt)
    for name in ("predict", "predict_proba", "score_samples"):
        a, b = getattr(on_numpy, name)(X), getattr(on_torch, name)(Xt)
        assert isinstance(a, np.ndarray) and isinstance(b, torch.Tensor), name
        np.testing.assert_array_equal(a, b.numpy())
        assert isinstance(getattr(on_torch, name)(X), np.ndarray)  # the query decides
    assert on_numpy.predict(X).dtype == np.int64
    labels_np = BayesianGMM(n_components=3, random_state=0).fit_predict(X)
    labels_t = BayesianGMM(n_components=3, random_state=0).fit_predict(Xt)
    assert isinstance(labels_np, np.ndarray) and isinstance(labels_t, torch.Tensor)
    np.testing.assert_array_equal(labels_np, labels_t.numpy())
    s_np, y_np = on_numpy.sample(5, random_state=1)
    s_t, _ = on_torch.sample(5, random_state=1)
    assert (
        isinstance(s_np, np.ndarray)
        and isinstance(y_np, np.ndarray)
        and isinstance(s_t, torch.Tensor)
    )
    np.testing.assert_array_equal(s_np, s_t.numpy())
    score = on_numpy.score(X)
    if batched:
        assert isinstance(score, np.ndarray) and score.shape == (2,)
        assert isinstance(on_torch.score(Xt), torch.Tensor)
    else:
        assert isinstance(score, float) and isinstance(on_torch.score(Xt), float)
    assert on_numpy.n_features_in_ == on_torch.n_features_in_ == 3
    assert isinstance(on_numpy.means_, torch.Tensor)  # fitted attributes stay tensors


def test_requires_grad_input_is_fitted_as_data():
    X = torch.as_tensor(blobs())
    Xg = X.clone().requires_grad_(True)
    model = BayesianGMM(n_components=3, random_state=0).fit(Xg)
    ref = BayesianGMM(n_components=3, random_state=0).fit(X)
    assert torch.equal(model.means_, ref.means_) and not model.means_.requires_grad
    out = model.score_samples(Xg)
    assert torch.equal(out, ref.score_samples(X)) and not out.requires_grad
    assert torch.equal(BayesianGMM(n_components=3, random_state=0).fit_predict(Xg), ref.predict(X))


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"covariance_type": "diag"}, "covariance_type"),
        ({"verbose_interval": 0}, "verbose_interval"),
        ({"random_state": "abc"}, "random_state"),
        ({"n_components": True}, "n_components"),
        ({"tol": np.inf}, "tol"),
        ({"max_iter": -1}, "max_iter"),
    ],
)
def test_bad_parameters_raise_a_value_error_naming_them(kw, match):
    with pytest.raises(ValueError, match=match):
        BayesianGMM(**kw).fit(blobs())


def test_parameters_changed_after_a_fit_are_checked_again():
    model = BayesianGMM(n_components=2, random_state=0).fit(blobs())
    model.set_params(verbose_interval=0)
    with pytest.raises(ValueError, match="verbose_interval"):
        model.fit(blobs())
    model.set_params(verbose_interval=10, random_state="abc")
    with pytest.raises(ValueError, match="random_state"):
        model.fit(blobs())


def test_sparse_and_complex_tensors_are_refused_like_sklearn():
    X = torch.as_tensor(blobs())
    with pytest.raises(TypeError, match="Sparse data"):
        BayesianGMM().fit(X.to_sparse())
    with pytest.raises(ValueError, match="Complex data not supported"):
        BayesianGMM().fit(X.to(torch.complex128))


def test_one_sample_message_names_n_samples():
    with pytest.raises(ValueError, match="n_samples = 1"):
        BayesianGMM().fit(torch.zeros(1, 3, dtype=torch.float64))


# ----------------------------------------------------------------------------- devices and dtypes
def test_to_float32_matches_float64_to_single_precision():
    X = torch.as_tensor(blobs())
    model = BayesianGMM(n_components=3, random_state=0).fit(X)
    ref = model.predictive().log_prob(X)
    ref_scores = model.score_samples(X)
    assert model.to(dtype=torch.float32) is model
    assert model.means_.dtype == torch.float32 and model.covariances_.dtype == torch.float32
    out = model.predictive().log_prob(X.float())
    assert out.dtype == torch.float32
    torch.testing.assert_close(out.double(), ref, rtol=1e-5, atol=1e-4)
    torch.testing.assert_close(model.score_samples(X).double(), ref_scores, rtol=1e-5, atol=1e-4)


def test_promp_to_float32_keeps_the_policy():
    basis = tp.RBFBasis(n_basis=5, n_steps=50)
    t = torch.linspace(0, 1, 50, dtype=torch.float64)
    demos = torch.stack(
        [torch.stack([a * t, t**2, a * t + 1], -1) for a in (0.5, 1.0, 1.5, 2.0, 2.5)]
    )
    model = tp.BayesianProMP(basis, blocks={"robot": 1, "object": 2}).fit(demos)
    goals = torch.tensor([[1.2, 1.0], [2.0, 1.0]], dtype=torch.float64)
    ref = model.goal_policy(goals, tp.Goal("object", (0, 1)), "robot")
    assert model.to(dtype=torch.float32) is model and model.basis.dtype == torch.float32
    assert basis.dtype == torch.float64  # the caller's basis is not modified
    out = model.goal_policy(goals.float(), tp.Goal("object", (0, 1)), "robot")
    assert out.dtype == torch.float32
    torch.testing.assert_close(out.double(), ref, rtol=1e-4, atol=1e-4)


def test_bad_devices_and_dtypes_are_clear_errors():
    model = BayesianGMM(n_components=2, random_state=0).fit(blobs())
    with pytest.raises(ValueError, match="device"):
        model.to("no-such-device")
    with pytest.raises(TypeError, match="dtype"):
        model.to(dtype=torch.int64)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error raised without CUDA")
def test_cuda_without_cuda_is_a_clear_error():
    model = BayesianGMM(n_components=2, random_state=0).fit(blobs())
    with pytest.raises(ValueError, match="CUDA"):
        model.to("cuda")
    with pytest.raises(ValueError, match="CUDA"):
        tp.RBFBasis(5, 50, device="cuda")
    promp = tp.BayesianProMP(tp.RBFBasis(5, 50), blocks={"robot": 1})
    with pytest.raises(ValueError, match="CUDA"):
        promp.to("cuda")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
@pytest.mark.parametrize("cov_prior", [None, 0.01])
def test_batched_fit_on_cuda_equals_cpu(cov_prior):
    d = 3 if cov_prior is None else 40
    data = torch.as_tensor(np.stack([blobs(n_per=5, d=d, seed=s) for s in range(4)]))
    kw = {
        "n_components": 3,
        "random_state": 0,
        "covariance_prior": cov_prior,
        "mean_precision_prior": 1e-2,
    }
    cpu = BayesianGMM(**kw).fit(data)
    gpu = BayesianGMM(**kw).fit(data.cuda())
    assert gpu.means_.is_cuda
    torch.testing.assert_close(gpu.means_.cpu(), cpu.means_, rtol=1e-9, atol=1e-10)
    Y = data[:, :3]  # (B, n, d): per-data-set queries
    torch.testing.assert_close(
        gpu.predictive().log_prob(Y.transpose(0, 1).cuda()).cpu(),
        cpu.predictive().log_prob(Y.transpose(0, 1)),
        rtol=1e-8,
        atol=1e-8,
    )
    moved = BayesianGMM(**kw).fit(data).to("cuda")
    torch.testing.assert_close(
        moved.score_samples(Y.cuda()).cpu(), cpu.score_samples(Y), rtol=1e-9, atol=1e-9
    )
