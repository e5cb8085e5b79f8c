"""torchpromp — Bayesian probabilistic movement primitives with active learning, in PyTorch."""

from ._version import __version__
from .basis import RBFBasis

__all__ = ["__version__", "RBFBasis"]
