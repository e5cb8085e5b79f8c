"""Via points in one call, moments of q, q̇, q̈: closed forms, Monte Carlo, movement_primitives."""

import numpy as np
import pytest
import scipy.stats
import torch

import torchpromp as tp


def random_mixture(d, K=2, seed=0, df=(6.0, 9.0)):
    gen = torch.Generator().manual_seed(seed)
    loc = torch.randn(K, d, generator=gen, dtype=torch.float64)
    F = torch.randn(K, d, d, generator=gen, dtype=torch.float64)
    scale = F @ F.mT / d + 0.1 * torch.eye(d, dtype=torch.float64)
    return tp.StudentTMixture(
        torch.tensor([0.35, 0.65][:K], dtype=torch.float64),
        torch.tensor(df[:K], dtype=torch.float64),
        loc,
        torch.linalg.cholesky(scale),
    )


def closed_form(mix, A, y, var):
    """Independent numpy conditioning of each t-component on A w + ε = y (pseudo-inverse form)."""
    A, y = A.numpy(), y.numpy()
    means, covs, logw = [], [], []
    k = A.shape[0]
    for j in range(mix.n_components):
        m, S, nu = mix.loc[j].numpy(), mix.scale[j].numpy(), float(mix.df[j])
        G = A @ S @ A.T + np.diag(var)
        gain = S @ A.T @ np.linalg.inv(G)
        r = y - A @ m
        delta = r @ np.linalg.solve(G, r)
        means.append(m + gain @ r)
        nu_c = nu + k
        covs.append(nu_c / (nu_c - 2) * (nu + delta) / (nu + k) * (S - gain @ A @ S))
        logw.append(
            np.log(float(mix.weights[j])) + scipy.stats.multivariate_t(A @ m, G, df=nu).logpdf(y)
        )
    w = np.exp(np.array(logw) - np.logaddexp.reduce(logw))
    mean = sum(wi * mi for wi, mi in zip(w, means))
    cov = sum(wi * (Ci + np.outer(mi - mean, mi - mean)) for wi, mi, Ci in zip(w, means, covs))
    return mean, cov


@pytest.mark.parametrize("variance", [None, "mixed"])
def test_linear_conditioning_matches_the_closed_form(variance):
    d = 12
    mix = random_mixture(d)
    gen = torch.Generator().manual_seed(5)
    A = torch.randn(3, d, generator=gen, dtype=torch.float64)
    y = torch.randn(3, generator=gen, dtype=torch.float64)
    var = (
        torch.zeros(3, dtype=torch.float64)
        if variance is None
        else torch.tensor([0.0, 0.2, 0.05], dtype=torch.float64)
    )
    cond = mix.condition_affine(A, y, noise=var)
    ref_mean, ref_cov = closed_form(mix, A, y, var.numpy())
    np.testing.assert_allclose(cond.mean.numpy(), ref_mean, atol=1e-10)
    np.testing.assert_allclose(cond.mixture_covariance.numpy(), ref_cov, atol=1e-10)
    # draws (in the free coordinates of the exact rows) satisfy them exactly, and their moments
    # are the closed form's
    exact = A[var == 0]
    dist = tp.TrajectoryDistribution(cond, tp.RBFBasis(6, 20), {"a": 2}, constraint=exact)
    draws = dist.sample_weights(20_000, generator=torch.Generator().manual_seed(0))
    assert (draws @ exact.T - y[var == 0]).abs().max() < 1e-10
    sd = np.sqrt(np.diag(ref_cov))
    assert (np.abs(draws.mean(0).numpy() - ref_mean) / sd).max() < 0.05
    rel = (np.cov(draws.numpy().T) - ref_cov) / np.outer(sd, sd)
    assert np.abs(rel[np.outer(sd, sd) > 1e-8]).max() < 0.1


