"""Active learning (paper Section IV, docs/active_learning.md): Alg 1, Alg 2, Alg 3, baselines,
modalities.

Example
-------
>>> from torchpromp import active, optim                                  # doctest: +SKIP
>>> obj = active.ImitationObjective(model)                                # Alg 1 objective
>>> goal, h = optim.maximize(obj, obj.bounds, method="gradient")
>>> modalities = [active.ImitationModality(oracle), active.IntrinsicModality(env)]
>>> choice = active.choose_modality(modalities, model, torch.Generator().manual_seed(0))  # Alg 3
>>> choice.name, choice.eers, choice.margin
"""

from ._space import DEFAULT_GOAL_SPACE, PCAPlane, box_grid, goal_bounds, goal_grid, pca_plane
from .baselines import min_likelihood_goal, random_goal, random_robot_weights
from .eer import expected_entropy, expected_entropy_reduction, refit_with
from .modalities import (Choice, GoalFeedbackModality, ImitationModality, IntrinsicModality, Modality,
                         Proposal, choose_modality, most_probable, rate_limit)
from .objectives import ImitationObjective, IntrinsicObjective, goal_marginal
from .session import STRATEGIES, run_session

__all__ = [
    "DEFAULT_GOAL_SPACE", "PCAPlane", "box_grid", "goal_bounds", "goal_grid", "pca_plane",
    "min_likelihood_goal", "random_goal", "random_robot_weights",
    "expected_entropy", "expected_entropy_reduction", "refit_with",
    "Choice", "GoalFeedbackModality", "ImitationModality", "IntrinsicModality", "Modality", "Proposal",
    "choose_modality", "most_probable", "rate_limit",
    "ImitationObjective", "IntrinsicObjective", "goal_marginal",
    "STRATEGIES", "run_session",
]
