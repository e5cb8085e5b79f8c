"""Look-ahead goal selection (beyond the paper): the goal whose demonstration is expected to remove
the most epistemic entropy integrated over the goal space.

Alg 1 asks for the goal of largest epistemic entropy *at the goal*. The look-ahead rule instead
scores a candidate goal ``g`` by Alg 3's expected entropy reduction (eqs 20–24): the model is refitted
with the most probable new data point given ``g`` (eq 22, footnote 3) and the expected entropy of
eq 20 is compared before and after, averaged over the *interior* goal grid (cell centres, so that
uncertainty at the box boundary is not rewarded twice). Candidates are a scrambled Sobol set of the
goal box plus Alg 1's goal, screened by the entropy at the query (the cheap Alg-1 objective);
the ``n_candidates`` best are scored in one batched refit.
"""

from __future__ import annotations

import torch

from .._validation import check_int
from ..task import Task, box_grid
from .eer import expected_entropy, expected_entropy_reduction
from .objectives import ImitationObjective

__all__ = ["lookahead_goal"]


def lookahead_goal(model, task: Task, *, alpha: float = 0.5, n_pool: int = 256, n_candidates: int = 32,
                   grid: torch.Tensor | None = None, include: torch.Tensor | None = None,
                   seed: int = 0) -> tuple[torch.Tensor, float]:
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
        Goals over which the expected entropy is averaged; default the interior grid of the box
        (``10 × 10`` cell centres for a 2-D goal, ``5³`` for 3-D, ``3^q`` above).
    include: (m, q)
        Extra candidates that are always scored (e.g. Alg 1's goal).
    seed:
        Seed of the Sobol scramble.
    """
    from torch.quasirandom import SobolEngine

    from .modalities import _full_given_goal

    n_pool = check_int(n_pool, "n_pool", 1)
    n_candidates = check_int(n_candidates, "n_candidates", 1)
    bounds = task.goal_bounds.to(model.weights_)
    q = bounds.shape[-1]
    unit = SobolEngine(q, scramble=True, seed=int(seed)).draw(n_pool, dtype=bounds.dtype)
    pool = bounds[0] + unit * (bounds[1] - bounds[0])
    objective = ImitationObjective(model, task, alpha=alpha)
    with torch.no_grad():
        screen = objective(pool)
    top = pool[screen.topk(min(n_candidates, n_pool)).indices]
    if include is not None:
        top = torch.cat([include.reshape(-1, q).to(top), top])
    if grid is None:
        grid = box_grid(bounds, {1: 100, 2: 10, 3: 5}.get(q, 3), interior=True)
    w_new = torch.stack([_full_given_goal(model, g, task).detach() for g in top])
    baseline = expected_entropy(model, grid, task, alpha)
    eers = expected_entropy_reduction(model, w_new, grid, task, alpha, baseline=baseline)
    best = int(eers.argmax())
    return top[best], float(eers[best])
