"""BayesianProMP: layout, component rule, via-point conditioning against a numpy/scipy reference,
MAP movements, save/load, bad input."""

import os

import numpy as np
import pytest
import torch
from scipy import stats
from scipy.special import logsumexp

import torchpromp as tp
from torchpromp.promp import PAPER_MODEL, BayesianProMP, paper_n_components

T, M = 40, 5
BLOCKS = {"robot": 7, "object": 3}  # 7 joints, then the object xyz


def demos(n=12, seed=0, noise=1e-3):
    """Robot joints (7) linear in the goal, can xyz ending at the goal: (n, T, 10) and goals (n, 2)."""
    g = torch.Generator().manual_seed(seed)
    goals = torch.rand(n, 2, generator=g, dtype=torch.float64) * torch.tensor(
        [1.0, 0.6], dtype=torch.float64
    ) + torch.tensor([0.4, -0.3], dtype=torch.float64)
    t = torch.linspace(0, 1, T, dtype=torch.float64)
    mix = torch.randn(2, 7, generator=g, dtype=torch.float64)
    robot = (goals @ mix)[:, None, :] * torch.sin(2 * t)[None, :, None]
    can = torch.stack([goals[:, :1] * t**2, goals[:, 1:] * t**2, 0.2 * (1 - t).expand(n, -1)], -1)
    traj = torch.cat([robot, can], -1) + noise * torch.randn(
        n, T, 10, generator=g, dtype=torch.float64
    )
    return traj, goals


@pytest.fixture(scope="module")
def fitted():
    traj, goals = demos()
    return BayesianProMP(tp.RBFBasis(M, T), blocks=BLOCKS, n_components=2).fit(traj), traj, goals


def components(mix):
    S = (mix.scale_tril @ mix.scale_tril.mT).numpy()
    return mix.weights.numpy(), mix.df.numpy(), mix.loc.numpy(), S


def reference_condition(mix, M_map, in_rows, x):
    """Condition the t-mixture of ``M_map w`` on rows ``in_rows`` = x with explicit numpy algebra (eq 8–12)."""
    pi, df, loc, S = components(mix)
    d_in = len(in_rows)
    out_rows = [r for r in range(M_map.shape[0]) if r not in in_rows]
    out = []
    for k in range(len(pi)):
        m, Sk = M_map @ loc[k], M_map @ S[k] @ M_map.T
        mi, mo = m[in_rows], m[out_rows]
        Sii, Sio, Soo = (
            Sk[np.ix_(in_rows, in_rows)],
            Sk[np.ix_(in_rows, out_rows)],
            Sk[np.ix_(out_rows, out_rows)],
        )
        r = x - mi
        delta = r @ np.linalg.solve(Sii, r)
        log_w = np.log(pi[k]) + stats.multivariate_t(mi, Sii, df=df[k]).logpdf(x)
        cond_scale = (df[k] + delta) / (df[k] + d_in) * (Soo - Sio.T @ np.linalg.solve(Sii, Sio))
        out.append((log_w, df[k] + d_in, mo + Sio.T @ np.linalg.solve(Sii, r), cond_scale))
    log_w = np.array([o[0] for o in out])
    return np.exp(log_w - logsumexp(log_w)), out


def reference_logpdf(weights, comps, y):
    return logsumexp(
        [
            np.log(w) + stats.multivariate_t(c[2], c[3], df=c[1]).logpdf(y)
            for w, c in zip(weights, comps)
        ]
    )


# ----------------------------------------------------------------------------- layout and rule
@pytest.mark.parametrize("n,k", [(2, 1), (3, 2), (4, 3), (5, 4), (6, 5), (7, 5), (40, 5)])
def test_paper_component_rule(n, k):
    assert paper_n_components(n) == k


