"""What every task's cost shares: the result record and the model's validated movements.

A task's own cost (the Panda's :func:`~torchpromp.sim.panda.cost.task_cost`, the xArm's
:func:`~torchpromp.sim.xarm.cost.reach_cost`) asks the model for its movements with
:func:`policy_movements`, executes them and returns a :class:`TaskCost`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import torch

from .._validation import as_float_tensor, check_finite
from ..layout import Goal

__all__ = ["TaskCost", "policy_movements"]


@dataclasses.dataclass(frozen=True)
class TaskCost:
    """Result of a task cost (the Panda's :func:`~torchpromp.sim.panda.cost.task_cost`,
    the xArm's :func:`~torchpromp.sim.xarm.cost.reach_cost`).

    Attributes
    ----------
    mean:
        Mean distance between the final outcome and the goal (m): on the floor for the Panda
        throw, in 3-D for the xArm reach.
    per_goal: (n,)
        Distance for each goal.
    goals: (n, q)
        The evaluation goals.
    final_positions: (n, 3)
        Final can (or tool point) xyz for each goal.
    """

    mean: float
    per_goal: torch.Tensor
    goals: torch.Tensor
    final_positions: torch.Tensor


def _policy(model: Any, goal: Goal, output: str) -> Callable[[torch.Tensor], Any]:
    from ..promp import BayesianProMP

    if isinstance(model, BayesianProMP):
        return lambda goals: model.goal_policy(goals, goal, output)
    if hasattr(model, "goal_policy"):
        return model.goal_policy
    if callable(model):
        return model
    raise TypeError(
        f"model must have a goal_policy(goals) method or be callable; got {type(model).__name__}"
    )


def policy_movements(
    model: Any, goals: torch.Tensor, n_steps: int, n_joints: int, goal: Goal, output: str
) -> torch.Tensor:
    """The model's joint trajectories for ``goals (G, q)``, validated: ``(G, n_steps, n_joints)``.

    ``model`` is a :class:`~torchpromp.BayesianProMP` (its ``goal_policy(goals, goal, output)``:
    the MAP movements of block ``output`` given the values of ``goal``), has ``goal_policy(goals)``
    or is such a callable; a wrong shape or a non-finite entry raises ``ValueError``.
    """
    trajs = as_float_tensor(
        _policy(model, goal, output)(goals.clone()), "goal_policy(goals)"
    ).detach()
    if trajs.shape != (goals.shape[0], n_steps, n_joints):
        raise ValueError(
            f"goal_policy(goals) must return shape ({goals.shape[0]}, {n_steps}, {n_joints}); "
            f"got {tuple(trajs.shape)}"
        )
    return check_finite(trajs, "goal_policy(goals)")
