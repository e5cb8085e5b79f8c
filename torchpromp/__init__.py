"""torchpromp — Bayesian probabilistic movement primitives with active learning, in PyTorch.

Layers (see the docs' *Concepts* page), each usable without the ones above it:
:mod:`torchpromp.basis`, :mod:`torchpromp.distributions`, :mod:`torchpromp.entropy`,
:mod:`torchpromp.bgmm` / :mod:`torchpromp.promp`, :mod:`torchpromp.optim`,
:mod:`torchpromp.active`, :mod:`torchpromp.sim` and :mod:`torchpromp.experiments`.

Every public name is loaded on first use (PEP 562 module ``__getattr__``), so ``import torchpromp``
imports neither torch nor scikit-learn, pybullet, BoTorch or matplotlib; ``torchpromp.RBFBasis``
imports :mod:`torchpromp.basis` (and torch) the first time it is read.
"""

from __future__ import annotations

import importlib as _importlib
from typing import TYPE_CHECKING

from ._version import __version__

# Public name -> module that defines it (relative to this package). A submodule maps to itself.
# To export a new name lazily, add ONE line here; `__all__`, `dir()` and attribute access follow.
_LAZY: dict[str, str] = {
    "RBFBasis": ".basis",
    "MultivariateStudentT": ".distributions",
    "StudentTMixture": ".distributions",
    "GaussianMixture": ".distributions",
    "BayesianGMM": ".bgmm",
    "BayesianProMP": ".promp",
    "Task": ".task",
    "Layout": ".layout",
    "Goal": ".layout",
    "ViaPoint": ".viapoints",
    "TrajectoryDistribution": ".trajectory",
    "TrajectoryMoments": ".trajectory",
    # submodules
    "basis": ".basis",
    "distributions": ".distributions",
    "entropy": ".entropy",
    "bgmm": ".bgmm",
    "promp": ".promp",
    "task": ".task",
    "layout": ".layout",
    "trajectory": ".trajectory",
    "viapoints": ".viapoints",
    "demos": ".demos",
    "limits": ".limits",
    "datasets": ".datasets",
    "teach": ".teach",
    "optim": ".optim",
    "active": ".active",
    "sim": ".sim",
    "experiments": ".experiments",
    "cli": ".cli",
}

__all__ = ["__version__", *_LAZY]

if TYPE_CHECKING:  # static analysers and IDEs see the eager imports
    from . import active, cli, distributions, entropy, experiments, optim, sim  # noqa: F401
    from .basis import RBFBasis  # noqa: F401
    from .bgmm import BayesianGMM  # noqa: F401
    from .distributions import GaussianMixture, MultivariateStudentT, StudentTMixture  # noqa: F401
    from .layout import Goal, Layout  # noqa: F401
    from .promp import BayesianProMP  # noqa: F401
    from .task import Task  # noqa: F401
    from .trajectory import TrajectoryDistribution, TrajectoryMoments  # noqa: F401
    from .viapoints import ViaPoint  # noqa: F401


def __getattr__(name: str):
    try:
        target = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    module = _importlib.import_module(target, __name__)
    value = module if target.lstrip(".") == name else getattr(module, name)
    globals()[name] = value  # later reads skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
