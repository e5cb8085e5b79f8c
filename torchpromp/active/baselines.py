"""Selection rules of the paper's baselines (Section V): random goal, minimum likelihood, random IM."""

from __future__ import annotations

import torch

from ..optim import maximize
from ..task import Task, require_task
from .objectives import goal_marginal

__all__ = ["random_goal", "min_likelihood_goal", "random_robot_weights", "seed_from"]


def seed_from(generator: torch.Generator) -> int:
    """A reproducible integer seed drawn from ``generator`` (for optimisers that take a seed)."""
    return int(torch.randint(0, 2**31 - 1, (1,), generator=generator))


def random_goal(task: Task, generator: torch.Generator | None = None) -> torch.Tensor:
    """IL random baseline: a goal uniform in the task's goal box -> ``(q,)``."""
    bounds = require_task(task, "random_goal").goal_bounds
    u = torch.rand(bounds.shape[1], generator=generator, dtype=bounds.dtype)
    return bounds[0] + u * (bounds[1] - bounds[0])


def min_likelihood_goal(
    model,
    task: Task,
    method: str = "newton",
    seed: int = 0,
) -> torch.Tensor:
    """IL minimum-likelihood baseline: the goal of lowest goal-space marginal density -> ``(q,)``.

    The marginal of the BGMM predictive over the task's goal is a Student-t mixture; its log
    density is minimised over the goal box with ``torchpromp.optim.maximize``.
    """
    task = require_task(task, "min_likelihood_goal")
    marginal = goal_marginal(model, task)
    bounds = task.goal_bounds.to(marginal.loc.dtype)
    goal, _ = maximize(lambda g: -marginal.log_prob(g), bounds, method=method, seed=seed)
    return goal.detach()


def random_robot_weights(
    model, task: Task, generator: torch.Generator | None = None
) -> torch.Tensor:
    """IM random baseline: a robot movement sampled from the marginal ``p(w_robot | W)`` -> ``(n_robot · M,)``."""
    task = require_task(task, "random_robot_weights")
    return model.marginal(task.robot).sample(generator=generator)
