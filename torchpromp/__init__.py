"""torchpromp — Bayesian probabilistic movement primitives with active learning, in PyTorch."""

from . import distributions
from ._version import __version__
from .basis import RBFBasis
from .distributions import GaussianMixture, MultivariateStudentT, StudentTMixture

__all__ = ["__version__", "RBFBasis", "MultivariateStudentT", "StudentTMixture", "GaussianMixture",
           "distributions"]
