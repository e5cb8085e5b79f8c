"""Tests of the GP baseline (goal -> ProMP weights regression and its query rules)."""

from __future__ import annotations

import pytest
import torch

import torchpromp as tp

pytest.importorskip("botorch")
from torchpromp.active.gp_baseline import GPGoalPolicy, GPImitationModality, gp_query_objective  # noqa: E402

T = 30
BOUNDS = torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=torch.float64)


def _demo(goal: torch.Tensor) -> torch.Tensor:
    t = torch.linspace(0, 1, T, dtype=torch.float64)
    arm = torch.stack([goal[0] * t**2, goal[1] * torch.sin(3 * t)], -1)
    tool = torch.stack([goal[0] * t, goal[1] * t], -1)  # the tool ends at the goal
    return torch.cat([arm, tool], -1)


@pytest.fixture(scope="module")
def fitted():
    goals = torch.rand(6, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    demos = torch.stack([_demo(g) for g in goals])
    basis = tp.RBFBasis(n_basis=6, n_steps=T)
    return (
        GPGoalPolicy(basis, {"arm": 2, "tool": 2}, "arm", ("tool", (0, 1))).fit(demos),
        goals,
        demos,
    )


def test_policy_interpolates_its_demonstrations(fitted):
    gp, goals, demos = fitted
    assert torch.allclose(gp.goals_, goals)  # achieved goals read from the tool block
    basis_only = gp.basis.trajectory(gp.basis.fit(demos[..., :2]))
    assert (gp.goal_policy(goals) - basis_only).abs().max() < 0.05 * demos[..., :2].abs().max()


def test_variance_grows_away_from_the_data(fitted):
    gp, goals, _ = fitted
    far = torch.tensor([[3.0, 3.0]], dtype=torch.float64)
    assert gp.posterior_variance(far) > 10 * gp.posterior_variance(goals).max()


def test_nipv_equals_the_closed_form_variance_reduction(fitted):
    """qNIPV at x = -mean_p sum_j [var_j(p) - cov_j(p, x)^2 / (var_j(x) + noise_j)], noise in data units."""
    from botorch.acquisition.objective import ScalarizedPosteriorTransform
    from torch.quasirandom import SobolEngine

    gp, _, _ = fitted
    objective = gp_query_objective(gp, BOUNDS, "nipv", n_mc=64)
    points = SobolEngine(2, scramble=True, seed=gp.seed).draw(64, dtype=torch.float64)
    x = torch.tensor([[0.5, 0.5], [0.9, 0.1]], dtype=torch.float64)
    m = gp.components_.shape[0]
    std = gp.gp_.outcome_transform.stdvs.reshape(-1)
    noise = gp.gp_.likelihood.noise.reshape(-1) * std**2
    with torch.no_grad():
        got = objective(x)
        for i, xi in enumerate(x):
            both = torch.cat([points, xi[None]])
            total = torch.zeros(64, dtype=torch.float64)
            for j in range(m):
                one_hot = ScalarizedPosteriorTransform(weights=torch.eye(m, dtype=torch.float64)[j])
                cov = gp.gp_.posterior(both, posterior_transform=one_hot).mvn.covariance_matrix
                total += cov.diagonal()[:-1] - cov[:-1, -1] ** 2 / (cov[-1, -1] + noise[j])
            assert float(got[i]) == pytest.approx(float(-total.mean()), rel=1e-6)


@pytest.mark.slow  # > 25 s on 2 busy cores; CI runs the slow tests
def test_modality_proposes_inside_the_box_deterministically(fitted):
    gp, _, _ = fitted

    class Oracle:
        def demonstrate(self, goal):
            return _demo(goal)

    for rule in ("variance", "nipv"):
        modality = GPImitationModality(Oracle(), BOUNDS, rule=rule)
        a = modality.propose(gp, torch.Generator().manual_seed(1))
        b = modality.propose(gp, torch.Generator().manual_seed(1))
        assert torch.equal(a.query, b.query)
        assert ((a.query >= 0) & (a.query <= 1)).all()
        assert modality.execute(a).shape == (T, 4)
    # the variance rule's choice has no smaller variance than any of 200 random goals
    best = GPImitationModality(Oracle(), BOUNDS).propose(gp, torch.Generator().manual_seed(2))
    rand = torch.rand(200, 2, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    with torch.no_grad():
        assert gp.posterior_variance(best.query[None]) >= gp.posterior_variance(rand).max() - 1e-9


@pytest.mark.parametrize(
    "call, exc, match",
    [
        (lambda b: GPGoalPolicy(b, {"a": 1, "g": 1}, "arm", ("g", (0,))), ValueError, "output"),
        (lambda b: GPGoalPolicy(b, {"a": 1, "g": 1}, "a", ("x", (0,))), ValueError, "goal block"),
        (lambda b: GPGoalPolicy(b, {"a": 1, "g": 1}, "a", ("g", (1,))), ValueError, "goal dims"),
        (
            lambda b: GPGoalPolicy(b, {"a": 1, "g": 1}, "a", ("g", (0,)), n_pca=0),
            ValueError,
            "n_pca",
        ),
        (
            lambda b: GPGoalPolicy(b, {"a": 1, "g": 1}, "a", ("g", (0,))).fit(torch.zeros(1, T, 2)),
            ValueError,
            "trajectories",
        ),
        (
            lambda b: GPGoalPolicy(b, {"a": 1, "g": 1}, "a", ("g", (0,))).goal_policy(
                torch.zeros(1, 1)
            ),
            Exception,
            "not fitted",
        ),
        (lambda b: GPImitationModality(None, BOUNDS, rule="ucb"), ValueError, "rule"),
        (lambda b: GPImitationModality(None, BOUNDS, optimizer="adam"), ValueError, "optimizer"),
        (lambda b: GPImitationModality(None, BOUNDS.flip(0)), ValueError, "bounds"),
    ],
)
def test_bad_input_is_named(call, exc, match):
    with pytest.raises(exc, match=match):
        call(tp.RBFBasis(n_basis=4, n_steps=T))


def test_gp_objective_rejects_unknown_rule(fitted):
    with pytest.raises(ValueError, match="rule"):
        gp_query_objective(fitted[0], BOUNDS, "ucb")
