"""Tests of torchpromp.active: objectives vs the naive path and finite differences, PCA plane,
EER properties, modalities, Alg 3 and the baselines."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats
import torch

import torchpromp as tp
import torchpromp.entropy as ent
from torchpromp import active
from torchpromp.basis import RBFBasis
from torchpromp.distributions import StudentTMixture

M, D, N_STEPS = 3, 10, 20


_TASK = object()  # the task's robot block (the default output)


class FakeModel:
    """A fitted-model stand-in over a random Student-t mixture (robot 7·M dims, object 3·M dims)."""

    def __init__(self, seed: int = 0, K: int = 3, N: int = 6):
        g = torch.Generator().manual_seed(seed)
        self.basis = RBFBasis(n_basis=M, n_steps=N_STEPS)
        d = D * M
        self.weights_ = torch.randn(N, d, generator=g, dtype=torch.float64)
        loc = self.weights_[:K] + 0.1 * torch.randn(K, d, generator=g, dtype=torch.float64)
        tril = 0.05 * torch.randn(K, d, d, generator=g, dtype=torch.float64).tril(-1)
        tril = tril + torch.diag_embed(
            0.3 + 0.2 * torch.rand(K, d, generator=g, dtype=torch.float64)
        )
        weights = torch.softmax(torch.randn(K, generator=g, dtype=torch.float64), -1)
        df = 3.0 + 5 * torch.rand(K, generator=g, dtype=torch.float64)
        self.predictive_ = StudentTMixture(weights, df, loc, tril)

    def block_index(self, name):
        return torch.arange(0, 7 * M) if name == "robot" else torch.arange(7 * M, D * M)

    def marginal(self, name):
        return self.predictive_.marginal(self.block_index(name))

    @staticmethod
    def _spec(goal, output):
        """A Task gives its goal and robot block; a Goal needs an output (as BayesianProMP)."""
        if isinstance(goal, tp.Task):
            return goal.goal, goal.robot if output is _TASK else output
        return goal, output

    def goal_map(self, goal, output=_TASK):
        goal, output = self._spec(goal, output)
        A_goal = self.via_point_map(goal)
        eye = torch.eye(D * M, dtype=torch.float64)
        return torch.cat([eye if output is None else eye[self.block_index(output)], A_goal])

    def goal_joint(self, goal, output=_TASK, noise=0.0):
        return self.predictive_.affine(self.goal_map(goal, output), noise=noise)

    def condition_on_block(self, name, weights, part="full"):
        return self.predictive_.condition(self.block_index(name), weights, part=part)

    def via_point_map(self, goal):
        goal = goal.goal if isinstance(goal, tp.Task) else goal
        return self.basis.via_point_map([goal.step], [7 + d for d in goal.dims], D)

    def map_weights(self, values, goal, output=_TASK):
        joint = self.goal_joint(goal, output)
        q = len((goal.goal if isinstance(goal, tp.Task) else goal).dims)
        n = joint.event_shape[-1] - q
        return joint.condition(list(range(n, n + q)), values).mode

    def goal_policy(self, goals, goal, output=_TASK):
        return torch.stack(
            [self.basis.trajectory(self.map_weights(g, goal, output)) for g in goals]
        )


@pytest.fixture(scope="module")
def model():
    return FakeModel()


BLOCKS = {"robot": 7, "object": 3}
BOX = torch.tensor([[0.35, -0.3], [1.5, 0.3]], dtype=torch.float64)
#: The layout the fake model has (its n_steps), and the real model's (30 steps).
TASK = tp.Task(
    blocks=BLOCKS, robot="robot", goal=("object", (0, 1)), goal_bounds=BOX, n_steps=N_STEPS
)
REAL_TASK = TASK.replace(n_steps=30)

GOALS = torch.tensor([[0.5, 0.0], [1.2, -0.2], [0.9, 0.25]], dtype=torch.float64)


# ------------------------------------------------------------------------------- search spaces


def test_pca_plane_matches_sklearn():
    from sklearn.decomposition import PCA

    x = np.random.default_rng(0).normal(size=(12, 6)) * np.array([3, 2, 1, 0.5, 0.2, 0.1])
    plane = active.pca_plane(torch.as_tensor(x))
    pca = PCA(2).fit(x)
    np.testing.assert_allclose(
        np.abs(pca.components_ @ plane.directions.numpy()), np.eye(2), atol=1e-10
    )
    np.testing.assert_allclose(plane.std.numpy(), np.sqrt(pca.explained_variance_), rtol=1e-10)
    np.testing.assert_allclose(plane.mean.numpy(), x.mean(0), atol=1e-12)
    z = plane.project(torch.as_tensor(x))
    np.testing.assert_allclose(np.abs(z.numpy()), np.abs(pca.transform(x)), atol=1e-10)
    assert torch.allclose(plane.bounds, torch.stack([-3 * plane.std, 3 * plane.std]))


def test_pca_plane_two_points_is_orthonormal_with_floored_std():
    x = torch.tensor([[0.0, 1.0, 2.0, 3.0], [1.0, 1.0, 0.0, 3.0]], dtype=torch.float64)
    plane = active.pca_plane(x)
    u = plane.directions
    assert torch.allclose(u.T @ u, torch.eye(2, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(u[:, 0].abs(), (x[1] - x[0]).abs() / (x[1] - x[0]).norm())
    assert plane.std[1] == pytest.approx(0.05 * float(plane.std[0]))
    assert plane.std[0] == pytest.approx(float((x[1] - x[0]).norm()) / math.sqrt(2))


def test_pca_plane_bad_input():
    with pytest.raises(ValueError, match="N >= 2"):
        active.pca_plane(torch.zeros(1, 4))
    with pytest.raises(ValueError, match="zero spread"):
        active.pca_plane(torch.ones(3, 4))


# ------------------------------------------------------------------------------- objectives


def test_imitation_objective_matches_naive_path(model):
    obj = active.ImitationObjective(model, TASK)
    joint = model.goal_joint(tp.Goal("object", (0, 1)), "robot")
    d = joint.event_shape[-1]
    naive = torch.stack(
        [
            ent.lower_bound(joint.condition([d - 2, d - 1], g, part="epistemic").moment_match())
            for g in GOALS
        ]
    )
    assert torch.allclose(obj(GOALS), naive, rtol=1e-9, atol=1e-9)
    assert torch.equal(obj.bounds, TASK.goal_bounds)


def test_imitation_objective_gradient_matches_finite_differences(model):
    obj = active.ImitationObjective(model, TASK)
    g = GOALS.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: obj(x), (g,), eps=1e-6, atol=1e-5)


def test_intrinsic_objective_entropy_matches_naive_path(model):
    obj = active.IntrinsicObjective(model, task=TASK, beta=0.0)
    z = torch.tensor([[0.0, 0.0], [1.0, -0.5], [-2.0, 1.0]], dtype=torch.float64) * obj.plane.std
    w = obj.plane.mean + z @ obj.plane.directions.T
    robot = model.block_index("robot")
    naive = torch.stack(
        [
            ent.lower_bound(model.predictive_.condition(robot, wi, part="epistemic").moment_match())
            for wi in w
        ]
    )
    assert torch.allclose(obj(z), naive, rtol=1e-9, atol=1e-9)


def test_intrinsic_density_term_against_scipy(model):
    obj = active.IntrinsicObjective(model, task=TASK, beta=1.0)
    mix = model.marginal("robot")
    u, mean = obj.plane.directions, obj.plane.mean
    z = torch.tensor([[0.1, -0.2], [1.0, 0.5]], dtype=torch.float64)
    ref = np.zeros(len(z))
    for w, df, loc, tril in zip(mix.weights, mix.df, mix.loc, mix.scale_tril):
        shape = (u.T @ tril @ tril.T @ u).numpy()
        ref += float(w) * scipy.stats.multivariate_t(
            ((loc - mean) @ u).numpy(), shape, df=float(df)
        ).pdf(z.numpy())
    np.testing.assert_allclose(obj.density_term(z).numpy(), np.log(ref), rtol=1e-9)
    raw = active.IntrinsicObjective(model, task=TASK, density="raw")
    np.testing.assert_allclose(raw.density_term(z).numpy(), ref, rtol=1e-9)


def test_intrinsic_density_rescaled_to_entropy_range(model):
    obj = active.IntrinsicObjective(model, task=TASK, beta=2.0, grid_size=11)
    grid = active.box_grid(obj.bounds, 11)
    h, r = obj.entropy(grid), obj.scale * obj.density_term(grid)
    assert float(r.max() - r.min()) == pytest.approx(float(h.max() - h.min()), rel=1e-9)
    assert torch.allclose(obj(grid), h + 2.0 * r)


def test_intrinsic_objective_gradient_matches_finite_differences(model):
    obj = active.IntrinsicObjective(model, task=TASK)
    z = (
        torch.tensor([[0.3, -0.4], [-1.0, 1.2]], dtype=torch.float64) * obj.plane.std
    ).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: obj(x), (z,), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"beta": -0.1}, "beta"), ({"density": "linear"}, "density"), ({"alpha": 1.5}, "alpha")],
)
def test_intrinsic_objective_bad_input(model, kwargs, match):
    with pytest.raises(ValueError, match=match):
        active.IntrinsicObjective(model, task=TASK, **kwargs)


def test_objectives_reject_wrong_query_shape(model):
    with pytest.raises(ValueError, match="goals"):
        active.ImitationObjective(model, TASK)(torch.zeros(4, 3))
    with pytest.raises(TypeError, match="task must be a torchpromp.Task"):
        active.ImitationObjective(model, None)


def test_objectives_work_with_every_optimizer(model):
    from torchpromp import optim

    obj = active.ImitationObjective(model, TASK)
    grid = active.box_grid(obj.bounds, 41)
    best = float(obj(grid).max())
    x, f = optim.maximize(obj, obj.bounds, method="gradient", seed=0)
    assert (x >= obj.bounds[0] - 1e-12).all() and (x <= obj.bounds[1] + 1e-12).all()
    assert f >= best - 1e-6 * abs(best)
    assert f == pytest.approx(float(obj(x[None])), rel=1e-9)


# ------------------------------------------------------------------------------- modalities, baselines


class RecordingOracle:
    def __init__(self):
        self.goals = []

    def demonstrate(self, goal):
        self.goals.append(torch.as_tensor(goal))
        return torch.zeros(N_STEPS, D, dtype=torch.float64)


class EchoEnv:
    """Returns the commanded joints and a can resting at (1, 2, 0)."""

    def rollout(self, joint_traj):
        can = torch.tensor([1.0, 2.0, 0.0], dtype=torch.float64).expand(len(joint_traj), 3)
        return torch.cat([torch.as_tensor(joint_traj), can], -1)


def test_imitation_modality_active_proposes_objective_maximum(model):
    oracle = RecordingOracle()
    modality = active.ImitationModality(oracle, task=TASK)
    proposal = modality.propose(model, torch.Generator().manual_seed(0))
    obj = active.ImitationObjective(model, TASK)
    grid_best = float(obj(active.box_grid(obj.bounds, 41)).max())
    assert proposal.value >= grid_best - 1e-6 * abs(grid_best)
    assert proposal.value == pytest.approx(float(obj(proposal.query[None])), rel=1e-9)
    assert proposal.w_new.shape == (D * M,)
    # the predicted demonstration brings the object to the goal (via-point conditioning is exact)
    assert torch.allclose(
        model.basis.trajectory(proposal.w_new)[-1, 7:9], proposal.query, atol=1e-8
    )
    traj = modality.execute(proposal)
    assert traj.shape == (N_STEPS, D) and torch.equal(oracle.goals[0], proposal.query)


def test_imitation_random_goal_is_uniform_in_box():
    gen = torch.Generator().manual_seed(1)
    task = TASK.replace(goal_bounds=torch.tensor([[0.0, -1.0], [2.0, 1.0]]))
    goals = torch.stack([active.random_goal(task, gen) for _ in range(2000)])
    assert (goals[:, 0] >= 0).all() and (goals[:, 0] <= 2).all() and (goals[:, 1].abs() <= 1).all()
    for j, (lo, hi) in enumerate([(0.0, 2.0), (-1.0, 1.0)]):
        assert scipy.stats.kstest(goals[:, j].numpy(), "uniform", args=(lo, hi - lo)).pvalue > 1e-3


def test_min_likelihood_goal_minimises_goal_marginal(model):
    goal = active.min_likelihood_goal(model, TASK)
    marginal = active.goal_marginal(model, TASK)
    grid = TASK.grid(41)
    assert float(marginal.log_prob(goal)) <= float(marginal.log_prob(grid).min()) + 1e-6
    modality = active.ImitationModality(RecordingOracle(), selection="min_likelihood", task=TASK)
    assert torch.allclose(
        modality.propose(model, torch.Generator().manual_seed(0)).query, goal, atol=1e-6
    )


def test_random_robot_weights_follow_marginal(model):
    gen = torch.Generator().manual_seed(0)
    samples = torch.stack([active.random_robot_weights(model, TASK, gen) for _ in range(800)])
    marg = model.marginal("robot")
    se = (marg.variance / 800).sqrt()
    assert ((samples.mean(0) - marg.mean).abs() < 5 * se).all()


def test_intrinsic_modality_clips_and_records_measured_can(model):
    limits = torch.tensor([[-0.1] * 7, [0.1] * 7], dtype=torch.float64)
    modality = active.IntrinsicModality(
        EchoEnv(), joint_limits=limits, limit_policy="clip", task=TASK
    )
    proposal = modality.propose(model, torch.Generator().manual_seed(0))
    obj = active.IntrinsicObjective(model, task=TASK)
    assert (proposal.query.abs() <= obj.bounds[1] + 1e-12).all()
    assert torch.allclose(
        proposal.w_new[model.block_index("robot")], obj.robot_weights(proposal.query), atol=1e-10
    )
    traj = modality.execute(proposal)
    assert traj.shape == (N_STEPS, D)
    assert (traj[:, :7].abs() <= 0.1 + 1e-12).all()
    assert torch.equal(traj[-1, 7:], torch.tensor([1.0, 2.0, 0.0], dtype=torch.float64))
    random = active.IntrinsicModality(EchoEnv(), selection="random", task=TASK).propose(
        model, torch.Generator().manual_seed(0)
    )
    assert random.query.numel() == 0 and math.isnan(random.value)


def test_goal_feedback_modality_executes_map_policy(model):
    modality = active.GoalFeedbackModality(EchoEnv(), task=TASK)
    proposal = modality.propose(model, torch.Generator().manual_seed(0))
    expected = model.goal_policy(proposal.query[None], tp.Goal("object", (0, 1)), "robot")[0]
    assert torch.allclose(proposal.robot_trajectory, expected)
    assert torch.allclose(modality.execute(proposal)[:, :7], expected)
    assert not modality.is_demonstration


@pytest.mark.parametrize(
    "make, match",
    [
        (
            lambda: active.ImitationModality(RecordingOracle(), selection="greedy", task=TASK),
            "selection",
        ),
        (lambda: active.IntrinsicModality(EchoEnv(), beta=-1.0, task=TASK), "beta"),
        (lambda: active.IntrinsicModality(EchoEnv(), density="sqrt", task=TASK), "density"),
        (lambda: active.IntrinsicModality(EchoEnv(), beta=float("inf"), task=TASK), "beta"),
        (lambda: active.IntrinsicModality(EchoEnv(), optimizer="adam", task=TASK), "optimizer"),
        (
            lambda: active.ImitationModality(RecordingOracle(), optimizer="adam", task=TASK),
            "optimizer",
        ),
        (lambda: active.ImitationModality(RecordingOracle(), alpha=1.0, task=TASK), "alpha"),
        (lambda: active.GoalFeedbackModality(EchoEnv(), alpha=0.0, task=TASK), "alpha"),
        (lambda: active.ImitationModality(RecordingOracle(), price=-1.0, task=TASK), "price"),
    ],
)
def test_modalities_bad_input(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_the_active_layer_requires_a_task(model):
    for call in (
        lambda: active.GoalFeedbackModality(EchoEnv(), task=None),
        lambda: active.ImitationModality(RecordingOracle(), task=None),
        lambda: active.random_goal(None),
        lambda: active.goal_marginal(model, None),
        lambda: active.expected_entropy(model, None, None),
    ):
        with pytest.raises(TypeError, match="task must be a torchpromp.Task"):
            call()


# ------------------------------------------------------------------------------- with the real model


def _real_model(n: int = 7, seed: int = 0):
    promp = pytest.importorskip("torchpromp.promp")
    from torchpromp.experiments.demo import SyntheticOracle

    oracle = SyntheticOracle(n_steps=30, seed=seed)
    gen = torch.Generator().manual_seed(seed)
    bounds = REAL_TASK.goal_bounds
    goals = bounds[0] + torch.rand(n, 2, generator=gen, dtype=torch.float64) * (
        bounds[1] - bounds[0]
    )
    trajs = torch.stack([oracle.demonstrate(g) for g in goals])
    basis = RBFBasis(n_basis=4, n_steps=30)
    return promp.BayesianProMP(basis, blocks=BLOCKS, random_state=seed).fit(trajs), oracle, trajs


@pytest.fixture(scope="module")
def real():
    return _real_model()


GRID = REAL_TASK.grid(4)


def test_expected_entropy_is_grid_mean_of_naive_bound(real):
    model, _, _ = real
    joint = model.goal_joint(tp.Goal("object", (0, 1)), "robot")
    d = joint.event_shape[-1]
    naive = [
        float(ent.lower_bound(joint.condition([d - 2, d - 1], g, part="epistemic").moment_match()))
        for g in GRID
    ]
    assert active.expected_entropy(model, GRID, REAL_TASK) == pytest.approx(
        float(np.mean(naive)), rel=1e-9
    )


def test_alg1_bound_is_built_once_per_fit_and_rebuilt_after_a_refit():
    model, _, trajs = _real_model(n=6, seed=3)
    first = active.ImitationObjective(model, REAL_TASK)
    box = torch.tensor([[0.4, -0.2], [1.0, 0.2]], dtype=torch.float64)
    again = active.ImitationObjective(model, REAL_TASK.replace(goal_bounds=box))
    assert again._bound is first._bound  # shared: Alg 3's proposal and EE(W)
    assert again.bounds.tolist() == [[0.4, -0.2], [1.0, 0.2]]  # the box is the caller's, not cached
    assert active.ImitationObjective(model, REAL_TASK, alpha=0.3)._bound is not first._bound
    before = first(GRID)
    model.fit(trajs[:5])  # a refit replaces predictive_
    refit = active.ImitationObjective(model, REAL_TASK)
    assert refit._bound is not first._bound
    fresh = active.ImitationObjective(
        type(model)(model.basis, blocks=BLOCKS, random_state=3).fit(trajs[:5]), REAL_TASK
    )
    torch.testing.assert_close(refit(GRID), fresh(GRID), rtol=0, atol=0)
    assert not torch.equal(refit(GRID), before)


def test_eer_equals_independent_refit_and_leaves_model_untouched(real):
    from torchpromp.promp import BayesianProMP

    model, _, _ = real
    before = model.predictive_.loc.clone()
    w_new = model.weights_[0] + 0.3
    eer = float(active.expected_entropy_reduction(model, w_new, GRID, REAL_TASK))
    fresh = BayesianProMP(model.basis, blocks=BLOCKS, random_state=model.random_state).fit_weights(
        torch.cat([model.weights_, w_new[None]])
    )
    expected = active.expected_entropy(model, GRID, REAL_TASK) - active.expected_entropy(
        fresh, GRID, REAL_TASK
    )
    assert eer == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert torch.equal(model.predictive_.loc, before) and model.weights_.shape[0] == 7
    batch = active.expected_entropy_reduction(
        model, torch.stack([w_new, model.weights_[1]]), GRID, REAL_TASK
    )
    assert batch.shape == (2,) and float(batch[0]) == pytest.approx(eer, rel=1e-12)


def test_eer_of_alg1_demo_exceeds_eer_of_a_repeated_demo(real):
    model, oracle, _ = real
    modality = active.ImitationModality(oracle, task=REAL_TASK)
    proposal = modality.propose(model, torch.Generator().manual_seed(0))
    eer_new = modality.expected_entropy_reduction(model, proposal, GRID)
    eer_repeat = float(active.expected_entropy_reduction(model, model.weights_[0], GRID, REAL_TASK))
    assert eer_new > eer_repeat


def test_il_proposal_predicts_a_demo_reaching_the_goal(real):
    model, oracle, _ = real
    proposal = active.ImitationModality(oracle, task=REAL_TASK).propose(
        model, torch.Generator().manual_seed(0)
    )
    final = model.basis.trajectory(proposal.w_new)[-1, 7:9]
    assert torch.allclose(final, proposal.query, atol=1e-5)


def test_choose_modality_consistent_and_price_flips_choice(real):
    model, oracle, _ = real
    mods = [
        active.ImitationModality(oracle, task=REAL_TASK),
        active.IntrinsicModality(EchoEnv(), task=REAL_TASK),
    ]
    choice = active.choose_modality(mods, model, torch.Generator().manual_seed(0), GRID)
    again = active.choose_modality(mods, model, torch.Generator().manual_seed(0), GRID)
    assert choice.eers == again.eers and choice.index == again.index
    assert choice.index == int(np.argmax(choice.eers))
    assert choice.margin == pytest.approx(abs(choice.eers[0] - choice.eers[1]))
    for m, p, e in zip(mods, choice.proposals, choice.eers):
        assert m.expected_entropy_reduction(model, p, GRID) == pytest.approx(e, rel=1e-9)
    mods[choice.index].price = choice.margin + 1.0
    flipped = active.choose_modality(mods, model, torch.Generator().manual_seed(0), GRID)
    assert flipped.index == 1 - choice.index
    assert flipped.scores[flipped.index] - flipped.scores[choice.index] == pytest.approx(
        1.0, rel=1e-9
    )


def test_learner_counts_demos_and_trials(real):
    from torchpromp.promp import BayesianProMP

    model, oracle, trajs = real
    make = lambda d: BayesianProMP(model.basis, blocks=BLOCKS, random_state=0).fit(d)  # noqa: E731
    mods = {
        "imitation": active.ImitationModality(oracle, task=REAL_TASK),
        "intrinsic": active.IntrinsicModality(EchoEnv(), task=REAL_TASK),
    }
    records = (
        active.Learner(
            None,
            trajs[:3],
            mods,
            "random",
            make_model=make,
            n_iterations=6,
            seed=3,
            p_intrinsic=0.5,
            evaluate=lambda m: {"n": int(m.weights_.shape[0])},
        )
        .run()
        .records
    )
    assert [r["iteration"] for r in records] == list(range(7))
    assert [r["n"] for r in records] == list(range(3, 10))
    for r in records[1:]:
        assert r["n_demos"] + r["n_trials"] == r["n"]
    assert {r["modality"] for r in records[1:]} == {"imitation", "intrinsic"}
    active_records = (
        active.Learner(
            None, trajs[:3], mods, "active", make_model=make, n_iterations=1, goal_grid=GRID
        )
        .run()
        .records
    )
    assert {"eer_imitation", "eer_intrinsic", "margin"} <= set(active_records[1])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"strategy": "greedy"}, "strategy"),
        ({"n_init": 1}, "initial demonstrations"),
        ({"p_intrinsic": 1.5}, "p_intrinsic"),
    ],
)
def test_learner_bad_input(real, kwargs, match):
    model, oracle, trajs = real
    args = dict(strategy="imitation", n_init=3, p_intrinsic=0.36) | kwargs
    with pytest.raises(ValueError, match=match):
        active.Learner(
            None,
            trajs[: args["n_init"]],
            {"imitation": active.ImitationModality(oracle, task=REAL_TASK)},
            args["strategy"],
            make_model=lambda d: None,
            n_iterations=2,
            p_intrinsic=args["p_intrinsic"],
        )


def test_learner_rejects_nan_trajectories(real):
    model, oracle, trajs = real
    bad = trajs[:3].clone()
    bad[1, 5, 2] = float("nan")
    with pytest.raises(ValueError, match="trajectories"):
        active.Learner(
            None,
            bad,
            {"imitation": active.ImitationModality(oracle, task=REAL_TASK)},
            "imitation",
            make_model=lambda d: None,
            n_iterations=2,
        )


@pytest.mark.parametrize("n", [3, 7])
def test_batched_refits_equal_one_by_one(n):
    model, _, _ = _real_model(n)
    w_new = torch.stack([model.weights_[0] + 0.3, model.weights_[2] - 0.2, model.weights_.mean(0)])
    batched = active.expected_entropy_reduction(model, w_new, GRID, REAL_TASK)
    ee = active.expected_entropy(model, GRID, REAL_TASK)
    loop = [
        ee - active.expected_entropy(active.refit_with(model, w), GRID, REAL_TASK) for w in w_new
    ]
    assert torch.allclose(batched, torch.tensor(loop, dtype=torch.float64), rtol=1e-8, atol=1e-8)


def test_rate_limit_respects_step_and_keeps_slow_trajectories():
    t = torch.linspace(0, 1, 200, dtype=torch.float64)[:, None]
    slow = torch.cat([0.1 * t, -0.2 * t], -1)
    limit = torch.tensor([0.01, 0.01], dtype=torch.float64)
    assert torch.equal(active.rate_limit(slow, limit), slow)
    fast = torch.cat([torch.sin(20 * t), (t > 0.5).double()], -1)
    out = active.rate_limit(fast, limit)
    assert (out.diff(dim=0).abs() <= limit + 1e-15).all()
    assert torch.equal(out[0], fast[0])
    # the follower lags behind a step and then reaches it (101 steps at 0.01 per step)
    assert float(out[-1, 1]) == pytest.approx(1.0)


def test_intrinsic_modality_rate_limits_execution(model):
    modality = active.IntrinsicModality(
        EchoEnv(), velocity_limits=[0.24] * 7, dt=1 / 240, limit_policy="clip", task=REAL_TASK
    )
    proposal = modality.propose(model, torch.Generator().manual_seed(0))
    traj = modality.execute(proposal)
    assert (traj[:, :7].diff(dim=0).abs() <= 1e-3 + 1e-12).all()
    with pytest.raises(ValueError, match="velocity_limits"):
        active.IntrinsicModality(EchoEnv(), velocity_limits=[0.0] * 7, task=REAL_TASK)


@pytest.mark.parametrize(
    "grid",
    [
        torch.zeros(4, 3, dtype=torch.float64),
        torch.zeros(4, dtype=torch.float64),
        torch.tensor([[0.5, float("nan")]], dtype=torch.float64),
    ],
)
def test_goal_grid_argument_is_validated(model, grid):
    with pytest.raises(ValueError, match="goal_grid"):
        active.expected_entropy(model, grid, TASK)
