"""``condition_affine``: the Kalman form of a via point against an independent numpy/scipy closed form."""

import numpy as np
import pytest
import scipy.stats
import torch

import torchpromp as tp

F64 = torch.float64


def random_parts(d, K, seed):
    gen = torch.Generator().manual_seed(seed)
    loc = torch.randn(K, d, generator=gen, dtype=F64)
    F = torch.randn(K, d, d, generator=gen, dtype=F64)
    scale = F @ F.mT / d + 0.1 * torch.eye(d, dtype=F64)
    weights = torch.rand(K, generator=gen, dtype=F64) + 0.2
    return weights / weights.sum(), loc, scale


def reference(weights, locs, scales, dfs, A, b, y, noise):
    """Per-component conditioning on y = A x + b + ε in numpy (explicit inverse) and scipy densities.

    ``dfs`` None: Gaussian components. Returns (weights, locs, scales, dfs) of the conditional.
    """
    k = A.shape[0]
    out_w, out_m, out_s, out_df = [], [], [], []
    for j in range(len(weights)):
        m, S = locs[j], scales[j]
        G = A @ S @ A.T + noise * np.eye(k)
        gain = S @ A.T @ np.linalg.inv(G)
        r = y - A @ m - b
        delta = r @ np.linalg.inv(G) @ r
        C = S - gain @ A @ S
        out_m.append(m + gain @ r)
        if dfs is None:
            out_s.append(C)
            out_w.append(np.log(weights[j]) + scipy.stats.multivariate_normal(A @ m + b, G).logpdf(y))
        else:
            nu = dfs[j]
            out_s.append((nu + delta) / (nu + k) * C)
            out_df.append(nu + k)
            out_w.append(np.log(weights[j]) + scipy.stats.multivariate_t(A @ m + b, G, df=nu).logpdf(y))
    log_w = np.array(out_w)
    return np.exp(log_w - np.logaddexp.reduce(log_w)), np.array(out_m), np.array(out_s), out_df


