"""Look-ahead selection (beyond the paper): the query whose new data point is expected to remove
the most epistemic entropy integrated over the goal space.

Alg 1 asks for the goal of largest epistemic entropy *at the goal*, Alg 2 for the movement of
largest entropy of the outcome given it. The look-ahead rules instead score a candidate query by
Alg 3's expected entropy reduction (eqs 20–24): the model is refitted with the most probable new
data point given the query (eq 22, footnote 3) and the expected entropy of eq 20 is compared
before and after, averaged over the *interior* goal grid (cell centres, so that uncertainty at the
box boundary is not rewarded twice). Candidates are a scrambled Sobol set of the query box plus
the rule's own maximiser, screened by the rule's cheap objective (the entropy at the query); the
``n_candidates`` best are scored in one batched refit.

- :func:`lookahead_goal` — imitation: the goal to ask a demonstrator for;
- :func:`lookahead_movement` — intrinsic motivation: the PCA-plane movement to execute;
- :func:`full_weights_given_goal`, :func:`full_weights_given_robot` — the most probable new data
  point of a query, which Alg 3 (:func:`~torchpromp.active.choose_modality`) scores too.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from .._validation import check_int
from ..task import Task, box_grid
from .eer import expected_entropy, expected_entropy_reduction
from .objectives import ImitationObjective, IntrinsicObjective

__all__ = [
    "full_weights_given_goal",
    "full_weights_given_robot",
    "lookahead_goal",
    "lookahead_movement",
]


def full_weights_given_robot(model, robot_weights: torch.Tensor, task: Task) -> torch.Tensor:
    """Full weights ``(d,)``: ``robot_weights`` in the task's robot block and the most probable
    other blocks given them (the data point an intrinsic trial adds, eq 22 footnote 3)."""
    robot = model.block_index(task.robot)
    rest = torch.ones(model.weights_.shape[-1], dtype=torch.bool)
    rest[robot] = False
    w = model.weights_.new_empty(model.weights_.shape[-1])
    w[robot] = robot_weights
    w[rest] = model.condition_on_block(task.robot, robot_weights, part="full").mode
    return w


def full_weights_given_goal(
    model, goal: torch.Tensor, task: Task, noise: float = 1e-9
) -> torch.Tensor:
    """Most probable full weights ``(d,)`` given the task's goal (eq 22 footnote 3).

    The predictive is pushed through ``[I ; A]`` (all weights and the goal via-point,
    ``model.goal_joint(task, output=None)``) and conditioned on the goal; ``noise`` (a ``1e-9`` jitter on
    every output) keeps the rank-deficient map invertible.
    """
    joint = model.goal_joint(task, output=None, noise=noise)
    d = joint.event_shape[-1] - task.goal_size
    return joint.condition(list(range(d, d + task.goal_size)), goal).mode


def default_lookahead_grid(bounds: torch.Tensor) -> torch.Tensor:
    """Interior goal grid ``(G, q)`` the look-ahead averages over: ``10 × 10`` cell centres for a
    2-D goal, ``5³`` for 3-D, ``3^q`` above (100 points for 1-D)."""
    q = bounds.shape[-1]
    return box_grid(bounds, {1: 100, 2: 10, 3: 5}.get(q, 3), interior=True)


def _screened(
    objective: Callable[[torch.Tensor], torch.Tensor],
    bounds: torch.Tensor,
    n_pool: int,
    n_candidates: int,
    include: torch.Tensor | None,
    seed: int,
) -> torch.Tensor:
    """The ``n_candidates`` Sobol points of ``bounds (2, q)`` of largest ``objective``, after ``include``."""
    from torch.quasirandom import SobolEngine

    n_pool = check_int(n_pool, "n_pool", 1)
    n_candidates = check_int(n_candidates, "n_candidates", 1)
    q = bounds.shape[-1]
    unit = SobolEngine(q, scramble=True, seed=int(seed)).draw(n_pool, dtype=bounds.dtype)
    pool = bounds[0] + unit * (bounds[1] - bounds[0])
    with torch.no_grad():
        screen = objective(pool)
    top = pool[screen.topk(min(n_candidates, n_pool)).indices]
    if include is not None:
        top = torch.cat([include.reshape(-1, q).to(top), top])
    return top


def _best(
    model,
    task: Task,
    candidates: torch.Tensor,
    w_new: torch.Tensor,
    grid: torch.Tensor | None,
    alpha: float,
) -> tuple[torch.Tensor, float]:
    """The candidate ``(q,)`` whose new data point ``w_new[i]`` has the largest EER, and that EER."""
    if grid is None:
        grid = default_lookahead_grid(task.goal_bounds.to(model.weights_))
    baseline = expected_entropy(model, grid, task, alpha)
    eers = expected_entropy_reduction(model, w_new, grid, task, alpha, baseline=baseline)
    best = int(eers.argmax())
    return candidates[best], float(eers[best])


def lookahead_goal(
    model,
    task: Task,
    *,
    alpha: float = 0.5,
    n_pool: int = 256,
    n_candidates: int = 32,
    grid: torch.Tensor | None = None,
    include: torch.Tensor | None = None,
    seed: int = 0,
) -> tuple[torch.Tensor, float]:
    """The goal ``(q,)`` of largest expected entropy reduction among screened candidates, and that EER.

    Parameters
    ----------
    model:
        A fitted ``BayesianProMP`` of the task.
    task:
        The task (goal box, goal block and time).
    alpha:
        Chernoff exponent of the bounds.
    n_pool:
        Size of the scrambled Sobol set over the goal box that is screened.
    n_candidates:
        How many of the screened goals (largest Alg-1 objective) are scored by the look-ahead.
    grid: (G, q)
        Goals over which the expected entropy is averaged; default
        :func:`default_lookahead_grid` of the goal box.
    include: (m, q)
        Extra candidates that are always scored (e.g. Alg 1's goal).
    seed:
        Seed of the Sobol scramble.
    """
    bounds = task.goal_bounds.to(model.weights_)
    top = _screened(
        ImitationObjective(model, task, alpha=alpha), bounds, n_pool, n_candidates, include, seed
    )
    w_new = torch.stack([full_weights_given_goal(model, g, task).detach() for g in top])
    return _best(model, task, top, w_new, grid, alpha)


def lookahead_movement(
    model,
    task: Task,
    objective: IntrinsicObjective,
    *,
    alpha: float = 0.5,
    n_pool: int = 256,
    n_candidates: int = 32,
    grid: torch.Tensor | None = None,
    include: torch.Tensor | None = None,
    seed: int = 0,
) -> tuple[torch.Tensor, float]:
    """The PCA-plane query ``(2,)`` of largest expected entropy reduction, and that EER.

    The candidates are screened by Alg 2's ``objective`` (its box is the search box); each one's
    new data point is its robot weights with the most probable other blocks given them (what
    Alg 3 scores an IM proposal by). Other parameters as for :func:`lookahead_goal`, with
    ``include (m, 2)`` e.g. Alg 2's own maximiser.
    """
    top = _screened(objective, objective.bounds, n_pool, n_candidates, include, seed)
    robot = objective.robot_weights(top).detach()
    w_new = torch.stack([full_weights_given_robot(model, r, task).detach() for r in robot])
    return _best(model, task, top, w_new, grid, alpha)
