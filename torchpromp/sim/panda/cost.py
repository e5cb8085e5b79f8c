"""Task cost: how close a goal-conditioned policy brings the can to goals on a grid
(docs/simulator.md#task-cost).

Examples
--------
With a fitted model (anything with ``goal_policy(goals (n, 2)) -> (n, T, 7)``); the default is
``task_cost(model)`` on the paper's 5 x 5 grid, and ``interior=True`` takes the cells' centres:

>>> import torchpromp as tp
>>> from torchpromp import sim
>>> basis = tp.RBFBasis(n_basis=30, n_steps=sim.N_STEPS)
>>> model = tp.BayesianProMP(basis, blocks={"robot": 7, "object": 3})
>>> model = model.fit(sim.load_database("small").trajectories[:6])
>>> result = sim.task_cost(model, grid=2)     # 2 x 2 goals, rollouts in the worker pool
>>> type(result.mean), result.per_goal.shape  # metres
(<class 'float'>, torch.Size([4]))
"""

from __future__ import annotations

from typing import Any

import torch

from ..._validation import as_float_tensor, check_finite, check_int
from ...task import box_grid
from ..cost import TaskCost, policy_movements
from ..parallel import rollout_many
from .constants import GOAL_BOUNDS, N_JOINTS, N_STEPS, PANDA_GOAL, PANDA_ROBOT
from .env import PandaThrowEnv

__all__ = ["goal_grid", "task_cost"]


def goal_grid(grid: int = 5, interior: bool = False) -> torch.Tensor:
    """(grid², 2) goals over the Panda's goal box :data:`GOAL_BOUNDS`, x-major (:func:`torchpromp.task.box_grid`).

    ``interior=False``: ``grid`` evenly spaced values per axis including the edges (the paper's
    5 x 5 grid, whose corners active learning likes to sample, docs/design_choices.md#simulator);
    ``interior=True``: the
    centres of a ``grid`` x ``grid`` partition, none on the boundary.
    """
    bounds = torch.tensor(GOAL_BOUNDS, dtype=torch.float64)
    return box_grid(bounds, check_int(grid, "grid", 1 if interior else 2), interior)


def task_cost(
    model: Any,
    grid: int = 5,
    env: PandaThrowEnv | None = None,
    interior: bool = False,
    n_workers: int | None = None,
    goals: Any = None,
) -> TaskCost:
    """Execute the model's movement for each goal of a grid and measure where the can lands.

    Parameters
    ----------
    model:
        Object with ``goal_policy(goals (n, 2)) -> (n, T, 7)`` (e.g. a fitted ``BayesianProMP``:
        MAP robot trajectories conditioned on the goals), or such a callable.
    grid:
        Points per axis of the goal grid (:func:`goal_grid`).
    env:
        Run serially in this environment; by default the rollouts run in the worker pool.
    interior:
        Use the interior grid (cell centres) instead of the edge-inclusive one.
    n_workers:
        Worker processes for :func:`rollout_many` (ignored with ``env``).
    goals: (G, 2)
        Goals of one's own (e.g. a held-out random set) instead of the grid.
    """
    if goals is None:
        goals = goal_grid(grid, interior)
    else:
        goals = check_finite(as_float_tensor(goals, "goals", dtype=torch.float64), "goals")
        if goals.dim() != 2 or goals.shape[-1] != 2 or goals.shape[0] == 0:
            raise ValueError(f"goals must have shape (G, 2) with G >= 1; got {tuple(goals.shape)}")
    trajs = policy_movements(model, goals, N_STEPS, N_JOINTS, PANDA_GOAL, PANDA_ROBOT)
    if env is not None:
        states = torch.stack([env.rollout(traj) for traj in trajs])
    else:
        states = rollout_many(trajs, n_workers=n_workers)
    final = states[:, -1, N_JOINTS:]
    per_goal = (final[:, :2] - goals).norm(dim=-1)
    return TaskCost(float(per_goal.mean()), per_goal, goals, final)
