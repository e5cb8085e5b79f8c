"""Entropy of Gaussian mixtures and the fast epistemic acquisition bound
(docs/concepts.md#moment-matching-and-entropy-bounds).

- :func:`lower_bound` / :func:`upper_bound`: Kolchinsky–Tracey bounds (Chernoff-α / KL).
- :func:`monte_carlo`: ``−mean log p`` over samples, with an optional standard error.
- :class:`EpistemicLowerBound` / :func:`epistemic_lower_bound`: lower bound of the moment-matched
  epistemic part of a conditional Student-t mixture, batched over queries, precomputed per model
  (:func:`prepare_epistemic_lower_bound`: that precomputation, cached with the mixture);
  :func:`naive_epistemic_lower_bound` is the slow reference path it is tested against.
"""

from .bounds import lower_bound, monte_carlo, upper_bound
from .epistemic import (
    EpistemicLowerBound,
    epistemic_lower_bound,
    naive_epistemic_lower_bound,
    prepare_epistemic_lower_bound,
)

__all__ = [
    "lower_bound",
    "upper_bound",
    "monte_carlo",
    "EpistemicLowerBound",
    "epistemic_lower_bound",
    "prepare_epistemic_lower_bound",
    "naive_epistemic_lower_bound",
]