def test_fit_uses_the_component_rule_and_paper_priors():
    traj, _ = demos(n=4)
    model = BayesianProMP(tp.RBFBasis(M, T), blocks=BLOCKS, **PAPER_MODEL).fit(traj)
    assert model.n_components_ == 3 and model.bgmm_.n_components == 3
    assert model.bgmm_.mean_precision_prior_ == 1e-4
    torch.testing.assert_close(
        model.bgmm_.covariance_prior_, 0.01 * torch.eye(10 * M, dtype=torch.float64)
    )


def test_block_layout_is_dimension_major(fitted):
    model, traj, _ = fitted
    robot, obj = model.block_index("robot"), model.block_index("object")
    assert robot.tolist() == list(range(7 * M)) and obj.tolist() == list(range(7 * M, 10 * M))
    torch.testing.assert_close(model.weights_[:, obj], model.basis.fit(traj[..., 7:]))
    torch.testing.assert_close(model.weights_, model.basis.fit(traj))


# ----------------------------------------------------------------------------- conditioning
@pytest.mark.parametrize("part", ["full", "epistemic"])
def test_condition_on_goal_matches_numpy_reference(fitted, part):
    model, _, goals = fitted
    goal = goals[3] + torch.tensor([0.05, -0.02], dtype=torch.float64)
    cond = model.condition_on_goal(goal, tp.Goal("object", (0, 1)), "robot", part=part)
    A = model.basis.via_point_map([T - 1], [7, 8], 10).numpy()
    M_map = np.concatenate([np.eye(10 * M)[: 7 * M], A])
    weights, comps = reference_condition(model.predictive_, M_map, [7 * M, 7 * M + 1], goal.numpy())
    np.testing.assert_allclose(cond.weights.numpy(), weights, atol=1e-8)
    np.testing.assert_allclose(
        cond.loc.numpy(), np.stack([c[2] for c in comps]), rtol=1e-7, atol=1e-9
    )
    if part == "full":
        y = cond.loc[0].numpy() + 0.01
        assert float(cond.log_prob(torch.as_tensor(y))) == pytest.approx(
            reference_logpdf(weights, comps, y), rel=1e-8
        )


def test_goal_joint_last_dims_are_the_via_point(fitted):
    model, _, _ = fitted
    joint = model.goal_joint(tp.Goal("object", (0, 1)), "robot")
    A = model.basis.via_point_map([T - 1], [7, 8], 10)
    torch.testing.assert_close(joint.loc[..., -2:], model.predictive_.loc @ A.T)
    torch.testing.assert_close(joint.loc[..., :-2], model.predictive_.loc[..., : 7 * M])
    assert model.goal_joint(tp.Goal("object", (0, 1)), "robot") is joint  # cached


def test_condition_on_block_matches_numpy_reference(fitted):
    model, traj, _ = fitted
    w_robot = model.weights_[2, : 7 * M] * 1.01
    cond = model.condition_on_block("robot", w_robot)
    rows_in = list(range(7 * M))
    weights, comps = reference_condition(
        model.predictive_, np.eye(10 * M), rows_in, w_robot.numpy()
    )
    np.testing.assert_allclose(cond.weights.numpy(), weights, atol=1e-8)
    np.testing.assert_allclose(
        cond.loc.numpy(), np.stack([c[2] for c in comps]), rtol=1e-7, atol=1e-9
    )
    # an explicit output block gives the same conditional here (only two blocks)
    other = model.condition_on_block("robot", w_robot, output="object")
    torch.testing.assert_close(other.loc, cond.loc)
    torch.testing.assert_close(other.scale_tril, cond.scale_tril)


def test_marginal_is_the_sub_block(fitted):
    model, _, _ = fitted
    marg = model.marginal("object")
    _, _, loc, S = components(model.predictive_)
    idx = np.arange(7 * M, 10 * M)
    np.testing.assert_allclose(marg.loc.numpy(), loc[:, idx])
    np.testing.assert_allclose(
        (marg.scale_tril @ marg.scale_tril.mT).numpy(), S[:, idx][:, :, idx], rtol=1e-10
    )


