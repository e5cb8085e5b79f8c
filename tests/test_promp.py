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


def demos(n=12, seed=0, noise=1e-3):
    """Robot joints (7) linear in the goal, can xyz ending at the goal: (n, T, 10) and goals (n, 2)."""
    g = torch.Generator().manual_seed(seed)
    goals = torch.rand(n, 2, generator=g, dtype=torch.float64) * torch.tensor([1.0, 0.6], dtype=torch.float64) \
        + torch.tensor([0.4, -0.3], dtype=torch.float64)
    t = torch.linspace(0, 1, T, dtype=torch.float64)
    mix = torch.randn(2, 7, generator=g, dtype=torch.float64)
    robot = (goals @ mix)[:, None, :] * torch.sin(2 * t)[None, :, None]
    can = torch.stack([goals[:, :1] * t ** 2, goals[:, 1:] * t ** 2, 0.2 * (1 - t).expand(n, -1)], -1)
    traj = torch.cat([robot, can], -1) + noise * torch.randn(n, T, 10, generator=g, dtype=torch.float64)
    return traj, goals


@pytest.fixture(scope="module")
def fitted():
    traj, goals = demos()
    return BayesianProMP(tp.RBFBasis(M, T), n_components=2).fit(traj), traj, goals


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
        Sii, Sio, Soo = Sk[np.ix_(in_rows, in_rows)], Sk[np.ix_(in_rows, out_rows)], Sk[np.ix_(out_rows, out_rows)]
        r = x - mi
        delta = r @ np.linalg.solve(Sii, r)
        log_w = np.log(pi[k]) + stats.multivariate_t(mi, Sii, df=df[k]).logpdf(x)
        cond_scale = (df[k] + delta) / (df[k] + d_in) * (Soo - Sio.T @ np.linalg.solve(Sii, Sio))
        out.append((log_w, df[k] + d_in, mo + Sio.T @ np.linalg.solve(Sii, r), cond_scale))
    log_w = np.array([o[0] for o in out])
    return np.exp(log_w - logsumexp(log_w)), out


def reference_logpdf(weights, comps, y):
    return logsumexp([np.log(w) + stats.multivariate_t(c[2], c[3], df=c[1]).logpdf(y) for w, c in zip(weights, comps)])


# ----------------------------------------------------------------------------- layout and rule
@pytest.mark.parametrize("n,k", [(2, 1), (3, 2), (4, 3), (5, 4), (6, 5), (7, 5), (40, 5)])
def test_paper_component_rule(n, k):
    assert paper_n_components(n) == k


def test_fit_uses_the_component_rule_and_paper_priors():
    traj, _ = demos(n=4)
    model = BayesianProMP(tp.RBFBasis(M, T), **PAPER_MODEL).fit(traj)
    assert model.n_components_ == 3 and model.bgmm_.n_components == 3
    assert model.bgmm_.mean_precision_prior_ == 1e-4
    torch.testing.assert_close(model.bgmm_.covariance_prior_, 0.01 * torch.eye(10 * M, dtype=torch.float64))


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
    cond = model.condition_on_goal(goal, part=part)
    A = model.basis.via_point_map([T - 1], [7, 8], 10).numpy()
    M_map = np.concatenate([np.eye(10 * M)[:7 * M], A])
    weights, comps = reference_condition(model.predictive_, M_map, [7 * M, 7 * M + 1], goal.numpy())
    np.testing.assert_allclose(cond.weights.numpy(), weights, atol=1e-8)
    np.testing.assert_allclose(cond.loc.numpy(), np.stack([c[2] for c in comps]), rtol=1e-7, atol=1e-9)
    if part == "full":
        y = cond.loc[0].numpy() + 0.01
        assert float(cond.log_prob(torch.as_tensor(y))) == pytest.approx(reference_logpdf(weights, comps, y), rel=1e-8)


def test_goal_joint_last_dims_are_the_via_point(fitted):
    model, _, _ = fitted
    joint = model.goal_joint()
    A = model.basis.via_point_map([T - 1], [7, 8], 10)
    torch.testing.assert_close(joint.loc[..., -2:], model.predictive_.loc @ A.T)
    torch.testing.assert_close(joint.loc[..., :-2], model.predictive_.loc[..., :7 * M])
    assert model.goal_joint() is joint  # cached


def test_condition_on_block_matches_numpy_reference(fitted):
    model, traj, _ = fitted
    w_robot = model.weights_[2, :7 * M] * 1.01
    cond = model.condition_on_block("robot", w_robot)
    rows_in = list(range(7 * M))
    weights, comps = reference_condition(model.predictive_, np.eye(10 * M), rows_in, w_robot.numpy())
    np.testing.assert_allclose(cond.weights.numpy(), weights, atol=1e-8)
    np.testing.assert_allclose(cond.loc.numpy(), np.stack([c[2] for c in comps]), rtol=1e-7, atol=1e-9)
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
    np.testing.assert_allclose((marg.scale_tril @ marg.scale_tril.mT).numpy(), S[:, idx][:, :, idx], rtol=1e-10)


