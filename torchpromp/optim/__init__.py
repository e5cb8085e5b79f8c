"""Acquisition optimisers: maximise a differentiable objective ``f: (n, q) -> (n,)`` over a box.

``maximize(f, bounds, method=...)`` with ``method`` one of

* ``"newton"`` (default) — batched multi-start projected Newton ascent in torch, Hessians from
  finite differences of gradients in the same batch; for boxes of a few dimensions;
* ``"gradient"`` — batched multi-start projected gradient ascent in torch (any dimension);
* ``"botorch"`` — BoTorch ``optimize_acqf`` on ``f`` wrapped as an acquisition function;
* ``"tpe"`` — hyperopt TPE with 100 evaluations, as in the paper;
* ``"gp-bo"`` — BoTorch GP-based Bayesian optimisation (``SingleTaskGP`` + log expected
  improvement), black-box, TPE-100's budget;
* ``"random"`` — uniform random search (1000 points).

A new method plugs in with :func:`register_method`. Optimisers know nothing of where the objective
comes from (docs/index.md).
"""

# registration order = the order methods are listed in error messages
from . import gradient as _gradient  # noqa: F401 - registers "gradient"
from . import newton as _newton  # noqa: F401 - registers "newton"
from . import botorch_acqf as _botorch_acqf  # noqa: F401 - registers "botorch"
from . import tpe as _tpe  # noqa: F401 - registers "tpe"
from . import gp_bo as _gp_bo  # noqa: F401 - registers "gp-bo"
from . import random_search as _random_search  # noqa: F401 - registers "random"
from .base import (
    History,
    OptimizationResult,
    TrackedObjective,
    available_methods,
    box_corners,
    maximize,
    register_method,
    sobol_starts,
    trailing_starts,
    validate_bounds,
)

__all__ = [
    "maximize",
    "available_methods",
    "register_method",
    "OptimizationResult",
    "History",
    "TrackedObjective",
    "validate_bounds",
    "box_corners",
    "sobol_starts",
    "trailing_starts",
]