def small_model(n=8, T=60, M=8, K=1, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, T)
    demos = [
        np.stack(
            [np.sin(2 * t * (1 + 0.3 * a)) + 0.2 * a, a * t + np.cos(3 * t), 0.5 * a * t**2], -1
        )
        for a in rng.normal(size=n)
    ]
    basis = tp.RBFBasis(M, T)
    model = tp.BayesianProMP(basis, blocks={"arm": 2, "object": 1}, n_components=K).fit(demos)
    return model, np.stack(demos)


def test_via_points_on_the_predicted_block_and_another_block_in_one_call():
    model, _ = small_model(K=2)
    values = torch.tensor(
        [[0.4, 0.9], [0.1, 1.2], [0.7, 0.8], [0.2, 1.0]], dtype=torch.float64
    )  # 4 value sets
    vps = [
        tp.ViaPoint("arm", values, phase=0.3),
        tp.ViaPoint("object", torch.full((4, 1), 0.25, dtype=torch.float64), step=-1),
        tp.ViaPoint("arm", 0.5, phase=0.8, dims=[1], variance=1e-3),
    ]
    cond = model.condition_on_via_points(vps)
    assert cond.batch_shape == (4,)
    pos = cond.moments(torch.tensor([0.3, 1.0], dtype=torch.float64))
    torch.testing.assert_close(pos.mean[:, 0, :2], values, atol=1e-9, rtol=0)
    torch.testing.assert_close(
        pos.mean[:, 1, 2], torch.full((4,), 0.25, dtype=torch.float64), atol=1e-9, rtol=0
    )
    assert pos.covariance[:, 0, :2, :2].abs().max() < 1e-9  # exact: no spread left there
    draws = cond.sample_trajectories(50, [0.3], generator=torch.Generator().manual_seed(0))
    assert draws.shape == (50, 4, 1, 3)
    assert (draws[..., 0, :2] - values).abs().max() < 1e-8
    # the exactly constrained block has no full-rank weight mixture; an unconstrained one does
    with pytest.raises(ValueError, match="exactly constrained"):
        cond.weights_mixture("arm")
    robot_given_goal = model.condition_on_via_points([tp.ViaPoint("object", [[0.25]], step=-1)])
    old = model.condition_on_goal([[0.25]], tp.Goal("object", [0]), "arm")
    new = robot_given_goal.weights_mixture("arm")
    torch.testing.assert_close(new.mean, old.mean, atol=1e-9, rtol=1e-9)
    torch.testing.assert_close(new.mixture_covariance, old.mixture_covariance, atol=1e-9, rtol=1e-7)


def test_via_point_errors():
    model, _ = small_model()
    with pytest.raises(ValueError, match="linearly dependent"):
        model.condition_on_via_points(
            [
                tp.ViaPoint("arm", [0.0, 0.0], phase=0.5),
                tp.ViaPoint("arm", [0.0], phase=0.5, dims=[0]),
            ]
        )
    with pytest.raises(ValueError, match="exactly one of phase, time or step"):
        model.condition_on_via_points([tp.ViaPoint("arm", [0.0, 0.0], phase=0.5, step=3)])
    with pytest.raises(ValueError, match="needs a duration"):
        model.condition_on_via_points([tp.ViaPoint("arm", [0.0, 0.0], time=0.5)])
    with pytest.raises(ValueError, match="trailing size 2"):
        model.condition_on_via_points([tp.ViaPoint("arm", [0.0, 0.0, 1.0], phase=0.5)])
    with pytest.raises(ValueError, match="valid block names"):
        model.condition_on_via_points([tp.ViaPoint("gripper", [0.0], phase=0.5)])