# ----------------------------------------------------------------------------- MAP movements
def test_map_weights_is_a_mode(fitted):
    model, _, goals = fitted
    queries = goals[:4] + 0.03
    cond = model.condition_on_goal(queries)
    w = model.map_weights(queries)
    lp = cond.log_prob(w)
    at_means = cond.log_prob(cond.loc.movedim(-2, 0))  # (K, 4)
    assert bool((lp >= at_means.max(0).values - 1e-9).all())
    w_ = w.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(cond.log_prob(w_).sum(), w_)
    assert float(grad.abs().max()) < 1e-6 * float(torch.autograd.grad(cond.log_prob(w_ + 0.01).sum(), w_)[0].abs().max())
    for scale in (1e-3, 1e-2):  # no nearby point is better
        bumped = w + scale * torch.randn(16, *w.shape, generator=torch.Generator().manual_seed(1), dtype=w.dtype)
        assert bool((cond.log_prob(bumped) <= lp).all())


def test_goal_policy_reproduces_a_linear_demonstrator():
    traj, goals = demos(n=12, seed=3, noise=1e-4)
    model = BayesianProMP(tp.RBFBasis(M, T), n_components=1, covariance_prior=1e-6).fit(traj)
    replay = model.basis.trajectory(model.weights_[:3])[..., :7]  # the demos as the basis represents them
    goals_seen = model.basis.trajectory(model.weights_[:3])[:, -1, 7:9]
    policy = model.goal_policy(goals_seen)
    err = (policy - replay).abs().max() / replay.abs().max()
    assert float(err) < 0.01  # exact linear relation, weak prior: the conditional mean is the regression
    assert policy.shape == (3, T, 7)
    torch.testing.assert_close(model.map_trajectory(goals_seen), policy)


def test_fit_is_deterministic(fitted):
    model, traj, goals = fitted
    again = BayesianProMP(tp.RBFBasis(M, T), n_components=2).fit(traj)
    assert torch.equal(again.goal_policy(goals[:2]), model.goal_policy(goals[:2]))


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
    assert torch.equal(loaded.goal_policy(goals[:2]), model.goal_policy(goals[:2]))
    assert loaded.bgmm_.lower_bounds_ == model.bgmm_.lower_bounds_


def test_load_rejects_other_files(tmp_path):
    from safetensors.torch import save_file
    save_file({"x": torch.zeros(2)}, str(tmp_path / "other.safetensors"))
    with pytest.raises(ValueError, match="not a saved BayesianProMP"):
        BayesianProMP.load(tmp_path / "other.safetensors")


# ----------------------------------------------------------------------------- bad input
def test_bad_trajectories():
    model = BayesianProMP(tp.RBFBasis(M, T))
    traj, _ = demos(n=3)
    with pytest.raises(ValueError, match="at least 2 demonstrations"):
        model.fit(traj[:1])
    with pytest.raises(ValueError, match=r"demos\[1\] has 9 columns"):  # lists of any lengths fit, same width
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
        BayesianProMP(tp.RBFBasis(M, T), n_components=0)


def test_bad_block_names_list_the_valid_ones(fitted):
    model, _, goals = fitted
    for call in (lambda: model.block_index("gripper"), lambda: model.marginal("can"),
                 lambda: model.condition_on_goal(goals[0], block="can"),
                 lambda: model.condition_on_goal(goals[0], output="arm"),
                 lambda: model.condition_on_block("arm", torch.zeros(7 * M))):
        with pytest.raises(ValueError, match=r"valid block names are \['robot', 'object'\]"):
            call()
    with pytest.raises(ValueError, match="must differ"):
        model.goal_joint(block="robot", output="robot")
    with pytest.raises(ValueError, match=r"goals must have shape \(n, 2\)"):
        model.goal_policy(torch.zeros(3))
    with pytest.raises(ValueError, match=r"goal must have shape \(\.\.\., 2\)"):
        model.condition_on_goal(torch.zeros(4, 3))
    with pytest.raises(ValueError, match="goal contains"):
        model.condition_on_goal(torch.tensor([[0.0, float("nan")]]))
    with pytest.raises(ValueError, match="weights must have trailing dimension"):
        model.condition_on_block("object", torch.zeros(3 * M + 1))
    with pytest.raises(ValueError, match="weights contains"):
        model.condition_on_block("object", torch.full((3 * M,), float("inf")))


def test_warm_start_refit_continues_from_the_previous_fit():
    traj, _ = demos(n=12, seed=5)
    model = BayesianProMP(tp.RBFBasis(M, T), n_components=2, covariance_prior=0.01, reg_covar=1e-6,
                          warm_start=True).fit(traj[:10])
    first = model.bgmm_
    model.fit(traj)
    assert model.bgmm_ is first and model.weights_.shape[0] == 12
    # reference: sklearn's warm start on the same weights
    from sklearn.mixture import BayesianGaussianMixture
    W = model.weights_.numpy()
    sk = BayesianGaussianMixture(n_components=2, covariance_prior=0.01 * np.eye(W.shape[1]), mean_precision_prior=1e-4,
                                 random_state=0, warm_start=True)
    sk.fit(W[:10])
    sk.fit(W)
    ref = tp.BayesianGMM.from_sklearn(sk).predictive().log_prob(model.weights_)
    torch.testing.assert_close(model.predictive_.log_prob(model.weights_), ref, rtol=1e-8, atol=0)
