"""Closed-form quantities of Gaussian components: entropies and pairwise divergences.

All functions take Cholesky factors (never covariances or their inverses) and are batched:
``scale_tril (..., K, d, d)``, ``loc (..., K, d)``; pairwise results are ``(..., K, K)`` with the
first component axis ``i`` and the second ``j``.
"""

from __future__ import annotations

import math

import torch
from torch.distributions import Categorical, MixtureSameFamily, MultivariateNormal

from .._shapes import broadcast_shapes
from .._validation import check_finite, safe_cholesky
from ..distributions import MultivariateStudentT
from .._linalg import half_logdet, whiten

LOG_2PI_E = math.log(2.0 * math.pi) + 1.0


def check_alpha(alpha: float) -> float:
    """Validate the Chernoff exponent: a real number strictly inside (0, 1)."""
    if isinstance(alpha, torch.Tensor):
        if alpha.numel() != 1:
            raise ValueError(
                f"alpha must be a scalar in (0, 1); got a tensor of shape {tuple(alpha.shape)}"
            )
        alpha = alpha.item()
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)):
        raise TypeError(f"alpha must be a real number in (0, 1); got {type(alpha).__name__}")
    alpha = float(alpha)
    if not 0.0 < alpha < 1.0:
        raise ValueError(
            f"alpha must lie strictly between 0 and 1 (0.5 = Bhattacharyya); got {alpha}"
        )
    return alpha