def test_moments_match_monte_carlo_for_position_velocity_acceleration():
    model, _ = small_model(n=30, K=1)
    dist = model.trajectory_distribution()
    phase = torch.tensor([0.2, 0.55, 0.9], dtype=torch.float64)
    dur = 3.0
    w = dist.sample_weights(100_000, generator=torch.Generator().manual_seed(0))
    h = 1e-4
    q = lambda s: model.basis.trajectory_at(w, s)
    samples = {
        0: q(phase),
        1: (q(phase + h) - q(phase - h)) / (2 * h * dur),
        2: (q(phase + h) - 2 * q(phase) + q(phase - h)) / (h * dur) ** 2,
    }
    for r, x in samples.items():
        mom = dist.moments(phase, derivative=r, duration=dur)
        assert bool(mom.finite)
        ref_mean = x.mean(0)
        centred = x - ref_mean
        ref_cov = torch.einsum("snd,sne->nde", centred, centred) / (x.shape[0] - 1)
        sd = ref_cov.diagonal(dim1=-2, dim2=-1).sqrt()
        assert ((mom.mean - ref_mean).abs() / sd).max() < 0.03
        rel = (mom.covariance - ref_cov).abs() / (sd[..., :, None] * sd[..., None, :])
        assert rel.max() < 0.05, (r, float(rel.max()))


def test_moments_of_a_block_match_the_dense_closed_form():
    """Per-phase mean and covariance (a batch of conditionals, K = 2, one block or all, a
    derivative) against numpy on the dense map Ψ (``phase_map``):
    ``Σ π_k (ν/(ν−2) Ψ S_k Ψᵀ + μ_k μ_kᵀ) − μ μᵀ`` with ``μ_k = Ψ m_k``."""
    model, _ = small_model(K=2)
    values = torch.tensor([[0.4, 0.9], [0.1, -0.2]], dtype=torch.float64)
    cond = model.condition_on_via_points([tp.ViaPoint("arm", values, phase=0.3, variance=1e-2)])
    phase = torch.tensor([0.1, 0.5, 0.95], dtype=torch.float64)
    mix = cond.mixture
    for block, derivative, columns in (
        (None, 0, [0, 1, 2]),
        ("object", 1, [2]),
        ("arm", 2, [0, 1]),
    ):
        mom = cond.moments(phase, derivative, 2.0, block)
        Psi = model.basis.phase_map(phase, columns, 3, derivative, 2.0).numpy()
        Db = len(columns)
        for q in range(2):
            w, m, S = mix.weights[q].numpy(), mix.loc[q].numpy(), mix.scale[q].numpy()
            nu = mix.df[q].numpy()
            mu = m @ Psi.T  # (K, n·Db)
            mean = w @ mu
            cov = sum(
                w[k] * (nu[k] / (nu[k] - 2) * Psi @ S[k] @ Psi.T + np.outer(mu[k], mu[k]))
                for k in range(2)
            ) - np.outer(mean, mean)
            np.testing.assert_allclose(
                mom.mean[q].numpy().reshape(-1), mean, rtol=1e-10, atol=1e-12
            )
            for i in range(len(phase)):
                block_cov = cov[i * Db : (i + 1) * Db, i * Db : (i + 1) * Db]
                np.testing.assert_allclose(
                    mom.covariance[q, i].numpy(), block_cov, rtol=1e-9, atol=1e-12
                )


def test_infinite_covariance_is_flagged_never_nan():
    model, _ = small_model()
    mix = random_mixture(model.n_dims * model.basis.n_basis, K=2, df=(1.5, 7.0))
    dist = tp.TrajectoryDistribution(mix, model.basis, model.blocks)
    mom = dist.moments([0.5], derivative=1, duration=2.0)
    assert not bool(mom.finite) and bool(mom.finite_mean)
    assert torch.isinf(mom.covariance).all() and not torch.isnan(mom.covariance).any()
    assert mom.infinite_components.tolist() == [True, False]
    dropped = dist.moments([0.5], min_weight=0.4)  # component 0 has weight 0.35
    assert bool(dropped.finite) and torch.isfinite(dropped.covariance).all()