def check_against_reference(cond, ref, query=()):
    w, m, s, df = ref
    np.testing.assert_allclose(cond.weights[query].numpy(), w, rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(cond.loc[query].numpy(), m, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(cond.scale[query].numpy(), s, rtol=1e-8, atol=1e-10)
    if df:
        np.testing.assert_allclose(cond.df[query].numpy(), df, rtol=1e-12)


@pytest.mark.parametrize("family", ["t", "gaussian"])
@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_matches_the_closed_form_for_a_batch_of_observations(family, noise):
    d, K, k = 7, 3, 2
    weights, loc, scale = random_parts(d, K, seed=1)
    dfs = torch.tensor([4.0, 7.5, 12.0], dtype=F64)
    if family == "t":
        mix = tp.StudentTMixture(weights, dfs, loc, torch.linalg.cholesky(scale))
    else:
        mix = tp.GaussianMixture(weights, loc, scale)
    gen = torch.Generator().manual_seed(2)
    A = torch.randn(k, d, generator=gen, dtype=F64)
    b = torch.randn(k, generator=gen, dtype=F64)
    y = torch.randn(5, k, generator=gen, dtype=F64) * 2
    cond = mix.condition_affine(A, y, b=b, noise=noise)
    assert cond.batch_shape == (5,) and cond.event_shape == (d,)
    for q in range(5):
        ref = reference(weights.numpy(), loc.numpy(), scale.numpy(), None if family == "gaussian" else dfs.numpy(),
                        A.numpy(), b.numpy(), y[q].numpy(), noise)
        check_against_reference(cond, ref, q)


@pytest.mark.parametrize("noise", [0.0, 0.1])
def test_a_conditioned_mixture_conditions_again_like_its_dense_form(noise):
    """On the factored scales of a conditional (a pending Schur factor and a per-query scalar)."""
    d, K = 8, 2
    weights, loc, scale = random_parts(d, K, seed=3)
    dfs = torch.tensor([5.0, 9.0], dtype=F64)
    mix = tp.StudentTMixture(weights, dfs, loc, torch.linalg.cholesky(scale))
    x = torch.tensor([[0.3, -1.0], [2.5, 0.4], [-3.0, 1.0]], dtype=F64)
    first = mix.condition([0, 5], x)                      # batch (3,), event 6
    gen = torch.Generator().manual_seed(4)
    A = torch.randn(2, 6, generator=gen, dtype=F64)
    y = torch.randn(3, 2, generator=gen, dtype=F64)
    cond = first.condition_affine(A, y, noise=noise)
    for q in range(3):
        ref = reference(first.weights[q].numpy(), first.loc[q].numpy(), first.scale[q].numpy(),
                        first.df[q].numpy(), A.numpy(), np.zeros(2), y[q].numpy(), noise)
        check_against_reference(cond, ref, q)


def test_gradients_in_the_observation_match_finite_differences():
    weights, loc, scale = random_parts(5, 2, seed=6)
    mix = tp.StudentTMixture(weights, torch.tensor([6.0, 3.0], dtype=F64), loc, torch.linalg.cholesky(scale))
    A = torch.randn(2, 5, generator=torch.Generator().manual_seed(7), dtype=F64)
    y = torch.tensor([[0.2, -0.4], [1.5, 0.3]], dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda v: mix.condition_affine(A, v, noise=0.01).mean, (y,))
    assert torch.autograd.gradcheck(lambda v: mix.condition_affine(A, v).mixture_covariance, (y,))


def test_a_via_point_agrees_with_movement_primitives():
    promp_module = pytest.importorskip("movement_primitives.promp")
    n_dims, n_weights = 2, 8
    d = n_dims * n_weights
    _, loc, scale = random_parts(d, 1, seed=8)
    peer = promp_module.ProMP(n_dims, n_weights)
    peer.from_weight_distribution(loc[0].numpy(), scale[0].numpy())
    psi = torch.tensor(peer._rbfs_1d_point(0.6, 1.0), dtype=F64)
    A = torch.block_diag(*[psi[None]] * n_dims)            # dimension-major weights, as movement_primitives
    y = np.array([0.3, -0.2])
    theirs = peer.condition_position(y, 1e-4 * np.eye(n_dims), t=0.6)
    ours = tp.GaussianMixture(torch.ones(1, dtype=F64), loc, scale).condition_affine(A, torch.tensor(y), noise=1e-4)
    np.testing.assert_allclose(ours.loc[0].numpy(), theirs.weight_mean, atol=1e-10)
    np.testing.assert_allclose(ours.scale[0].numpy(), theirs.weight_cov, atol=1e-10)


def test_bad_inputs_are_named():
    weights, loc, scale = random_parts(4, 2, seed=9)
    mix = tp.GaussianMixture(weights, loc, scale)
    A = torch.ones(1, 4, dtype=F64)
    with pytest.raises(ValueError, match="A must have shape"):
        mix.condition_affine(torch.ones(1, 3, dtype=F64), torch.zeros(1))
    with pytest.raises(ValueError, match="y must have trailing dimension k=1"):
        mix.condition_affine(A, torch.zeros(2))
    with pytest.raises(ValueError, match="b must have shape"):
        mix.condition_affine(A, torch.zeros(1), b=torch.zeros(2))
    with pytest.raises(ValueError, match="noise must be a finite variance"):
        mix.condition_affine(A, torch.zeros(1), noise=-1.0)
    with pytest.raises(ValueError, match="y"):
        mix.condition_affine(A, torch.tensor([float("nan")]))
    with pytest.raises(ValueError, match="full row rank or noise > 0"):
        mix.condition_affine(torch.ones(2, 4, dtype=F64), torch.zeros(2))


@pytest.mark.parametrize("family", ["t", "gaussian"])
@pytest.mark.parametrize("noise", [0.0, 0.05])
@pytest.mark.parametrize("y_shape", [(2,), (1, 2), (1, 1, 2)])
@pytest.mark.parametrize("K", [1, 3])
def test_one_observation_of_an_unbatched_mixture_matches_the_closed_form(family, noise, y_shape, K):
    """The single-observation paths (one triangular solve, locations formed directly; one
    component: in matrices, its weight not computed)."""
    d = 6
    weights, loc, scale = random_parts(d, K, seed=11)
    dfs = torch.tensor([3.0, 6.5, 20.0], dtype=F64)[:K]
    mix = (tp.StudentTMixture(weights, dfs, loc, torch.linalg.cholesky(scale)) if family == "t"
           else tp.GaussianMixture(weights, loc, scale))
    gen = torch.Generator().manual_seed(12)
    A = torch.randn(2, d, generator=gen, dtype=F64)
    b = torch.randn(2, generator=gen, dtype=F64)
    y = torch.randn(y_shape, generator=gen, dtype=F64) * 3
    cond = mix.condition_affine(A, y, b=b, noise=noise)
    assert cond.batch_shape == y_shape[:-1] and cond.event_shape == (d,)
    ref = reference(weights.numpy(), loc.numpy(), scale.numpy(), None if family == "gaussian" else dfs.numpy(),
                    A.numpy(), b.numpy(), y.reshape(2).numpy(), noise)
    check_against_reference(cond, ref, (0,) * (len(y_shape) - 1))
    w, m, _, _ = ref
    np.testing.assert_allclose(cond.mean.reshape(d).numpy(), w @ m, rtol=1e-9, atol=1e-10)


def test_one_observation_of_a_factored_conditional_matches_its_dense_form():
    """An unbatched conditional (per-component scalar times a pending Schur factor), with noise."""
    d, K = 8, 2
    weights, loc, scale = random_parts(d, K, seed=13)
    mix = tp.StudentTMixture(weights, torch.tensor([5.0, 9.0], dtype=F64), loc, torch.linalg.cholesky(scale))
    first = mix.condition([0, 5], torch.tensor([0.4, -1.2], dtype=F64))     # batch (), event 6
    A = torch.randn(2, 6, generator=torch.Generator().manual_seed(14), dtype=F64)
    y = torch.tensor([0.7, -0.3], dtype=F64)
    cond = first.condition_affine(A, y, noise=0.1)
    ref = reference(first.weights.numpy(), first.loc.numpy(), first.scale.numpy(), first.df.numpy(),
                    A.numpy(), np.zeros(2), y.numpy(), 0.1)
    check_against_reference(cond, ref)


@pytest.mark.parametrize("family", ["t", "gaussian"])
@pytest.mark.parametrize("K", [1, 2])
def test_one_far_observation_gives_what_a_batch_of_it_gives(family, K):
    """δ overflows at y = 1e200: the single paths hand over to the general path's rescaled whitening."""
    d = 5
    weights, loc, scale = random_parts(d, K, seed=15)
    dfs = torch.tensor([4.0, 8.0], dtype=F64)[:K]
    mix = (tp.StudentTMixture(weights, dfs, loc, torch.linalg.cholesky(scale))
           if family == "t" else tp.GaussianMixture(weights, loc, scale))
    A = torch.randn(1, d, generator=torch.Generator().manual_seed(16), dtype=F64)
    y = torch.tensor([1e200], dtype=F64)
    one, batch = mix.condition_affine(A, y), mix.condition_affine(A, y.expand(2, 1))
    assert torch.isfinite(one.weights).all() and torch.isfinite(one.loc).all()
    torch.testing.assert_close(one.weights, batch.weights[0], rtol=1e-12, atol=0.0)
    torch.testing.assert_close(one.loc, batch.loc[0], rtol=1e-12, atol=0.0)


@pytest.mark.parametrize("K", [1, 2])
def test_gradients_of_one_observation_match_finite_differences(K):
    weights, loc, scale = random_parts(5, K, seed=17)
    mix = tp.StudentTMixture(weights, torch.tensor([6.0, 3.0], dtype=F64)[:K], loc, torch.linalg.cholesky(scale))
    A = torch.randn(2, 5, generator=torch.Generator().manual_seed(18), dtype=F64, requires_grad=True)
    y = torch.tensor([0.2, -0.4], dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, v: mix.condition_affine(a, v, noise=0.01).mean, (A, y))
    assert torch.autograd.gradcheck(lambda a, v: mix.condition_affine(a, v).mixture_covariance, (A, y))


@pytest.mark.parametrize("K", [1, 2])
def test_one_observation_meets_the_general_paths_errors(K):
    """The single paths check their results instead of their arguments: every bad input still
    gets the general path's error, which names the argument or the matrix."""
    weights, loc, scale = random_parts(4, K, seed=19)
    mix = tp.GaussianMixture(weights, loc, scale)
    A = torch.randn(2, 4, generator=torch.Generator().manual_seed(20), dtype=F64)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="y contains 1 NaN or infinite"):
            mix.condition_affine(A, torch.tensor([0.0, bad], dtype=F64))
        with pytest.raises(ValueError, match="A contains 1 NaN or infinite"):
            mix.condition_affine(A.index_put((torch.tensor(1), torch.tensor(2)), torch.tensor(bad, dtype=F64)),
                                 torch.zeros(2, dtype=F64), noise=0.1)
        with pytest.raises(ValueError, match="b contains 1 NaN or infinite"):
            mix.condition_affine(A, torch.zeros(2, dtype=F64), b=torch.tensor([bad, 0.0], dtype=F64))
    # rows equal up to 1e-9: A S Aᵀ is singular up to round-off, exactly as with a batch of observations
    close = torch.stack([A[0], A[0] + 1e-9 * A[1]])
    for y in (torch.zeros(2, dtype=F64), torch.zeros(3, 2, dtype=F64)):
        with pytest.raises(ValueError, match="full row rank or noise > 0"):
            mix.condition_affine(close, y)
    # the same rows with a variance are fine, on both paths alike
    one, batch = mix.condition_affine(close, torch.ones(2, dtype=F64), noise=1e-3), \
        mix.condition_affine(close, torch.ones(3, 2, dtype=F64), noise=1e-3)
    torch.testing.assert_close(one.mean, batch.mean[0], rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("K", [1, 3])
def test_one_observation_takes_the_short_path_and_a_batch_the_general_one(K, monkeypatch):
    """The single-observation paths must not hand over on ordinary inputs (they would only add
    work): with the general path disabled, one observation still conditions, a batch does not."""
    from torchpromp.distributions.mixture import _Mixture

    weights, loc, scale = random_parts(5, K, seed=21)
    mix = tp.GaussianMixture(weights, loc, scale)
    A = torch.randn(2, 5, generator=torch.Generator().manual_seed(22), dtype=F64)
    expected = mix.condition_affine(A, torch.ones(3, 2, dtype=F64), noise=1e-4).mean[0]

    def general_path(*args, **kwargs):
        raise AssertionError("the general path ran")

    monkeypatch.setattr(_Mixture, "_conditioned", general_path)
    for y in (torch.ones(2, dtype=F64), torch.ones(1, 2, dtype=F64)):
        torch.testing.assert_close(mix.condition_affine(A, y, noise=1e-4).mean.reshape(5), expected,
                                   rtol=1e-12, atol=1e-14)
    with pytest.raises(AssertionError, match="general path"):
        mix.condition_affine(A, torch.ones(3, 2, dtype=F64), noise=1e-4)


def test_pivots_trusted_judges_as_cholesky_failed():
    """The host-number pivot test of the single-observation path decides as the tensor test that
    ``safe_cholesky`` uses, on well-conditioned, near-singular (up to round-off) and indefinite
    matrices."""
    from torchpromp._validation import cholesky_failed, pivots_trusted

    gen = torch.Generator().manual_seed(0)
    F = torch.randn(60, 4, 4, generator=gen, dtype=torch.float64)
    spd = F @ F.mT + 0.1 * torch.eye(4, dtype=torch.float64)
    rows = torch.randn(20, 3, 4, generator=gen, dtype=torch.float64)
    near = torch.cat([rows, rows[:, :1] + 1e-9 * rows[:, 1:2]], 1)       # a 4th row ~ the 1st
    near = near @ near.mT
    indefinite = spd - 50.0 * torch.eye(4, dtype=torch.float64)
    cases = torch.cat([spd, near, indefinite])
    factor, info = torch.linalg.cholesky_ex(cases)
    failed = cholesky_failed(cases, factor, info)
    for i in range(cases.shape[0]):
        trusted = int(info[i]) == 0 and pivots_trusted(factor[i].diagonal().tolist(),
                                                       cases[i].diagonal().tolist())
        assert trusted == (not bool(failed[i]))
    assert not failed[:60].any() and failed[60:].all()   # the cases are what they claim to be
