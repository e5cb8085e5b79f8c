"""Selection rules of the paper's baselines (Section V): random goal, minimum likelihood, random IM."""

from __future__ import annotations

import torch

from ..optim import maximize
from ._space import goal_bounds
from .objectives import goal_marginal

__all__ = ["random_goal", "min_likelihood_goal", "random_robot_weights", "seed_from"]


def seed_from(generator: torch.Generator) -> int:
    """A reproducible integer seed drawn from ``generator`` (for optimisers that take a seed)."""
    return int(torch.randint(0, 2**31 - 1, (1,), generator=generator))


def random_goal(goal_space=None, generator: torch.Generator | None = None) -> torch.Tensor:
    """IL random baseline: a goal uniform in the goal box -> ``(2,)``."""
    bounds = goal_bounds(goal_space)
    u = torch.rand(2, generator=generator, dtype=bounds.dtype)
    return bounds[0] + u * (bounds[1] - bounds[0])


def min_likelihood_goal(model, goal_space=None, method: str = "gradient", seed: int = 0,
                        goal_time: int = -1) -> torch.Tensor:
    """IL minimum-likelihood baseline: the goal of lowest goal-space marginal density -> ``(2,)``.

    The marginal of the BGMM predictive over the final object (x, y) is a Student-t mixture; its
    log density is minimised over the goal box with ``torchpromp.optim.maximize``.
    """
    marginal = goal_marginal(model, goal_time)
    bounds = goal_bounds(goal_space, dtype=marginal.loc.dtype)
    goal, _ = maximize(lambda g: -marginal.log_prob(g), bounds, method=method, seed=seed)
    return goal.detach()


def random_robot_weights(model, generator: torch.Generator | None = None) -> torch.Tensor:
    """IM random baseline: a robot movement sampled from the marginal ``p(w_robot | W)`` -> ``(7 M,)``."""
    return model.marginal("robot").sample(generator=generator)
