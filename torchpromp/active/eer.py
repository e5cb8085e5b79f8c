"""Expected epistemic entropy (eq 20) and its expected reduction by one new data point (eq 21–24).

Only differences of EER between modalities are meaningful (the number of components changes with
N), and the refit must be deterministic — the augmented model is refitted with the same
hyper-parameters and the same seed as the current one — or the choice of Alg 3 flips at random.
"""

from __future__ import annotations

import copy

import torch

from .._validation import as_float_tensor, check_finite, check_last_dim
from ..entropy import prepare_epistemic_lower_bound
from ..task import Task, require_task
from ._space import ee_grid
from .objectives import ImitationObjective

__all__ = ["expected_entropy", "expected_entropy_reduction", "refit_with"]


def expected_entropy(
    model,
    goal_grid: torch.Tensor | None = None,
    task: Task | None = None,
    alpha: float = 0.5,
) -> float:
    """Eq 20: mean over ``goal_grid (G, q)`` of the Alg-1 objective.

    ``goal_grid`` defaults to :func:`~torchpromp.active.default_ee_grid` of the task (10 × 10 for a
    2-D goal); ``task`` (required, a :class:`~torchpromp.Task`) gives the goal and its box.
    """
    task = require_task(task, "expected_entropy")
    objective = ImitationObjective(model, task, alpha=alpha)
    grid = ee_grid(goal_grid, task)
    with torch.no_grad():
        return float(objective(grid).mean())


def refit_with(model, new_weights: torch.Tensor):
    """The model refitted on its data plus ``new_weights (d,)``: same settings, same seed.

    ``model`` (a ``BayesianProMP``) is deep-copied — the caller's model is untouched — and the copy
    is refitted with ``fit_weights([model.weights_ ; new_weights])``; with ``warm_start`` in its BGMM
    options the refit continues from the current fit.
    """
    data = torch.cat([model.weights_, new_weights.to(model.weights_)[None]], 0)
    return copy.deepcopy(model).fit_weights(data)


def _batched_refit_entropies(
    model, data: torch.Tensor, grid: torch.Tensor, alpha: float, task: Task
) -> torch.Tensor | None:
    """EE of ``B`` refits ``data (B, N, d)`` in one batched BGMM fit, or None where that is not possible.

    ``model.refit_predictive`` fits with the same hyper-parameters and seed as
    ``model.fit_weights`` (the batched fit equals fits one by one); models without it or with
    ``warm_start`` (whose refits continue from the current fit) take the one-by-one path.
    """
    refit = getattr(model, "refit_predictive", None)
    if refit is None or getattr(model, "bgmm_options", {}).get("warm_start") or data.shape[0] < 2:
        return None
    if getattr(model, "n_components", None) in (None, "bic"):  # each data set chooses its own K
        return None
    mix = refit(data)  # batch (B,)
    joint = mix.affine(model.goal_map(task))
    d = joint.event_shape[-1]
    bound = prepare_epistemic_lower_bound(joint, list(range(d - task.goal_size, d)), alpha=alpha)
    with torch.no_grad():
        return bound(grid[:, None, :].expand(-1, data.shape[0], -1)).mean(0)


def expected_entropy_reduction(
    model,
    w_new: torch.Tensor,
    goal_grid: torch.Tensor | None = None,
    task: Task | None = None,
    alpha: float = 0.5,
    baseline: float | None = None,
) -> torch.Tensor:
    """Eq 21: ``EE(W) - EE(W ∪ {w_new})`` for each new data point.

    Parameters
    ----------
    model:
        The fitted ``BayesianProMP`` of the current data ``W``.
    w_new:
        ``(d,)`` or ``(B, d)`` full weight vectors (all blocks), e.g. the most probable new data
        point of a modality (eq 22, footnote 3).
    goal_grid, task, alpha:
        As for ``expected_entropy``.
    baseline:
        ``EE(W)`` if already computed (it is shared by all candidates).

    Returns
    -------
    ``()`` or ``(B,)`` tensor of expected entropy reductions (positive = less uncertainty).
    """
    task = require_task(task, "expected_entropy_reduction")
    w = check_finite(as_float_tensor(w_new, "w_new", dtype=model.weights_.dtype), "w_new")
    check_last_dim(w, model.weights_.shape[-1], "w_new", "number of ProMP weights of the model")
    batch = w.reshape(-1, w.shape[-1])
    grid = ee_grid(goal_grid, task)
    ee = expected_entropy(model, grid, task, alpha) if baseline is None else baseline
    data = torch.cat([model.weights_.expand(batch.shape[0], -1, -1), batch[:, None, :]], 1)
    after = _batched_refit_entropies(model, data, grid, alpha, task)
    if after is None:
        after = torch.tensor(
            [expected_entropy(refit_with(model, row), grid, task, alpha) for row in batch],
            dtype=w.dtype,
        )
    return (ee - after).reshape(w.shape[:-1])
