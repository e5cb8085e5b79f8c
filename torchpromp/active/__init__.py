"""Active learning (paper Section IV): Alg 1, Alg 2, Alg 3, baselines, modalities, the learning loop.

Everything task-specific — blocks, robot block, goal, goal box, limits, step duration, where data
comes from — is read from a :class:`torchpromp.Task`.

Examples
--------
A toy task whose demonstrator moves the robot and the object together to the goal:

>>> import torch, torchpromp as tp
>>> t = torch.linspace(0, 1, 20, dtype=torch.float64)[:, None]
>>> task = tp.Task(blocks={"robot": 2, "object": 2}, robot="robot", goal=("object", (0, 1)),
...                goal_bounds=torch.tensor([[-1.0, -1.0], [1.0, 1.0]]), n_steps=20,
...                demonstrate=lambda goal: torch.cat([t * goal, t * goal], -1))
>>> goals = torch.tensor([[-0.5, 0.2], [0.4, -0.3], [0.1, 0.8]], dtype=torch.float64)
>>> demos = torch.stack([task.run_demonstrate(g) for g in goals])    # (3, 20, 4)
>>> result = tp.active.learn(task, demos, strategy="imitation", n_iterations=2, n_basis=8,
...                          seed=0)  # Alg 1
>>> obj = tp.active.ImitationObjective(result.model, task)       # its objective, for the next goal
>>> goal, h = tp.optim.maximize(obj, obj.bounds)
>>> goal.shape, result.trajectories.shape
(torch.Size([2]), torch.Size([5, 20, 4]))
"""

from ._space import PCAPlane, box_grid, default_ee_grid, pca_plane
from .baselines import min_likelihood_goal, random_goal, random_robot_weights
from .designs import (
    DESIGNS,
    DesignModality,
    OracleModality,
    data_goals,
    energy_goals,
    maximin_goals,
    sobol_goals,
)
from .eer import expected_entropy, expected_entropy_reduction, refit_with
from .modalities import (
    MODALITIES,
    Choice,
    GoalFeedbackModality,
    ImitationModality,
    IntrinsicModality,
    Modality,
    Proposal,
    choose_modality,
    make_modality,
)
from ..limits import rate_limit
from .objectives import (
    ImitationObjective,
    IntrinsicObjective,
    check_acquisition_options,
    goal_marginal,
)
from .session import STRATEGIES, Learner, LearningResult, learn, task_modalities
from .lookahead import (
    full_weights_given_goal,
    full_weights_given_robot,
    lookahead_goal,
    lookahead_movement,
)
from .gp_baseline import GPGoalPolicy, GPImitationModality, gp_query_objective

__all__ = [
    "PCAPlane",
    "box_grid",
    "default_ee_grid",
    "pca_plane",
    "min_likelihood_goal",
    "random_goal",
    "random_robot_weights",
    "DESIGNS",
    "DesignModality",
    "OracleModality",
    "data_goals",
    "energy_goals",
    "maximin_goals",
    "sobol_goals",
    "expected_entropy",
    "expected_entropy_reduction",
    "refit_with",
    "MODALITIES",
    "Choice",
    "GoalFeedbackModality",
    "ImitationModality",
    "IntrinsicModality",
    "Modality",
    "Proposal",
    "choose_modality",
    "make_modality",
    "rate_limit",
    "ImitationObjective",
    "IntrinsicObjective",
    "check_acquisition_options",
    "goal_marginal",
    "STRATEGIES",
    "Learner",
    "LearningResult",
    "learn",
    "task_modalities",
    "full_weights_given_goal",
    "full_weights_given_robot",
    "lookahead_goal",
    "lookahead_movement",
    "GPGoalPolicy",
    "GPImitationModality",
    "gp_query_objective",
]
