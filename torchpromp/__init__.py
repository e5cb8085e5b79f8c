"""torchpromp — Bayesian probabilistic movement primitives with active learning, in PyTorch.

Layers (DESIGN §1), each usable without the ones above it: :mod:`torchpromp.basis`,
:mod:`torchpromp.distributions`, :mod:`torchpromp.entropy`, :mod:`torchpromp.bgmm` /
:mod:`torchpromp.promp`, :mod:`torchpromp.optim`, :mod:`torchpromp.active`, :mod:`torchpromp.sim`
and :mod:`torchpromp.experiments`. The last three (and ``optim``) are imported on first use, so
``import torchpromp`` needs neither pybullet nor BoTorch; :class:`BayesianGMM` (and with it
scikit-learn) is also loaded on first use.
"""

import importlib as _importlib

from . import distributions, entropy
from ._version import __version__
from .basis import RBFBasis
from .distributions import GaussianMixture, MultivariateStudentT, StudentTMixture
from .promp import BayesianProMP
from .task import Task

_LAZY_SUBMODULES = ("bgmm", "optim", "active", "sim", "experiments", "cli")

__all__ = ["__version__", "RBFBasis", "MultivariateStudentT", "StudentTMixture", "GaussianMixture",
           "BayesianGMM", "BayesianProMP", "Task", "distributions", "entropy", *_LAZY_SUBMODULES]


def __getattr__(name: str):
    if name == "BayesianGMM":  # a scikit-learn estimator: importing it imports scikit-learn
        from .bgmm import BayesianGMM

        globals()[name] = BayesianGMM
        return BayesianGMM
    if name in _LAZY_SUBMODULES:
        module = _importlib.import_module(f"{__name__}.{name}")
        globals()[name] = module
        return module
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
