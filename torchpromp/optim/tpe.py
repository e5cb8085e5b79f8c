"""hyperopt's Tree-structured Parzen Estimator, the optimiser the paper used (100 evaluations).

hyperopt is imported only when this method runs, so the rest of the library works without it.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import torch

from .base import TrackedObjective, box_corners, register_method

__all__ = ["tpe"]


@register_method("tpe")
def tpe(
    objective: TrackedObjective,
    bounds: torch.Tensor,
    *,
    seed: int,
    max_evals: int = 100,
    n_startup_jobs: int = 20,
    corners: bool = False,
) -> None:
    """Sequential TPE search with a uniform prior per dimension, one point per evaluation.

    Parameters
    ----------
    max_evals:
        Number of objective evaluations (the paper: 100).
    n_startup_jobs:
        Random evaluations before TPE's model is used (hyperopt's default 20).
    corners:
        Also evaluate the ``2^q`` box corners afterwards (off by default, as in the paper).
    """
    try:
        from hyperopt import STATUS_OK, Trials, fmin, hp
        from hyperopt import tpe as hyperopt_tpe
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("method 'tpe' needs hyperopt: pip install 'torchpromp[bo]'") from exc
    if int(max_evals) < 1:
        raise ValueError(f"max_evals must be >= 1; got {max_evals}")
    q = bounds.shape[1]
    lower, upper = bounds.cpu().numpy()
    space = [hp.uniform(f"x{i}", float(lower[i]), float(upper[i])) for i in range(q)]

    def loss(point: list[float]) -> dict[str, object]:
        x = torch.tensor([point], dtype=torch.float64, device=bounds.device)
        x = torch.minimum(torch.maximum(x, bounds[0]), bounds[1])
        value = float(objective.evaluate(x)[0])
        return {"loss": -value if value > -np.inf else np.inf, "status": STATUS_OK}

    fmin(
        loss,
        space,
        algo=partial(hyperopt_tpe.suggest, n_startup_jobs=int(n_startup_jobs)),
        max_evals=int(max_evals),
        trials=Trials(),
        rstate=np.random.default_rng(seed),
        show_progressbar=False,
    )
    if corners:
        objective.evaluate(box_corners(bounds))
