"""Look-ahead goal selection: the goal of largest expected entropy reduction (eqs 20–24) over candidates."""

from __future__ import annotations

import torch

from torchpromp import active
from torchpromp.active.eer import expected_entropy, refit_with
from torchpromp.active.lookahead import full_weights_given_goal
from torchpromp.task import box_grid

from test_learn import initial_demos, make_task


def _fitted():
    task = make_task()
    demos = initial_demos(task, n=4)
    return task, task.make_model(n_basis=6).fit(demos)


def test_lookahead_picks_the_candidate_with_the_largest_reduction_refitted_one_by_one():
    """Independent path: EE(W) - EE(refit(W + w_new)) per candidate, each refit done alone."""
    task, model = _fitted()
    grid = box_grid(task.goal_bounds, 4, interior=True)
    include = torch.tensor([[0.9, -0.9], [-0.2, 0.1]], dtype=torch.float64)
    goal, eer = active.lookahead_goal(
        model, task, n_pool=8, n_candidates=2, grid=grid, include=include
    )
    assert ((goal >= task.goal_bounds[0]) & (goal <= task.goal_bounds[1])).all()
    before = expected_entropy(model, grid, task)
    singles = [
        before
        - expected_entropy(refit_with(model, full_weights_given_goal(model, g, task)), grid, task)
        for g in include
    ]
    assert eer >= max(singles) - 1e-9 * (1 + abs(eer))  # the included goals are candidates too
    chosen = before - expected_entropy(
        refit_with(model, full_weights_given_goal(model, goal, task)), grid, task
    )
    assert abs(chosen - eer) <= 1e-8 * (1 + abs(eer))  # batched refit == one-by-one refit


def test_lookahead_modality_runs_in_a_session_and_is_reproducible():
    """learn() with a look-ahead imitation modality: same seed, same queries; data kept."""
    task = make_task()
    demos = initial_demos(task, n=4)
    runs = [
        active.learn(
            task,
            demos,
            strategy="imitation",
            n_iterations=2,
            seed=3,
            n_basis=6,
            modalities={"imitation": active.make_modality("imitation", task, "lookahead")},
        )
        for _ in range(2)
    ]
    assert [r.get("query") for r in runs[0].records] == [r.get("query") for r in runs[1].records]
    assert runs[0].trajectories.shape == (6, task.n_steps, task.n_dims)
    assert all(r["modality"] == "imitation" for r in runs[0].records[1:])


def test_movement_lookahead_picks_the_largest_one_by_one_reduction():
    """IM look-ahead: EE(W) - EE(refit(W + w_new(z))) per candidate movement, each refit alone."""
    from torchpromp.active.lookahead import full_weights_given_robot

    task, model = _fitted()
    grid = box_grid(task.goal_bounds, 4, interior=True)
    objective = active.IntrinsicObjective(model, task=task)
    lo, hi = objective.bounds
    include = torch.stack([lo + 0.25 * (hi - lo), lo + 0.8 * (hi - lo)])
    z, eer = active.lookahead_movement(
        model, task, objective, n_pool=8, n_candidates=2, grid=grid, include=include
    )
    assert ((z >= lo) & (z <= hi)).all()
    before = expected_entropy(model, grid, task)

    def reduction(q):
        w_new = full_weights_given_robot(model, objective.robot_weights(q).detach(), task)
        return before - expected_entropy(refit_with(model, w_new), grid, task)

    assert eer >= max(reduction(q) for q in include) - 1e-9 * (1 + abs(eer))
    assert abs(reduction(z) - eer) <= 1e-8 * (1 + abs(eer))  # batched refit == one-by-one refit


def test_movement_lookahead_modality_in_a_session():
    task = make_task()
    demos = initial_demos(task, n=4)
    modality = active.make_modality("intrinsic", task, "lookahead")
    result = active.learn(
        task,
        demos,
        strategy="intrinsic",
        n_iterations=1,
        seed=2,
        n_basis=6,
        modalities={"intrinsic": modality},
    )
    assert result.records[1]["modality"] == "intrinsic" and result.trajectories.shape[0] == 5
