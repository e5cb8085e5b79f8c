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

    ``noise``: a variance or one per row; ``dfs`` None: Gaussian components. Returns (weights, locs, scales, dfs) of the conditional.
    """
    k = A.shape[0]
    out_w, out_m, out_s, out_df = [], [], [], []
    for j in range(len(weights)):
        m, S = locs[j], scales[j]
        G = A @ S @ A.T + np.diag(np.broadcast_to(noise, (k,)))
        gain = S @ A.T @ np.linalg.inv(G)
        r = y - A @ m - b
        delta = r @ np.linalg.inv(G) @ r
        C = S - gain @ A @ S
        out_m.append(m + gain @ r)
        if dfs is None:
            out_s.append(C)
            out_w.append(
                np.log(weights[j]) + scipy.stats.multivariate_normal(A @ m + b, G).logpdf(y)
            )
        else:
            nu = dfs[j]
            out_s.append((nu + delta) / (nu + k) * C)
            out_df.append(nu + k)
            out_w.append(
                np.log(weights[j]) + scipy.stats.multivariate_t(A @ m + b, G, df=nu).logpdf(y)
            )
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
@pytest.mark.parametrize("noise", [0.0, 0.05, "per row"])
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
    if noise == "per row":  # one exact row, one with a variance
        noise = torch.tensor([0.0, 0.3], dtype=F64)
    cond = mix.condition_affine(A, y, b=b, noise=noise)
    assert cond.batch_shape == (5,) and cond.event_shape == (d,)
    for q in range(5):
        ref = reference(
            weights.numpy(),
            loc.numpy(),
            scale.numpy(),
            None if family == "gaussian" else dfs.numpy(),
            A.numpy(),
            b.numpy(),
            y[q].numpy(),
            np.asarray(noise),
        )
        check_against_reference(cond, ref, q)


@pytest.mark.parametrize("noise", [0.0, 0.1])
def test_a_conditioned_mixture_conditions_again_like_its_dense_form(noise):
    """On the factored scales of a conditional (a pending Schur factor and a per-query scalar)."""
    d, K = 8, 2
    weights, loc, scale = random_parts(d, K, seed=3)
    dfs = torch.tensor([5.0, 9.0], dtype=F64)
    mix = tp.StudentTMixture(weights, dfs, loc, torch.linalg.cholesky(scale))
    x = torch.tensor([[0.3, -1.0], [2.5, 0.4], [-3.0, 1.0]], dtype=F64)
    first = mix.condition([0, 5], x)  # batch (3,), event 6
    gen = torch.Generator().manual_seed(4)
    A = torch.randn(2, 6, generator=gen, dtype=F64)
    y = torch.randn(3, 2, generator=gen, dtype=F64)
    cond = first.condition_affine(A, y, noise=noise)
    for q in range(3):
        ref = reference(
            first.weights[q].numpy(),
            first.loc[q].numpy(),
            first.scale[q].numpy(),
            first.df[q].numpy(),
            A.numpy(),
            np.zeros(2),
            y[q].numpy(),
            noise,
        )
        check_against_reference(cond, ref, q)


def test_gradients_in_the_observation_match_finite_differences():
    weights, loc, scale = random_parts(5, 2, seed=6)
    mix = tp.StudentTMixture(
        weights, torch.tensor([6.0, 3.0], dtype=F64), loc, torch.linalg.cholesky(scale)
    )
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
    A = torch.block_diag(*[psi[None]] * n_dims)  # dimension-major weights, as movement_primitives
    y = np.array([0.3, -0.2])
    theirs = peer.condition_position(y, 1e-4 * np.eye(n_dims), t=0.6)
    ours = tp.GaussianMixture(torch.ones(1, dtype=F64), loc, scale).condition_affine(
        A, torch.tensor(y), noise=1e-4
    )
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
    with pytest.raises(ValueError, match="noise must hold finite variances"):
        mix.condition_affine(
            torch.ones(2, 4, dtype=F64), torch.zeros(2), noise=torch.tensor([0.1, -1.0])
        )
    with pytest.raises(ValueError, match=r"one variance per row"):
        mix.condition_affine(A, torch.zeros(1), noise=torch.tensor([0.1, 0.2]))
    with pytest.raises(ValueError, match="y"):
        mix.condition_affine(A, torch.tensor([float("nan")]))
    with pytest.raises(ValueError, match="full row rank or noise > 0"):
        mix.condition_affine(torch.ones(2, 4, dtype=F64), torch.zeros(2))


@pytest.mark.parametrize("family", ["t", "gaussian"])
@pytest.mark.parametrize("noise", [0.0, 0.05])
@pytest.mark.parametrize("y_shape", [(2,), (1, 2), (1, 1, 2)])
@pytest.mark.parametrize("K", [1, 3])
def test_one_observation_of_an_unbatched_mixture_matches_the_closed_form(family, noise, y_shape, K):
    """One observation of a mixture without batch dimensions (a ProMP and one via-point value),
    in the shapes a user passes it."""
    d = 6
    weights, loc, scale = random_parts(d, K, seed=11)
    dfs = torch.tensor([3.0, 6.5, 20.0], dtype=F64)[:K]
    mix = (
        tp.StudentTMixture(weights, dfs, loc, torch.linalg.cholesky(scale))
        if family == "t"
        else tp.GaussianMixture(weights, loc, scale)
    )
    gen = torch.Generator().manual_seed(12)
    A = torch.randn(2, d, generator=gen, dtype=F64)
    b = torch.randn(2, generator=gen, dtype=F64)
    y = torch.randn(y_shape, generator=gen, dtype=F64) * 3
    cond = mix.condition_affine(A, y, b=b, noise=noise)
    assert cond.batch_shape == y_shape[:-1] and cond.event_shape == (d,)
    ref = reference(
        weights.numpy(),
        loc.numpy(),
        scale.numpy(),
        None if family == "gaussian" else dfs.numpy(),
        A.numpy(),
        b.numpy(),
        y.reshape(2).numpy(),
        noise,
    )
    check_against_reference(cond, ref, (0,) * (len(y_shape) - 1))
    w, m, _, _ = ref
    np.testing.assert_allclose(cond.mean.reshape(d).numpy(), w @ m, rtol=1e-9, atol=1e-10)


def test_one_observation_of_a_factored_conditional_matches_its_dense_form():
    """An unbatched conditional (per-component scalar times a pending Schur factor), with noise."""
    d, K = 8, 2
    weights, loc, scale = random_parts(d, K, seed=13)
    mix = tp.StudentTMixture(
        weights, torch.tensor([5.0, 9.0], dtype=F64), loc, torch.linalg.cholesky(scale)
    )
    first = mix.condition([0, 5], torch.tensor([0.4, -1.2], dtype=F64))  # batch (), event 6
    A = torch.randn(2, 6, generator=torch.Generator().manual_seed(14), dtype=F64)
    y = torch.tensor([0.7, -0.3], dtype=F64)
    cond = first.condition_affine(A, y, noise=0.1)
    ref = reference(
        first.weights.numpy(),
        first.loc.numpy(),
        first.scale.numpy(),
        first.df.numpy(),
        A.numpy(),
        np.zeros(2),
        y.numpy(),
        0.1,
    )
    check_against_reference(cond, ref)


@pytest.mark.parametrize("family", ["t", "gaussian"])
@pytest.mark.parametrize("K", [1, 2])
def test_one_far_observation_gives_what_a_batch_of_it_gives(family, K):
    """δ overflows at y = 1e200: the rescaled whitening keeps one observation and a batch of it
    finite and equal."""
    d = 5
    weights, loc, scale = random_parts(d, K, seed=15)
    dfs = torch.tensor([4.0, 8.0], dtype=F64)[:K]
    mix = (
        tp.StudentTMixture(weights, dfs, loc, torch.linalg.cholesky(scale))
        if family == "t"
        else tp.GaussianMixture(weights, loc, scale)
    )
    A = torch.randn(1, d, generator=torch.Generator().manual_seed(16), dtype=F64)
    y = torch.tensor([1e200], dtype=F64)
    one, batch = mix.condition_affine(A, y), mix.condition_affine(A, y.expand(2, 1))
    assert torch.isfinite(one.weights).all() and torch.isfinite(one.loc).all()
    torch.testing.assert_close(one.weights, batch.weights[0], rtol=1e-12, atol=0.0)
    torch.testing.assert_close(one.loc, batch.loc[0], rtol=1e-12, atol=0.0)


@pytest.mark.parametrize("K", [1, 2])
def test_gradients_of_one_observation_match_finite_differences(K):
    weights, loc, scale = random_parts(5, K, seed=17)
    mix = tp.StudentTMixture(
        weights, torch.tensor([6.0, 3.0], dtype=F64)[:K], loc, torch.linalg.cholesky(scale)
    )
    A = torch.randn(
        2, 5, generator=torch.Generator().manual_seed(18), dtype=F64, requires_grad=True
    )
    y = torch.tensor([0.2, -0.4], dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda a, v: mix.condition_affine(a, v, noise=0.01).mean, (A, y)
    )
    assert torch.autograd.gradcheck(
        lambda a, v: mix.condition_affine(a, v).mixture_covariance, (A, y)
    )


@pytest.mark.parametrize("K", [1, 2])
def test_one_observation_with_bad_values_names_them(K):
    """Every bad input of one observation gets an error that names the argument or the matrix."""
    weights, loc, scale = random_parts(4, K, seed=19)
    mix = tp.GaussianMixture(weights, loc, scale)
    A = torch.randn(2, 4, generator=torch.Generator().manual_seed(20), dtype=F64)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="y contains 1 NaN or infinite"):
            mix.condition_affine(A, torch.tensor([0.0, bad], dtype=F64))
        with pytest.raises(ValueError, match="A contains 1 NaN or infinite"):
            mix.condition_affine(
                A.index_put((torch.tensor(1), torch.tensor(2)), torch.tensor(bad, dtype=F64)),
                torch.zeros(2, dtype=F64),
                noise=0.1,
            )
        with pytest.raises(ValueError, match="b contains 1 NaN or infinite"):
            mix.condition_affine(
                A, torch.zeros(2, dtype=F64), b=torch.tensor([bad, 0.0], dtype=F64)
            )
    # rows equal up to 1e-9: A S Aᵀ is singular up to round-off, for one observation and a batch
    close = torch.stack([A[0], A[0] + 1e-9 * A[1]])
    for y in (torch.zeros(2, dtype=F64), torch.zeros(3, 2, dtype=F64)):
        with pytest.raises(ValueError, match="full row rank or noise > 0"):
            mix.condition_affine(close, y)
    # the same rows with a variance are fine, for one observation and a batch alike
    one, batch = (
        mix.condition_affine(close, torch.ones(2, dtype=F64), noise=1e-3),
        mix.condition_affine(close, torch.ones(3, 2, dtype=F64), noise=1e-3),
    )
    torch.testing.assert_close(one.mean, batch.mean[0], rtol=1e-10, atol=1e-12)


def test_unchecked_conditioning_gives_the_checked_result():
    """``validate_args=False`` (for callers that have checked their arguments) skips only checks."""
    weights, loc, scale = random_parts(6, 3, seed=23)
    mix = tp.StudentTMixture(
        weights, torch.tensor([4.0, 6.0, 9.0], dtype=F64), loc, torch.linalg.cholesky(scale)
    )
    A = torch.randn(2, 6, generator=torch.Generator().manual_seed(24), dtype=F64)
    y = torch.randn(4, 2, generator=torch.Generator().manual_seed(25), dtype=F64)
    for noise in (0.0, torch.tensor([0.0, 0.2], dtype=F64)):
        checked = mix.condition_affine(A, y, noise=noise)
        unchecked = mix.condition_affine(A, y, noise=noise, validate_args=False)
        for name in ("weights", "loc", "scale", "df"):
            torch.testing.assert_close(
                getattr(unchecked, name), getattr(checked, name), rtol=0, atol=0
            )
    with pytest.raises(ValueError, match="y must have trailing dimension k=2"):
        mix.condition_affine(A, y[:, :1], validate_args=False)  # shapes are checked either way


def test_a_prepared_observation_conditions_as_condition_affine_does():
    """``observation(A, b, noise).condition(y)`` is ``condition_affine(A, y, b, noise)`` number for
    number, for t and Gaussian mixtures and for a factored (already conditioned) mixture; one
    observation serves many values, and its conditionals agree with the closed form."""
    weights, loc, scale = random_parts(6, 3, seed=31)
    df = torch.tensor([4.0, 6.0, 9.0], dtype=F64)
    t_mix = tp.StudentTMixture(weights, df, loc, torch.linalg.cholesky(scale))
    g_mix = tp.GaussianMixture(weights, loc, scale)
    factored = t_mix.condition([5], torch.tensor([[0.3], [-0.4]], dtype=F64))  # batch (2,), d = 5
    gen = torch.Generator().manual_seed(32)
    for mix in (t_mix, g_mix, factored):
        d = mix.event_shape[0]
        A = torch.randn(2, d, generator=gen, dtype=F64)
        b = torch.randn(2, generator=gen, dtype=F64)
        for noise in (0.0, 0.1, torch.tensor([0.0, 0.2], dtype=F64)):
            observation = mix.observation(A, b, noise)
            assert observation.k == 2
            for _ in range(2):
                y = torch.randn(4, 1, 2, generator=gen, dtype=F64)
                ours = observation.condition(y)
                ref = mix.condition_affine(A, y, b=b, noise=noise)
                for name in ("weights", "loc", "scale", "mean"):
                    torch.testing.assert_close(
                        getattr(ours, name), getattr(ref, name), rtol=0, atol=0
                    )
    y = torch.randn(2, generator=gen, dtype=F64)
    A = torch.randn(2, 6, generator=gen, dtype=F64)
    cond = t_mix.observation(A, noise=0.05).condition(y)
    ref = reference(
        weights.numpy(), loc.numpy(), scale.numpy(), df.numpy(), A.numpy(), 0.0, y.numpy(), 0.05
    )
    check_against_reference(cond, ref)
    with pytest.raises(ValueError, match="y must have trailing dimension k=2"):
        t_mix.observation(A).condition(torch.zeros(3, dtype=F64))
    with pytest.raises(ValueError, match="y contains 1 NaN"):
        t_mix.observation(A).condition(torch.tensor([0.0, float("nan")], dtype=F64))