def test_side_by_side_task_agrees_with_movement_primitives():
    promp = pytest.importorskip("movement_primitives.promp")
    T, M = 101, 10
    t = np.linspace(0, 1, T)
    rng = np.random.default_rng(0)
    demos = [
        np.stack([np.sin(2 * t * (1 + 0.2 * a)) + 0.1 * a, t * a + np.cos(3 * t)], -1)
        for a in rng.normal(size=6)
    ]
    mp = promp.ProMP(n_dims=2, n_weights_per_dim=M)
    # the same basis: movement_primitives' centres linspace(0, 1, M) and width in phase units
    h = -1.0 / (8.0 * M**2 * np.log(0.7))
    basis = tp.RBFBasis(
        M,
        T,
        centers=torch.linspace(0, 1, M, dtype=torch.float64) * (T - 1),
        width=h * (T - 1) ** 2,
        ridge=0.0,
    )
    W_mp = np.stack([mp.weights(t.copy(), Y, lmbda=0.0) for Y in demos])
    # one fit call (one component, negligible priors) ...
    reg, prior = 1e-6, 1e-8
    model = tp.BayesianProMP(
        basis,
        blocks={"xy": 2},
        n_components=1,
        covariance_prior=prior,
        mean_precision_prior=1e-8,
        reg_covar=reg,
    ).fit(demos)
    np.testing.assert_allclose(model.weights_.numpy(), W_mp, atol=1e-9)
    # ... and one conditioning call, against movement_primitives' Gaussian with the same covariance
    y = np.array([0.5, 0.3])
    cond = model.condition_on_via_points([tp.ViaPoint("xy", y, step=50)])
    mp.from_weight_distribution(
        W_mp.mean(0), np.cov(W_mp.T, ddof=0) + (reg + prior / 6) * np.eye(2 * M)
    )
    mp_cond = mp.condition_position(y, t=50 / (T - 1))
    ours = cond.moments(torch.tensor(t)).mean.numpy()
    theirs = mp_cond.mean_trajectory(t.copy())
    assert np.abs(ours - theirs).max() < 1e-3 * np.ptp(np.stack(demos))


@pytest.mark.parametrize("derivative", [1, 2])
def test_velocity_and_acceleration_via_points_match_a_finite_difference_closed_form(derivative):
    """A derivative via point is the linear constraint (d^r Φ / dt^r) w = y: its rows are built here
    by central differences of the *position* basis, independently of the analytic derivatives, and
    the conditional weight mixture is compared with the numpy closed form."""
    model, _ = small_model(K=1)
    M, duration, phase = model.basis.n_basis, 2.0, 0.4
    h = 1e-4 if derivative == 1 else 1e-3
    at = [
        model.basis.evaluate(torch.tensor([phase + k * h], dtype=torch.float64))[0]
        for k in (-1, 0, 1)
    ]
    rows = (at[2] - at[0]) / (2 * h) if derivative == 1 else (at[2] - 2 * at[1] + at[0]) / h**2
    rows = rows / duration**derivative  # per second: phase = time / duration
    A = torch.zeros(2, 3 * M, dtype=torch.float64)
    A[0, :M], A[1, M : 2 * M] = rows, rows  # the arm's two dims, dimension-major weights
    y = torch.tensor([0.7, -1.3], dtype=torch.float64)
    var = np.array([1e-3, 2e-3])
    cond = model.condition_on_via_points(
        [tp.ViaPoint("arm", y, phase=phase, derivative=derivative, variance=torch.tensor(var))],
        duration=duration,
    )
    mean, cov = closed_form(model.predictive_, A, y, var)
    got = cond.weights_mixture()
    scale = np.abs(mean).max()
    np.testing.assert_allclose(got.mean.numpy(), mean, rtol=0, atol=1e-5 * scale)
    np.testing.assert_allclose(
        got.mixture_covariance.numpy(), cov, rtol=0, atol=1e-5 * np.abs(cov).max()
    )
    exact = model.condition_on_via_points(
        [tp.ViaPoint("arm", y, phase=phase, derivative=derivative)], duration=duration
    )
    held = exact.moments(
        torch.tensor([phase], dtype=torch.float64), derivative=derivative, duration=duration
    )
    torch.testing.assert_close(held.mean[0, :2], y, atol=1e-8, rtol=0)  # an exact via point holds


