r"""Differences of ``log Γ`` and ``ψ`` that stay exact for huge arguments (Student-t with large df).

The t density and entropy contain ``log Γ(x + a) − log Γ(x)`` and ``ψ(x + a) − ψ(x)`` with
``x = ν/2`` and ``a = d/2``. Computed directly, both lose all their digits as ``ν`` grows (the
terms are ``~ x log x`` while the difference is ``~ a log x``: at ν = 1e20 the entropy was off
by 22 nats). For ``x ≥ SERIES_FROM`` they come from Stirling's series instead
(Abramowitz & Stegun 6.1.40 and 6.3.18):

``log Γ(x + a) − log Γ(x) − a log x``
``= (x + a − ½) log1p(a/x) − a + Σ_k c_k [(x+a)^{1−2k} − x^{1−2k}]``,
``c_k = B_{2k} / (2k (2k − 1))``, and

``ψ(x + a) − ψ(x) = log1p(a/x) + a / (2x(x + a)) − Σ_k e_k [(x+a)^{−2k} − x^{−2k}]``,
``e_k = B_{2k} / (2k)``; eight terms leave an error below 1e-17 for ``x ≥ 10``.
"""

from __future__ import annotations

import torch

#: Where the series replace the direct differences (x = ν/2).
SERIES_FROM = 10.0
# B_2k / (2k (2k − 1)) and B_2k / (2k), k = 1 … 8
_LGAMMA = (1 / 12, -1 / 360, 1 / 1260, -1 / 1680, 1 / 1188, -691 / 360360, 1 / 156, -3617 / 122400)
_DIGAMMA = (1 / 12, -1 / 120, 1 / 252, -1 / 240, 1 / 132, -691 / 32760, 1 / 12, -3617 / 8160)


def _split(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Mask of the series region and the arguments made safe for each branch."""
    big = x >= SERIES_FROM
    return big, torch.where(big, x, SERIES_FROM), torch.where(big, 1.0, x)


def lgamma_difference(x: torch.Tensor, a: float) -> torch.Tensor:
    """``log Γ(x + a) − log Γ(x) − a log x`` for ``x > 0``, ``a ≥ 0`` -> shape of ``x``."""
    big, xs, xd = _split(x)
    direct = torch.lgamma(xd + a) - torch.lgamma(xd) - a * torch.log(xd)
    if not bool(big.any()):
        return direct
    series = (xs + (a - 0.5)) * torch.log1p(a / xs) - a
    inv, inv_a = xs.reciprocal(), (xs + a).reciprocal()
    pow_, pow_a = inv, inv_a
    for c in _LGAMMA:
        series = series + c * (pow_a - pow_)
        pow_, pow_a = pow_ * inv * inv, pow_a * inv_a * inv_a
    return torch.where(big, series, direct)


def digamma_difference(x: torch.Tensor, a: float) -> torch.Tensor:
    """``(x + a) (ψ(x + a) − ψ(x))`` for ``x > 0``, ``a ≥ 0`` -> shape of ``x``
    (→ ``a`` as x → ∞)."""
    big, xs, xd = _split(x)
    direct = (xd + a) * (torch.digamma(xd + a) - torch.digamma(xd))
    if not bool(big.any()):
        return direct
    inv, inv_a = xs.reciprocal(), (xs + a).reciprocal()
    diff = torch.log1p(a / xs) + 0.5 * a * inv * inv_a
    sq, sq_a = inv * inv, inv_a * inv_a
    pow_, pow_a = sq, sq_a
    for e in _DIGAMMA:
        diff = diff - e * (pow_a - pow_)
        pow_, pow_a = pow_ * sq, pow_a * sq_a
    return torch.where(big, (xs + a) * diff, direct)