# ----------------------------------------------------------------------------- MAP movements
def test_map_weights_is_a_mode(fitted):
    model, _, goals = fitted
    queries = goals[:4] + 0.03
    cond = model.condition_on_goal(queries, tp.Goal("object", (0, 1)), "robot")
    w = model.map_weights(queries, tp.Goal("object", (0, 1)), "robot")
    lp = cond.log_prob(w)
    at_means = cond.log_prob(cond.loc.movedim(-2, 0))  # (K, 4)
    assert bool((lp >= at_means.max(0).values - 1e-9).all())
    w_ = w.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(cond.log_prob(w_).sum(), w_)
    assert float(grad.abs().max()) < 1e-6 * float(
        torch.autograd.grad(cond.log_prob(w_ + 0.01).sum(), w_)[0].abs().max()
    )
    for scale in (1e-3, 1e-2):  # no nearby point is better
        bumped = w + scale * torch.randn(
            16, *w.shape, generator=torch.Generator().manual_seed(1), dtype=w.dtype
        )
        assert bool((cond.log_prob(bumped) <= lp).all())


def test_goal_policy_reproduces_a_linear_demonstrator():
    traj, goals = demos(n=12, seed=3, noise=1e-4)
    model = BayesianProMP(
        tp.RBFBasis(M, T), blocks=BLOCKS, n_components=1, covariance_prior=1e-6
    ).fit(traj)
    replay = model.basis.trajectory(model.weights_[:3])[
        ..., :7
    ]  # the demos as the basis represents them
    goals_seen = model.basis.trajectory(model.weights_[:3])[:, -1, 7:9]
    policy = model.goal_policy(goals_seen, tp.Goal("object", (0, 1)), "robot")
    err = (policy - replay).abs().max() / replay.abs().max()
    assert (
        float(err) < 0.01
    )  # exact linear relation, weak prior: the conditional mean is the regression
    assert policy.shape == (3, T, 7)
    torch.testing.assert_close(
        model.map_trajectory(goals_seen, tp.Goal("object", (0, 1)), "robot"), policy
    )


def test_fit_is_deterministic(fitted):
    model, traj, goals = fitted
    again = BayesianProMP(tp.RBFBasis(M, T), blocks=BLOCKS, n_components=2).fit(traj)
    assert torch.equal(
        again.goal_policy(goals[:2], tp.Goal("object", (0, 1)), "robot"),
        model.goal_policy(goals[:2], tp.Goal("object", (0, 1)), "robot"),
    )


# ----------------------------------------------------------------------------- persistence
def test_save_load_round_trip_is_exact(fitted, tmp_path):
    model, _, goals = fitted
    path = model.save(tmp_path / "model.safetensors")
    assert os.listdir(tmp_path) == ["model.safetensors"]  # atomic write leaves no temporary file
    loaded = BayesianProMP.load(path)
    for name in ("weights", "df", "loc", "scale_tril"):
        assert torch.equal(getattr(loaded.predictive_, name), getattr(model.predictive_, name))
    assert torch.equal(loaded.weights_, model.weights_) and loaded.blocks == model.blocks
    assert torch.equal(loaded.basis.matrix, model.basis.matrix)
    assert torch.equal(
        loaded.goal_policy(goals[:2], tp.Goal("object", (0, 1)), "robot"),
        model.goal_policy(goals[:2], tp.Goal("object", (0, 1)), "robot"),
    )
    assert loaded.bgmm_.lower_bounds_ == model.bgmm_.lower_bounds_


def test_load_rejects_other_files(tmp_path):
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(2)}, str(tmp_path / "other.safetensors"))
    with pytest.raises(ValueError, match="not a saved BayesianProMP"):
        BayesianProMP.load(tmp_path / "other.safetensors")