def test_repeated_via_points_reuse_their_preparation_until_the_next_fit():
    """The conditioning on via points is prepared once per place: a second call gives the same
    result, another value at the same place conditions on that value, and a refit forgets it."""
    model, demos = small_model(K=1)
    phase = torch.tensor([0.3], dtype=torch.float64)
    first = model.condition_on_via_points([tp.ViaPoint("arm", [0.4, 0.9], phase=0.3)])
    again = model.condition_on_via_points([tp.ViaPoint("arm", [0.4, 0.9], phase=0.3)])
    torch.testing.assert_close(first.mean_weights, again.mean_weights, rtol=0, atol=0)
    other = model.condition_on_via_points([tp.ViaPoint("arm", [-0.2, 0.1], phase=0.3)])
    torch.testing.assert_close(
        other.mean_trajectory(phase)[0, :2],
        torch.tensor([-0.2, 0.1], dtype=torch.float64),
        rtol=0,
        atol=1e-9,
    )
    assert len(model._via_cache) == 1
    model.fit(demos[::-1].copy())
    assert not model._via_cache


def test_the_prepared_via_points_are_the_most_recent_places():
    """The model keeps the preparation of the 64 most recently used via-point places: one more
    place evicts the least recently used, and a call at an evicted place prepares it again."""
    from torchpromp.promp import _VIA_CACHE_SIZE

    model, _ = small_model(K=1)
    phases = np.linspace(0.05, 0.95, _VIA_CACHE_SIZE + 1)
    for phase in phases[:-1]:
        model.condition_on_via_points([tp.ViaPoint("arm", [0.4, 0.9], phase=float(phase))])
    model.condition_on_via_points([tp.ViaPoint("arm", [0.4, 0.9], phase=float(phases[0]))])
    model.condition_on_via_points([tp.ViaPoint("arm", [0.4, 0.9], phase=float(phases[-1]))])
    kept = [key[0][0][2] for key in model._via_cache]
    assert len(kept) == _VIA_CACHE_SIZE
    assert float(phases[0]) in kept and float(phases[1]) not in kept  # phase 1 was the oldest
    again = model.condition_on_via_points([tp.ViaPoint("arm", [-0.2, 0.1], phase=float(phases[1]))])
    torch.testing.assert_close(
        again.mean_trajectory(torch.tensor([phases[1]], dtype=torch.float64))[0, :2],
        torch.tensor([-0.2, 0.1], dtype=torch.float64),
        rtol=0,
        atol=1e-9,
    )


def test_mean_trajectory_is_the_mean_of_moments():
    model, _ = small_model(K=2)
    cond = model.condition_on_via_points(
        [
            tp.ViaPoint("arm", 0.5, phase=0.4, dims=[0]),
            tp.ViaPoint("object", [[0.1], [0.3]], step=-1, variance=1e-3),
        ]
    )
    phase = torch.linspace(0, 1, 7, dtype=torch.float64)
    for derivative, block in ((0, None), (1, "arm"), (2, "object")):
        torch.testing.assert_close(
            cond.mean_trajectory(phase, derivative, 2.0, block),
            cond.moments(phase, derivative, 2.0, block).mean,
            rtol=1e-10,
            atol=1e-10,
        )


@pytest.mark.parametrize("dims, problem", [([0, 0], "unique"), ([2], "-2"), ([0.5], "integers")])
def test_via_point_dims_are_checked(dims, problem):
    model, _ = small_model()
    with pytest.raises(ValueError, match=r"ViaPoint.dims must be unique integers in -2 … 1"):
        model.condition_on_via_points([tp.ViaPoint("arm", [0.0] * len(dims), phase=0.5, dims=dims)])
    assert tp.ViaPoint("arm", 0.0, phase=0.5, dims=-1).resolve_dims(2) == (1,)
