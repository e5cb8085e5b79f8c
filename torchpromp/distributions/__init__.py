"""Distributions in ``torch.distributions`` style: the multivariate Student-t and finite
Student-t / Gaussian mixtures with closed-form marginals, affine maps and conditionals."""

from .mixture import DELTA_FLOOR, AffineObservation, GaussianMixture, StudentTMixture
from .student_t import MultivariateStudentT

__all__ = [
    "MultivariateStudentT",
    "StudentTMixture",
    "GaussianMixture",
    "AffineObservation",
    "DELTA_FLOOR",
]
