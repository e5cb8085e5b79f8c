"""Entropy of Gaussian mixtures: Kolchinsky–Tracey bounds and a Monte-Carlo estimate.

Kolchinsky & Tracey (2017), "Estimating mixture entropy with pairwise distances": for any
pairwise distance ``D``, ``Ĥ_D = Σ_i w_i H(p_i) − Σ_i w_i log Σ_j w_j exp(−D(p_i, p_j))``;
``D = C_α`` (Chernoff-α, any α in (0, 1)) gives a lower bound and ``D = KL`` an upper bound of
the mixture entropy. Both are exact for one component and differentiable in every parameter.
"""

from __future__ import annotations

import inspect
import math

import torch

from .._validation import check_int
from .._random import run_seeded
from ._gaussian import (
    check_alpha,
    chernoff,
    gaussian_entropy,
    kl,
    kolchinsky_tracey,
    mixture_parts,
    rescaled,
)

__all__ = ["lower_bound", "upper_bound", "monte_carlo"]


def lower_bound(gmm, alpha: float = 0.5) -> torch.Tensor:
    r"""Kolchinsky–Tracey lower bound of the entropy of a Gaussian mixture (paper eq 17–18).

    ``H ≥ Σ_i π_i ½(d log 2πe + log|Σ_i|) − Σ_i π_i log Σ_j π_j exp(−C_α(p_i, p_j))`` with
    ``C_α(p_i, p_j) = −log ∫ p_i^α p_j^{1−α}``; α = ½ is the Bhattacharyya bound (the tightest
    member in the symmetric case).

    Parameters
    ----------
    gmm:
        ``torchpromp.GaussianMixture`` or ``torch.distributions.MixtureSameFamily`` of
        ``MultivariateNormal`` components, batch shape ``(...)``, ``K`` components, ``d`` dims.
        A ``StudentTMixture`` is a ``TypeError``: the bound would ignore ``df`` (at df = 3 the
        "upper" bound lies below the entropy); bound ``mix.moment_match()`` instead, as the
        paper's acquisitions do (eq 16–17).
    alpha:
        Chernoff exponent in (0, 1).

    Returns
    -------
    (...)
        The bound in nats, differentiable in the mixture parameters.
    """
    alpha = check_alpha(alpha)
    log_w, loc, tril = mixture_parts(gmm)
    loc, tril, offset = rescaled(loc, tril)
    return kolchinsky_tracey(log_w, gaussian_entropy(tril), chernoff(loc, tril, alpha)) + offset


def upper_bound(gmm) -> torch.Tensor:
    r"""Kolchinsky–Tracey upper bound ``Σ_i π_i H_i − Σ_i π_i log Σ_j π_j exp(−KL(p_i‖p_j))``.

    Never larger than the classic ``Σ_i π_i H_i + H(π)`` bound. ``gmm`` as in :func:`lower_bound`
    (Gaussian components only: a ``StudentTMixture`` is a ``TypeError``); returns ``(...)``.
    """
    log_w, loc, tril = mixture_parts(gmm)
    loc, tril, offset = rescaled(loc, tril)
    return kolchinsky_tracey(log_w, gaussian_entropy(tril), kl(loc, tril)) + offset


def _draw(dist, n: int, generator: torch.Generator | None) -> torch.Tensor:
    """``dist.sample((n,), generator)``; samplers without a generator argument (torch's own) run
    through :func:`~torchpromp._random.run_seeded` (reproducible, global state kept)."""
    if generator is not None and "generator" in inspect.signature(dist.sample).parameters:
        return dist.sample((n,), generator=generator)
    return run_seeded(generator, lambda: dist.sample((n,)))


def monte_carlo(
    dist,
    n_samples: int,
    generator: torch.Generator | None = None,
    *,
    return_std_error: bool = False,
    chunk_size: int = 8192,
):
    r"""Monte-Carlo entropy estimate ``−mean log p(x_s)``, ``x_s ~ p``.

    Parameters
    ----------
    dist:
        Any distribution with ``sample(sample_shape[, generator])`` and ``log_prob``, batch ``(...)``
        (Gaussian or Student-t mixtures, torch distributions).
    n_samples:
        Number of draws per batch element (≥ 2).
    generator:
        Optional ``torch.Generator``: same generator state and ``chunk_size``, same estimate.
    return_std_error:
        Also return the standard error ``std(log p) / √n`` of the estimate.
    chunk_size:
        Draws processed at a time, to bound memory.

    Returns
    -------
    (...) or ((...), (...))
        The estimate in nats (not differentiable), and its standard error when asked.
    """
    n_samples, chunk_size = (
        check_int(n_samples, "n_samples", 2),
        check_int(chunk_size, "chunk_size", 1),
    )
    if not (callable(getattr(dist, "sample", None)) and callable(getattr(dist, "log_prob", None))):
        raise TypeError(
            f"dist must be a distribution with sample() and log_prob(); got {type(dist).__name__}"
        )
    with torch.no_grad():
        log_p = torch.cat(
            [
                dist.log_prob(_draw(dist, min(chunk_size, n_samples - start), generator))
                for start in range(0, n_samples, chunk_size)
            ]
        )
    estimate = -log_p.mean(0)
    if not return_std_error:
        return estimate
    return estimate, log_p.std(0) / math.sqrt(n_samples)
