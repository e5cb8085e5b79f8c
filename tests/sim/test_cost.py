"""Task cost: grid, the oracle rated near zero, learned models ordered by their data, bad input."""

import warnings

import numpy as np
import pytest
import torch

import torchpromp as tp
from torchpromp.sim import (
    GOAL_SPACE,
    JointLimitWarning,
    LiveOracle,
    TaskCost,
    goal_grid,
    load_database,
    task_cost,
)
from torchpromp.sim.panda.env import start_trajectory

pytestmark = pytest.mark.sim


def test_goal_grids():
    grid = goal_grid(5)
    assert grid.shape == (25, 2)
    (x_lo, x_hi), (y_lo, y_hi) = GOAL_SPACE
    corners = {(x, y) for x in (x_lo, x_hi) for y in (y_lo, y_hi)}
    assert corners <= {tuple(g) for g in grid.tolist()}
    inner = goal_grid(5, interior=True)
    assert inner.shape == (25, 2)
    assert (inner[:, 0] > x_lo).all() and (inner[:, 0] < x_hi).all()
    assert (inner[:, 1] > y_lo).all() and (inner[:, 1] < y_hi).all()
    np.testing.assert_allclose(inner.mean(0).numpy(), [(x_lo + x_hi) / 2, (y_lo + y_hi) / 2])


class OraclePolicy:
    def __init__(self):
        self.oracle = LiveOracle(seed=0)

    def goal_policy(self, goals):
        return torch.stack([torch.from_numpy(self.oracle.plan(g).commands) for g in goals])


def test_the_oracle_policy_costs_almost_nothing():
    result = task_cost(OraclePolicy(), grid=3, n_workers=2)
    assert isinstance(result, TaskCost) and result.per_goal.shape == (9,)
    assert result.mean < 0.01
    # the reported distances are the floor distances of the final positions (independent recomputation)
    np.testing.assert_allclose(
        result.per_goal.numpy(), np.hypot(*(result.final_positions[:, :2] - result.goals).numpy().T)
    )


def test_standing_still_costs_a_lot_and_a_callable_works():
    result = task_cost(
        lambda goals: torch.from_numpy(start_trajectory()).expand(len(goals), -1, -1),
        grid=2,
        n_workers=1,
    )
    # the can drops next to the base (x ≈ 0.33): far from every goal of the grid
    assert result.mean > 0.3 and result.final_positions.shape == (4, 3)


def test_bad_policies_are_rejected():
    with pytest.raises(ValueError, match="goal_policy.*shape"):
        task_cost(lambda goals: torch.zeros(len(goals), 639, 6), grid=2)
    with pytest.raises(ValueError, match="goal_policy.*NaN"):
        task_cost(lambda goals: torch.full((len(goals), 639, 7), float("nan")), grid=2)
    with pytest.raises(TypeError, match="goal_policy"):
        task_cost(42)
    with pytest.raises(ValueError, match="grid"):
        goal_grid(1)


def test_more_demonstrations_give_a_lower_task_cost():
    promp = pytest.importorskip("torchpromp.promp")
    from torchpromp.basis import RBFBasis

    db = load_database("small")
    basis = RBFBasis(n_basis=30, n_steps=639)
    full = promp.BayesianProMP(basis, blocks=tp.sim.PANDA_BLOCKS, random_state=0).fit(
        db.trajectories
    )
    pair = np.random.default_rng(0).choice(len(db), 2, replace=False)
    two = promp.BayesianProMP(basis, blocks=tp.sim.PANDA_BLOCKS, random_state=0).fit(
        db.trajectories[pair]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", JointLimitWarning)  # model movements may graze the limits
        cost_full = task_cost(full, grid=5, n_workers=2).mean
        cost_two = task_cost(two, grid=5, n_workers=2).mean
    assert cost_full < cost_two


def test_panda_throw_task_layout_matches_the_simulator():
    import numpy as np

    from torchpromp import sim
    from torchpromp.sim.panda import constants

    task = sim.panda_throw_task(demonstrator=None, env=None, cost_grid=None)
    assert task.blocks == {"robot": 7, "object": 3} and task.robot == "robot"
    assert (
        task.goal == tp.Goal("object", (0, 1))
        and task.n_steps == sim.N_STEPS
        and task.dt == constants.DT
    )
    (x0, x1), (y0, y1) = sim.GOAL_SPACE
    assert task.goal_bounds.tolist() == [[x0, y0], [x1, y1]]
    np.testing.assert_array_equal(
        task.joint_limits.numpy(), np.stack([constants.JOINT_LOWER, constants.JOINT_UPPER])
    )
    assert torch.equal(task.grid(5), goal_grid(5))
    db = sim.load_database("small")
    full = sim.panda_throw_task(demonstrator=db, env=None, cost_grid=None)
    demo = full.run_demonstrate(torch.as_tensor(db.goals[3]))
    assert torch.equal(demo, torch.as_tensor(db.trajectories[3], dtype=torch.float64))
    assert torch.allclose(
        full.goal_of(demo), torch.as_tensor(db.goals[3], dtype=torch.float64), atol=0.05
    )


def test_task_cost_on_goals_of_ones_own():
    """Given goals are executed and measured like a grid's (the oracle lands on them), checked."""
    goals = torch.tensor([[0.6, 0.1], [1.2, -0.2], [0.9, 0.25]], dtype=torch.float64)
    result = task_cost(OraclePolicy(), goals=goals, n_workers=1)
    torch.testing.assert_close(result.goals, goals)
    assert result.per_goal.shape == (3,) and result.mean < 0.01

    def per_goal_oracle(goals):  # each goal planned by its own seeded oracle: order-independent
        return torch.stack([torch.from_numpy(LiveOracle(seed=0).plan(g).commands) for g in goals])

    grid = task_cost(per_goal_oracle, grid=2, n_workers=1)
    again = task_cost(per_goal_oracle, goals=grid.goals.flip(0), n_workers=1)
    torch.testing.assert_close(again.per_goal, grid.per_goal.flip(0), rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match=r"goals must have shape \(G, 2\)"):
        task_cost(OraclePolicy(), goals=torch.zeros(3))
    with pytest.raises(ValueError, match="goals"):
        task_cost(OraclePolicy(), goals=[[float("nan"), 0.0]])