def mixture_parts(gmm) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(log_weights (..., K), loc (..., K, d), scale_tril (..., K, d, d))`` of a Gaussian mixture.

    Accepts ``torchpromp.GaussianMixture`` (anything with ``log_weights``, ``loc`` and
    ``scale_tril``) and ``torch.distributions.MixtureSameFamily(Categorical, MultivariateNormal)``.
    The three tensors are broadcast to one batch shape. Student-t mixtures (anything with ``df``)
    are a ``TypeError`` that says to ``moment_match()`` first.
    """
    components = getattr(gmm, "component_distribution", None)
    if hasattr(gmm, "df") or isinstance(components, MultivariateStudentT):
        raise TypeError(
            f"gmm is a {type(gmm).__name__} with Student-t components; the Kolchinsky–Tracey "
            "bounds here are for Gaussian components and would ignore df (an 'upper bound' can "
            "then lie below the entropy). Bound the moment-matched mixture instead: "
            "lower_bound(mix.moment_match()), or estimate the t mixture's entropy with "
            "monte_carlo(mix, n)"
        )
    if isinstance(gmm, MixtureSameFamily):
        comp = gmm.component_distribution
        if not isinstance(comp, MultivariateNormal) or not isinstance(
            gmm.mixture_distribution, Categorical
        ):
            raise TypeError(
                "gmm must be a mixture of MultivariateNormal components with "
                f"Categorical weights; got components {type(comp).__name__}"
            )
        log_w, loc, tril = gmm.mixture_distribution.logits, comp.loc, comp.scale_tril
    elif all(hasattr(gmm, name) for name in ("log_weights", "loc", "scale_tril")):
        log_w, loc, tril = gmm.log_weights, gmm.loc, gmm.scale_tril
    else:
        raise TypeError(
            "gmm must be a GaussianMixture (log_weights, loc, scale_tril) or a torch "
            f"MixtureSameFamily of MultivariateNormal; got {type(gmm).__name__}"
        )
    check_finite(loc, "gmm.loc")
    check_finite(tril, "gmm.scale_tril")
    d = loc.shape[-1]
    batch = broadcast_shapes(log_w.shape, loc.shape[:-1], tril.shape[:-2])
    return log_w.expand(batch), loc.expand(*batch, d), tril.expand(*batch, d, d)


#: Mixtures whose largest scale entry lies outside ``2^±SCALE_LIMIT`` are rescaled before their
#: covariances are formed (which would overflow or underflow).
SCALE_LIMIT = 64


def rescaled(loc: torch.Tensor, scale_tril: torch.Tensor):
    """``(loc / s, scale_tril / s, d log s)`` with ``s`` a power of two per mixture (..., K, d, d),
    chosen so that no covariance ``L Lᵀ`` overflows or underflows; entropies of the rescaled mixture
    plus ``d log s`` are those of the original (exactly, for any affine-equivariant quantity).
    ``s = 1`` (tensors returned unchanged, offset 0) for scales within ``2^±64``."""
    exponent = torch.frexp(scale_tril.detach().abs().amax((-3, -2, -1))).exponent
    if not bool((exponent.abs() > SCALE_LIMIT).any()):
        return loc, scale_tril, 0.0
    exponent = torch.where(exponent.abs() > SCALE_LIMIT, exponent, 0)
    t = torch.ldexp(torch.ones_like(scale_tril[..., 0, 0, 0]), -exponent)
    offset = (scale_tril.shape[-1] * math.log(2.0)) * exponent.to(scale_tril.dtype)
    return loc * t[..., None, None], scale_tril * t[..., None, None, None], offset


def gaussian_entropy(scale_tril: torch.Tensor) -> torch.Tensor:
    """Entropy ``½ (d log 2πe + log|Σ|)`` of N(·, L Lᵀ): scale_tril (..., d, d) -> (...)."""
    return 0.5 * scale_tril.shape[-1] * LOG_2PI_E + half_logdet(scale_tril)


def _pairs(loc: torch.Tensor, scale_tril: torch.Tensor):
    """Mean differences ``μ_i − μ_j`` (..., K, K, d) and the factors broadcast as (i, ·) and (·, j)."""
    diff = loc.unsqueeze(-2) - loc.unsqueeze(-3)
    return diff, scale_tril.unsqueeze(-3), scale_tril.unsqueeze(-4)


def chernoff(loc: torch.Tensor, scale_tril: torch.Tensor, alpha: float) -> torch.Tensor:
    r"""Chernoff-α divergence ``C_α(p_i, p_j) = −log ∫ p_i^α p_j^{1−α}`` of all pairs -> (..., K, K).

    With ``Σ_α = (1−α) Σ_i + α Σ_j`` (α weights Σ_j while the exponent α sits on p_i,
    docs/concepts.md#moment-matching-and-entropy-bounds):
    ``C_α = α(1−α)/2 · Δᵀ Σ_α⁻¹ Δ + ½ log(|Σ_α| / (|Σ_i|^{1−α} |Σ_j|^α))``.
    """
    _, tril_i, tril_j = _pairs(loc, scale_tril)
    cov_i, cov_j = tril_i @ tril_i.mT, tril_j @ tril_j.mT
    cov_alpha = (1.0 - alpha) * cov_i + alpha * cov_j
    tril_alpha = safe_cholesky(0.5 * (cov_alpha + cov_alpha.mT), "pairwise Chernoff covariance")
    log_ratio = (
        half_logdet(tril_alpha) - (1.0 - alpha) * half_logdet(tril_i) - alpha * half_logdet(tril_j)
    )
    return 0.5 * alpha * (1.0 - alpha) * _pair_mahalanobis(tril_alpha, loc) + log_ratio


def _pair_mahalanobis(scale_tril: torch.Tensor, loc: torch.Tensor) -> torch.Tensor:
    """``(μ_i − μ_j)ᵀ (L Lᵀ)⁻¹ (μ_i − μ_j)`` of all pairs -> (..., K, K); ``inf`` (never NaN)
    where it overflows."""
    return whiten(scale_tril, loc.unsqueeze(-2), loc.unsqueeze(-3)).maha


def kl(loc: torch.Tensor, scale_tril: torch.Tensor) -> torch.Tensor:
    r"""``KL(p_i ‖ p_j) = ½ [tr(Σ_j⁻¹ Σ_i) + Δᵀ Σ_j⁻¹ Δ − d + log|Σ_j| − log|Σ_i|]`` -> (..., K, K)."""
    diff, tril_i, tril_j = _pairs(loc, scale_tril)
    shape = broadcast_shapes(tril_i.shape, tril_j.shape)
    tril_j = tril_j.expand(shape)
    trace = (
        torch.linalg.solve_triangular(tril_j, tril_i.expand(shape), upper=False)
        .pow(2)
        .sum((-2, -1))
    )
    d = loc.shape[-1]
    maha = _pair_mahalanobis(tril_j.expand(*diff.shape, d), loc)
    return 0.5 * (trace + maha - d) + half_logdet(tril_j) - half_logdet(tril_i)


def kolchinsky_tracey(
    log_weights: torch.Tensor, entropies: torch.Tensor, divergence: torch.Tensor, dim: int = -1
) -> torch.Tensor:
    r"""``Σ_i w_i H_i − Σ_i w_i log Σ_j w_j exp(−D_ij)`` in log-weight space.

    Parameters
    ----------
    log_weights, entropies: (..., K, ...)
        Normalised log weights and component entropies, component axis ``dim``.
    divergence: (..., K, K, ...)
        ``D_ij`` with ``i`` on axis ``dim - 1`` and ``j`` on axis ``dim`` (for ``dim < 0``).
    """
    inner = _logsumexp(log_weights.unsqueeze(dim - 1) - divergence, dim)
    return (log_weights.exp() * (entropies - inner)).sum(dim)


def _logsumexp(x: torch.Tensor, dim: int) -> torch.Tensor:
    """``log Σ exp x`` along ``dim`` with the shifted exponents clamped just above log(finfo.tiny)
    (−694 in float64), so ``exp`` never produces subnormal numbers (≈50× slower on x86); the clamp
    changes the result by less than the dtype's resolution."""
    top = x.detach().amax(dim, keepdim=True)
    floor = 0.98 * math.log(torch.finfo(x.dtype).tiny)
    return ((x - top).clamp_min(floor).exp().sum(dim)).log() + top.squeeze(dim)