# ----------------------------------------------------------------------------- bad input
def test_bad_trajectories():
    model = BayesianProMP(tp.RBFBasis(M, T), blocks=BLOCKS)
    traj, _ = demos(n=3)
    with pytest.raises(ValueError, match="at least 2 demonstrations"):
        model.fit(traj[:1])
    with pytest.raises(
        ValueError, match=r"demos\[1\] has 9 columns"
    ):  # lists of any lengths fit, same width
        model.fit([traj[0], traj[1, :-1, :9]])
    bad = traj.clone()
    bad[1, 3, 2] = float("nan")
    with pytest.raises(ValueError, match="trajectories contains"):
        model.fit(bad)
    with pytest.raises(ValueError, match="D = 10"):
        model.fit(traj[..., :9])
    with pytest.raises(ValueError, match="T = basis.n_steps"):
        model.fit(traj[:, :-1])
    with pytest.raises(ValueError, match="n_components"):
        BayesianProMP(tp.RBFBasis(M, T), blocks=BLOCKS, n_components=0)


def test_bad_block_names_list_the_valid_ones(fitted):
    model, _, goals = fitted
    for call in (
        lambda: model.block_index("gripper"),
        lambda: model.marginal("can"),
        lambda: model.condition_on_goal(goals[0], tp.Goal("can", (0, 1)), "robot"),
        lambda: model.condition_on_goal(goals[0], tp.Goal("object", (0, 1)), "arm"),
        lambda: model.condition_on_block("arm", torch.zeros(7 * M)),
    ):
        with pytest.raises(ValueError, match=r"valid block names are \['robot', 'object'\]"):
            call()
    with pytest.raises(ValueError, match="must differ"):
        model.goal_joint(tp.Goal("robot", (0, 1)), "robot")
    with pytest.raises(ValueError, match=r"goals must have shape \(n, 2\)"):
        model.goal_policy(torch.zeros(3), tp.Goal("object", (0, 1)), "robot")
    with pytest.raises(ValueError, match=r"values must have shape \(\.\.\., 2\)"):
        model.condition_on_goal(torch.zeros(4, 3), tp.Goal("object", (0, 1)), "robot")
    with pytest.raises(ValueError, match="values contains"):
        model.condition_on_goal(
            torch.tensor([[0.0, float("nan")]]), tp.Goal("object", (0, 1)), "robot"
        )
    with pytest.raises(ValueError, match="weights must have trailing dimension"):
        model.condition_on_block("object", torch.zeros(3 * M + 1))
    with pytest.raises(ValueError, match="weights contains"):
        model.condition_on_block("object", torch.full((3 * M,), float("inf")))


def test_warm_start_refit_continues_from_the_previous_fit():
    traj, _ = demos(n=12, seed=5)
    model = BayesianProMP(
        tp.RBFBasis(M, T),
        blocks=BLOCKS,
        n_components=2,
        covariance_prior=0.01,
        reg_covar=1e-6,
        warm_start=True,
    ).fit(traj[:10])
    first = model.bgmm_
    model.fit(traj)
    assert model.bgmm_ is first and model.weights_.shape[0] == 12
    # reference: sklearn's warm start on the same weights
    from sklearn.mixture import BayesianGaussianMixture

    W = model.weights_.numpy()
    sk = BayesianGaussianMixture(
        n_components=2,
        covariance_prior=0.01 * np.eye(W.shape[1]),
        mean_precision_prior=1e-4,
        random_state=0,
        warm_start=True,
    )
    sk.fit(W[:10])
    sk.fit(W)
    ref = tp.BayesianGMM.from_sklearn(sk).predictive().log_prob(model.weights_)
    torch.testing.assert_close(model.predictive_.log_prob(model.weights_), ref, rtol=1e-8, atol=0)


# ----------------------------------------------------------------------------- recorded trajectories
def recorded(n=8, seed=0, noise=0.02):
    """``n`` 2-D demos of 6–14 samples at irregular stamps (0.8–1.6 s): a two-style family."""
    rng = np.random.default_rng(seed)
    trajs, times = [], []
    for i in range(n):
        stamps = np.sort(rng.uniform(0, 1, rng.integers(6, 15)))
        stamps = (stamps - stamps[0]) / (stamps[-1] - stamps[0]) * rng.uniform(0.8, 1.6)
        s = stamps / stamps[-1]
        a = 1.0 + 0.3 * rng.standard_normal() + (2.0 if i % 2 else 0.0)
        trajs.append(
            np.stack([a * s, np.sin(3 * s) + 0.5 * a], -1)
            + noise * rng.standard_normal((len(s), 2))
        )
        times.append(stamps)
    return trajs, times


