"""BayesianProMP's task-facing methods: the goal map, the batched refit, goal policies for any q."""

from __future__ import annotations

import pytest
import torch

import torchpromp as tp

M, T = 4, 25


@pytest.fixture(scope="module")
def fitted():
    g = torch.Generator().manual_seed(0)
    t = torch.linspace(0, 1, T, dtype=torch.float64)
    demos = []
    for _ in range(7):
        a = torch.randn(5, generator=g, dtype=torch.float64)
        demos.append(
            torch.stack([a[0] * t, a[1] * t**2, a[2] * t + a[3], a[4] * t, t * a[0] * a[1]], -1)
        )
    demos = torch.stack(demos)
    model = tp.BayesianProMP(tp.RBFBasis(M, T), blocks={"arm": 2, "thing": 3}, random_state=0).fit(
        demos
    )
    return model, demos


def test_goal_map_selects_the_output_weights_and_reads_the_via_point(fitted):
    model, demos = fitted
    G = model.goal_map(tp.Goal("thing", (0, 2), step=-1), "arm")
    w = model.weights_
    assert G.shape == (2 * M + 2, 5 * M)
    torch.testing.assert_close(w @ G[: 2 * M].T, w[:, : 2 * M], rtol=0, atol=0)
    # the via-point rows give the fitted trajectory's value (independently: basis rows times weights)
    traj = model.basis.trajectory(w)
    torch.testing.assert_close(w @ G[2 * M :].T, traj[:, -1, [2, 4]], rtol=1e-12, atol=1e-12)
    full = model.goal_map(tp.Goal("thing", (1,)), None)
    torch.testing.assert_close(full[: 5 * M], torch.eye(5 * M, dtype=torch.float64))


def test_goal_joint_for_all_weights_needs_noise(fitted):
    model, _ = fitted
    with pytest.raises(ValueError, match="noise"):
        model.goal_joint(tp.Goal("thing", (0,)), None)
    joint = model.goal_joint(tp.Goal("thing", (0,)), None, noise=1e-9)
    assert joint.event_shape == (5 * M + 1,)


def test_refit_predictive_equals_fitting_each_data_set(fitted):
    model, _ = fitted
    g = torch.Generator().manual_seed(1)
    data = model.weights_.expand(3, -1, -1).clone()
    data = torch.cat(
        [
            data,
            model.weights_[:3, None, :]
            + 0.1 * torch.randn(3, 1, 5 * M, generator=g, dtype=torch.float64),
        ],
        1,
    )
    with pytest.raises(ValueError, match="refit_predictive needs a fixed number or the paper's"):
        model.refit_predictive(data)  # the default rule: each data set would choose its own K
    paper_rule = tp.BayesianProMP(
        model.basis, blocks=model.blocks, random_state=0, n_components="paper"
    )
    batched = paper_rule.refit_predictive(data)
    assert batched.batch_shape == (3,)
    for b in range(3):
        one = (
            tp.BayesianProMP(model.basis, blocks=model.blocks, random_state=0, n_components="paper")
            .fit_weights(data[b])
            .predictive_
        )
        torch.testing.assert_close(batched.loc[b], one.loc, rtol=1e-8, atol=1e-8)
        torch.testing.assert_close(batched.weights[b], one.weights, rtol=1e-8, atol=1e-8)
    with pytest.raises(ValueError, match="weights"):
        model.refit_predictive(data[:, :1])


def test_goal_policy_takes_goals_of_the_task_dimension(fitted):
    model, _ = fitted
    task = tp.Task(
        blocks=model.blocks,
        robot="arm",
        goal=("thing", (0, 1, 2)),
        goal_bounds=torch.tensor([[-1.0] * 3, [1.0] * 3]),
        n_steps=T,
    )
    goals = task.grid(2)
    policy = model.goal_policy(goals, task)
    assert policy.shape == (8, T, 2)
    torch.testing.assert_close(policy, model.map_trajectory(goals, task))
    with pytest.raises(ValueError, match=r"goals must have shape \(n, 3\)"):
        model.goal_policy(goals[:, :2], task)


def test_a_model_given_no_blocks_takes_one_block_from_its_data():
    basis = tp.RBFBasis(4, 20)
    t = torch.linspace(0, 1, 20, dtype=torch.float64)
    demos = torch.stack([torch.stack([a * t, t**2, a - t], -1) for a in (0.5, 1.0, 1.5)])
    model = tp.BayesianProMP(basis, n_components=1)
    assert model.blocks is None
    with pytest.raises(ValueError, match="given no blocks"):
        model.block_index("state")
    model.fit(demos)
    assert model.layout == tp.Layout({tp.promp.STATE_BLOCK: 3}) and model.blocks == {"state": 3}
    by_weights = tp.BayesianProMP(basis, n_components=1).fit_weights(model.weights_)
    assert by_weights.layout == model.layout
    torch.testing.assert_close(model.weights_[:, model.block_index("state")], basis.fit(demos))