@pytest.fixture(scope="module")
def recorded_model():
    trajs, times = recorded()
    model = BayesianProMP(tp.RBFBasis(5, 30), blocks={"xy": 2}, n_components=2).fit(trajs, times)
    return model, trajs, times


def reference_log_likelihood(model, traj, stamps, noise):
    """scipy multivariate_t densities of the hand-assembled mixture Σ π_k t(Ψ m_k, Ψ S_k Ψᵀ + noise I, ν_k)."""
    pi, df, loc, S = components(model.predictive_)
    s = (stamps - stamps[0]) / (stamps[-1] - stamps[0])
    Phi = model.basis.evaluate(torch.as_tensor(s)).numpy()  # (T, M)
    D = traj.shape[1]
    Psi = np.kron(np.eye(D), Phi)  # rows dimension-major: (dim j, step t)
    y = traj.T.reshape(-1)
    terms = [
        np.log(pi[k])
        + stats.multivariate_t(
            Psi @ loc[k], Psi @ S[k] @ Psi.T + noise * np.eye(len(y)), df=df[k]
        ).logpdf(y)
        for k in range(len(pi))
    ]
    return logsumexp(terms)


def test_log_likelihood_is_the_predictive_pushed_through_the_basis_plus_noise(recorded_model):
    model, trajs, times = recorded_model
    for noise in (0.01, 1e-4):
        ll = model.log_likelihood(trajs[:4], times[:4], noise=noise)
        ref = [
            reference_log_likelihood(model, tr, st, noise) for tr, st in zip(trajs[:4], times[:4])
        ]
        np.testing.assert_allclose(ll.numpy(), ref, rtol=1e-9, atol=1e-8)
        per_step = model.log_likelihood(trajs[:4], times[:4], noise=noise, per_step=True)
        np.testing.assert_allclose(
            per_step.numpy(), np.array(ref) / [len(t) for t in times[:4]], rtol=1e-9
        )
    # without times: the samples spread evenly over [0, 1], as in fit
    np.testing.assert_allclose(
        model.log_likelihood(trajs[:2], noise=0.01).numpy(),
        [reference_log_likelihood(model, tr, np.linspace(0, 1, len(tr)), 0.01) for tr in trajs[:2]],
        rtol=1e-9,
    )
    # noise = 0 is a proper density where T_i <= M (the mapped scale is full rank)
    short = [trajs[0][:4]]
    np.testing.assert_allclose(
        model.log_likelihood(short, [times[0][:4]], noise=0.0).numpy(),
        [reference_log_likelihood(model, short[0], times[0][:4], 0.0)],
        rtol=1e-9,
    )
    with pytest.raises(ValueError, match="pass noise > 0"):
        model.log_likelihood(trajs, times, noise=0.0)
    with pytest.raises(ValueError, match="noise must be a finite variance"):
        model.log_likelihood(trajs, times, noise=-1.0)


def test_default_noise_is_the_least_squares_residual_and_score_the_mean(recorded_model):
    model, trajs, times = recorded_model
    residuals = []
    for tr, st in zip(trajs, times):  # numpy least squares at each demo's own phases
        Phi = model.basis.evaluate(torch.as_tensor((st - st[0]) / (st[-1] - st[0]))).numpy()
        W = np.linalg.lstsq(Phi, tr, rcond=None)[0]
        residuals.append((Phi @ W - tr).ravel())
    expected = np.mean(np.concatenate(residuals) ** 2)
    assert model.residual_variance_ == pytest.approx(expected, rel=1e-6)
    ll = model.log_likelihood(trajs, times)
    torch.testing.assert_close(
        ll, model.log_likelihood(trajs, times, noise=expected), rtol=1e-6, atol=0
    )
    assert model.score(trajs, times) == pytest.approx(float(ll.mean()), rel=1e-12)
    bare = BayesianProMP(model.basis, blocks={"xy": 2}, n_components=1).fit_weights(model.weights_)
    assert bare.residual_variance_ is None
    with pytest.raises(ValueError, match="residual_variance_"):
        bare.log_likelihood(trajs, times)


def test_reconstruct_returns_a_trajectory_in_the_basis_span_unchanged(recorded_model):
    model, _, _ = recorded_model
    rng = np.random.default_rng(3)
    stamps = np.cumsum(rng.uniform(0.01, 0.05, 40))
    s = (stamps - stamps[0]) / (stamps[-1] - stamps[0])
    W = rng.standard_normal((5, 2))
    traj = model.basis.evaluate(torch.as_tensor(s)).numpy() @ W  # in the span of the basis
    (back,) = model.reconstruct([traj], [stamps])
    np.testing.assert_allclose(back.numpy(), traj, atol=1e-7)
    # velocity per second of the demo's own duration: dΦ/ds / duration
    (vel,) = model.reconstruct([traj], [stamps], derivative=1)
    dPhi = model.basis.evaluate(torch.as_tensor(s), derivative=1).numpy()  # per unit phase
    np.testing.assert_allclose(vel.numpy(), dPhi @ W / (stamps[-1] - stamps[0]), atol=1e-6)
    with pytest.warns(UserWarning, match="per unit of phase"):
        model.reconstruct([traj], derivative=1)


def test_sample_trajectories_at_times_match_the_moments(recorded_model):
    model, _, times = recorded_model
    stamps = times[0]
    g = torch.Generator().manual_seed(0)
    draws = model.sample_trajectories(40000, stamps, generator=g)
    assert draws.shape == (40000, len(stamps), 2)
    s = torch.as_tensor((stamps - stamps[0]) / (stamps[-1] - stamps[0]))
    mom = model.trajectory_moments(s)
    se = mom.std / np.sqrt(40000)
    assert ((draws.mean(0) - mom.mean).abs() < 5 * se + 1e-12).all()
    np.testing.assert_allclose(draws.var(0).numpy(), mom.std.square().numpy(), rtol=0.1)
    # the same draws' velocities: finite differences of positions, per second of the stamps
    fine = np.linspace(0, stamps[-1], 2001)
    pos = model.sample_trajectories(3, fine, generator=torch.Generator().manual_seed(1))
    vel = model.sample_trajectories(
        3, fine, derivative=1, generator=torch.Generator().manual_seed(1)
    )
    fd = (pos[:, 2:] - pos[:, :-2]) / torch.as_tensor(fine[2:] - fine[:-2])[:, None]
    torch.testing.assert_close(vel[:, 1:-1], fd, rtol=1e-3, atol=1e-3)


def test_layout_mistakes_are_explained():
    trajs, times = recorded(n=4)
    basis = tp.RBFBasis(5, 30)
    model = BayesianProMP(basis, blocks={"xy": 2})
    with pytest.raises(ValueError, match=r"looks like \(D, T\) layout.*demo\.T"):
        model.fit([t.T for t in trajs])
    with pytest.raises(ValueError, match=r"looks like \(D, T\) layout"):
        model.fit(np.stack([t[:6].T for t in trajs]))
    # a list of names is one dim each
    named = BayesianProMP(basis, blocks=["x", "y"], n_components=1).fit(trajs, times)
    assert named.blocks == {"x": 1, "y": 1}
    torch.testing.assert_close(
        named.weights_,
        BayesianProMP(basis, blocks={"xy": 2}, n_components=1).fit(trajs, times).weights_,
    )
    assert BayesianProMP(basis, blocks=["x", ("y", 2)]).blocks == {"x": 1, "y": 2}
    with pytest.raises(TypeError, match="list of names"):
        BayesianProMP(basis, blocks="xy")
    # stamps in milliseconds
    with pytest.warns(UserWarning, match="milliseconds"):
        BayesianProMP(basis, blocks={"xy": 2}, n_components=1).fit(
            trajs, [np.round(t * 1000) + np.arange(len(t)) for t in times]
        )


def test_derivative_units_are_named(recorded_model):
    model, trajs, times = recorded_model
    s = torch.linspace(0, 1, 3, dtype=torch.float64)
    assert model.trajectory_moments(s, 1).units == "data units per second"
    assert model.trajectory_moments(s).units == "data units"
    phase_model = BayesianProMP(model.basis, blocks={"xy": 2}, n_components=1).fit(trajs)
    with pytest.warns(UserWarning, match="per unit of phase"):
        mom = phase_model.trajectory_moments(s, 2)
    assert mom.units == "data units per unit phase²"


def test_via_point_time_is_in_the_conditioned_movements_clock(recorded_model):
    model, trajs, times = recorded_model
    longest = int(np.argmax([t[-1] for t in times]))
    end = float(times[longest][-1])
    assert end > model.duration_
    vp = tp.ViaPoint("xy", trajs[longest][-1], time=end)
    with pytest.raises(ValueError, match=r"outside the movement.*duration="):
        model.condition_on_via_points([vp])
    cond = model.condition_on_via_points([vp], duration=end)
    by_phase = model.condition_on_via_points([tp.ViaPoint("xy", trajs[longest][-1], phase=1.0)])
    torch.testing.assert_close(
        cond.moments(torch.tensor([1.0])).mean[0], torch.as_tensor(trajs[longest][-1])
    )
    torch.testing.assert_close(cond.mean_weights, by_phase.mean_weights)


def test_log_prob_trajectory_of_a_conditioned_distribution(recorded_model):
    """On the affine subspace of an exact via point: the closed-form conditional (numpy, eq 8-12)
    over the weights, pushed through Ψ, plus noise."""
    model, trajs, times = recorded_model
    cond = model.condition_on_via_points([tp.ViaPoint("xy", [0.5, 1.0], phase=0.5)])
    s = np.linspace(0, 1, 9)
    values = torch.as_tensor(trajs[1][:9])
    got = cond.log_prob_trajectory(values, torch.as_tensor(s), noise=0.01)
    pi, df, loc, S = components(model.predictive_)
    A = model.basis.phase_map(torch.tensor([0.5], dtype=torch.float64), torch.arange(2), 2).numpy()
    y_e = np.array([0.5, 1.0])
    Psi = model.basis.phase_map(torch.as_tensor(s), torch.arange(2), 2).numpy()  # step-major rows
    terms = []
    for k in range(len(pi)):
        SA = S[k] @ A.T
        gram = A @ SA
        r = y_e - A @ loc[k]
        delta = r @ np.linalg.solve(gram, r)
        loc_c = loc[k] + SA @ np.linalg.solve(gram, r)
        S_c = (df[k] + delta) / (df[k] + 2) * (S[k] - SA @ np.linalg.solve(gram, SA.T))
        log_w = np.log(pi[k]) + stats.multivariate_t(A @ loc[k], gram, df=df[k]).logpdf(y_e)
        terms.append(
            (
                log_w,
                stats.multivariate_t(
                    Psi @ loc_c, Psi @ S_c @ Psi.T + 0.01 * np.eye(18), df=df[k] + 2
                ).logpdf(values.numpy().ravel()),
            )
        )
    log_w = np.array([t[0] for t in terms])
    log_w -= logsumexp(log_w)
    ref = logsumexp(log_w + np.array([t[1] for t in terms]))
    assert float(got) == pytest.approx(ref, rel=1e-8)
    with pytest.raises(ValueError, match=r"values must have shape \(\.\.\., n = 9, D = 2\)"):
        cond.log_prob_trajectory(values[:8], torch.as_tensor(s), noise=0.01)
