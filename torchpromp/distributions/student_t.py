"""Multivariate Student-t distribution, parametrised by degrees of freedom, location and the
Cholesky factor of its *scale* matrix ``S`` (``Cov = ν / (ν - 2) · S`` for ``ν > 2``)."""

from __future__ import annotations

import math

import torch
from torch.distributions import Distribution, constraints
from torch.distributions.utils import lazy_property

from .._shapes import broadcast_shapes
from .._validation import as_float_tensor, check_finite, check_scale_tril
from ._contract import (
    check_df,
    check_sample_shape,
    check_value,
    parse_to,
    resolve_validate,
    split_infinite,
)
from .._linalg import half_logdet, log1p_ratio, tril_gram, whiten
from .._random import standard_normal, student_t_mixing
from ._special import digamma_difference, lgamma_difference

__all__ = ["MultivariateStudentT"]

LOG_2PI = math.log(2.0 * math.pi)


def student_t_log_density(
    df: torch.Tensor,
    maha: torch.Tensor,
    half_logdet_scale: torch.Tensor,
    d: int,
    log_maha: torch.Tensor | None = None,
) -> torch.Tensor:
    """Log density of a d-variate t from its squared Mahalanobis distance and ``½ log|S|``;
    ``log_maha`` (``log δ``, see :func:`~torchpromp._linalg.whiten`) keeps it finite
    where δ overflows.

    Written as ``D − d/2 log 2π − ½ log|S| − (ν+d)/2 log1p(δ/ν)`` with
    ``D = log Γ((ν+d)/2) − log Γ(ν/2) − d/2 log(ν/2)`` from a series for large ν, so it tends to
    the Gaussian log density as ν → ∞ without cancellation.
    """
    log1p = torch.log1p(maha / df) if log_maha is None else log1p_ratio(maha, log_maha, df)
    return (
        lgamma_difference(0.5 * df, 0.5 * d)
        - 0.5 * d * LOG_2PI
        - half_logdet_scale
        - 0.5 * (df + d) * log1p
    )


def student_t_entropy(df: torch.Tensor, half_logdet_scale: torch.Tensor, d: int) -> torch.Tensor:
    """Entropy of a d-variate t, df (...) and ``½ log|S|`` (...) -> (...):
    ``−log Γ((ν+d)/2) + log Γ(ν/2) + d/2 log(νπ) + ½ log|S| + (ν+d)/2 [ψ((ν+d)/2) − ψ(ν/2)]``,
    evaluated through the same large-ν series (→ the Gaussian ``d/2 (1 + log 2π) + ½ log|S|``)."""
    x = 0.5 * df
    return (
        0.5 * d * LOG_2PI
        + half_logdet_scale
        + digamma_difference(x, 0.5 * d)
        - lgamma_difference(x, 0.5 * d)
    )


def t_covariance_factor(df: torch.Tensor) -> torch.Tensor:
    """``ν/(ν-2)``, the ratio of a t's covariance to its scale, ``inf`` where ``ν ≤ 2``:
    df (...) -> (...)."""
    exists = df > 2
    safe = torch.where(exists, df, 3.0)  # no 0/0 in the unused branch (finite gradients)
    return torch.where(exists, safe / (safe - 2), math.inf)


def t_covariance(df: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """``ν/(ν-2) S``: df (...), scale (..., d, d) -> (..., d, d); every entry ``inf`` where
    ``ν ≤ 2`` (the covariance does not exist; no ``inf · 0 = NaN`` off the diagonal)."""
    exists = (df > 2)[..., None, None]
    factor = torch.where(exists, t_covariance_factor(df)[..., None, None], 1.0)
    return torch.where(exists, factor * scale, math.inf)


class MultivariateStudentT(Distribution):
    r"""Multivariate Student-t ``t(x | loc, S, ν)`` with ``S = scale_tril @ scale_tril.T``.

    Parameters
    ----------
    df: (...)
        Degrees of freedom ``0 < ν < inf`` (``ν = inf``, the Gaussian limit, is rejected: use
        ``torch.distributions.MultivariateNormal``; every finite ν is evaluated exactly).
    loc: (..., d)
        Location (the mean when ``ν > 1``).
    scale_tril: (..., d, d)
        Lower-triangular Cholesky factor of the scale matrix, positive diagonal.
    validate_args:
        As in ``torch.distributions``: None follows torch's global default
        (``Distribution.set_default_validate_args``). When validating, the parameters are checked
        here and ``log_prob`` rejects values outside the support (NaN).

    Notes
    -----
    ``log_prob`` matches ``scipy.stats.multivariate_t(loc, S, df)`` (tested to 1e-10) and, with
    ``entropy``, the closed forms to 1e-12 for ν from 1e-2 to 1e300 (mpmath): the
    ``log Γ`` / ``ψ`` differences come from Stirling series for large ν, so both tend to the
    Gaussian's. ``log_prob`` is ``−inf`` at infinite values and finite at every finite one.
    ``covariance_matrix`` is ``ν/(ν−2) S`` for ν > 2 and ``inf`` in every entry for ν ≤ 2 (it
    does not exist there).
    """

    arg_constraints = {
        "df": constraints.positive,
        "loc": constraints.real_vector,
        "scale_tril": constraints.lower_cholesky,
    }
    support = constraints.real_vector
    has_rsample = True

    def __init__(self, df, loc, scale_tril, validate_args: bool | None = None) -> None:
        validate = resolve_validate(validate_args)
        loc = as_float_tensor(loc, "loc", min_dim=1)
        scale_tril = as_float_tensor(scale_tril, "scale_tril", dtype=loc.dtype, device=loc.device)
        d = loc.shape[-1]
        if scale_tril.dim() < 2 or scale_tril.shape[-2:] != (d, d):
            raise ValueError(
                f"scale_tril must have shape (..., {d}, {d}) to match loc; "
                f"got {tuple(scale_tril.shape)}"
            )
        df = as_float_tensor(df, "df", dtype=loc.dtype, device=loc.device)
        try:
            batch_shape = broadcast_shapes(df.shape, loc.shape[:-1], scale_tril.shape[:-2])
        except RuntimeError as exc:
            raise ValueError(
                f"df {tuple(df.shape)}, loc {tuple(loc.shape)} and scale_tril "
                f"{tuple(scale_tril.shape)} do not broadcast to one batch shape"
            ) from exc
        if validate:  # torch's constraints let infinite df and loc through
            check_df(df, "df")
            check_finite(loc, "loc")
            check_scale_tril(scale_tril, "scale_tril")
        self.df = df.expand(batch_shape)
        self.loc = loc.expand(*batch_shape, d)
        self.scale_tril = scale_tril.expand(*batch_shape, d, d)
        super().__init__(batch_shape, torch.Size([d]), validate_args=False)
        self._validate_args = validate

    def _new(self, df, loc, scale_tril, batch_shape, _instance=None) -> MultivariateStudentT:
        """An instance of this class from trusted tensors (no checks), keeping ``validate_args``."""
        new = type(self).__new__(type(self)) if _instance is None else _instance
        new.df, new.loc, new.scale_tril = df, loc, scale_tril
        super(MultivariateStudentT, new).__init__(
            batch_shape, self.event_shape, validate_args=False
        )
        new._validate_args = self._validate_args
        return new

    def expand(self, batch_shape, _instance=None) -> MultivariateStudentT:
        """The same distribution broadcast to ``batch_shape`` (subclass and validation kept)."""
        batch_shape = torch.Size(batch_shape)
        d = self.event_shape[0]
        return self._new(
            self.df.expand(batch_shape),
            self.loc.expand(*batch_shape, d),
            self.scale_tril.expand(*batch_shape, d, d),
            batch_shape,
            _instance,
        )

    def to(self, *args, **kwargs) -> MultivariateStudentT:
        """A copy on another device and/or dtype, arguments as ``torch.Tensor.to``
        (e.g. ``t.to("cuda", torch.float32)``); an unavailable CUDA device is a ValueError."""
        device, dtype = parse_to(*args, **kwargs)
        move = lambda t: t.to(device=device, dtype=dtype)  # noqa: E731
        return self._new(move(self.df), move(self.loc), move(self.scale_tril), self.batch_shape)

    @lazy_property
    def scale(self) -> torch.Tensor:
        """Scale matrix ``S`` (..., d, d)."""
        return tril_gram(self.scale_tril)

    @property
    def mean(self) -> torch.Tensor:
        """``loc`` (..., d) for ν > 1, NaN where the mean does not exist (as torch's StudentT)."""
        nan = torch.full_like(self.loc, float("nan"))
        return torch.where((self.df > 1)[..., None], self.loc, nan)

    @property
    def mode(self) -> torch.Tensor:
        return self.loc

    @property
    def covariance_matrix(self) -> torch.Tensor:
        """``ν/(ν-2) · S`` (..., d, d) for ``ν > 2``; every entry ``inf`` where ``ν ≤ 2``."""
        return t_covariance(self.df, self.scale)

    @property
    def variance(self) -> torch.Tensor:
        """Marginal variances (..., d); ``inf`` where ``ν ≤ 2``."""
        return t_covariance_factor(self.df)[..., None] * self.scale.diagonal(dim1=-2, dim2=-1)

    def log_prob(self, value) -> torch.Tensor:
        """Log density, value (..., d) broadcast with ``batch_shape`` -> (...); ``−inf`` at
        infinite values; with validation on, NaN values are a ValueError."""
        value, infinite = split_infinite(check_value(self, value, self.loc))
        w = whiten(self.scale_tril, value, self.loc)
        out = student_t_log_density(
            self.df, w.maha, half_logdet(self.scale_tril), self.event_shape[0], w.log_maha
        )
        return out if infinite is None else torch.where(infinite, -math.inf, out)

    def rsample(self, sample_shape=(), generator: torch.Generator | None = None) -> torch.Tensor:
        """Reparametrised draw ``loc + L z · sqrt(ν / χ²_ν)``; ``generator`` makes it reproducible.
        Differentiable in ``loc``, ``scale_tril`` and ``df``."""
        shape = self._extended_shape(check_sample_shape(sample_shape))
        z = standard_normal(shape, self.loc, generator)
        mixing = student_t_mixing(self.df.expand(shape[:-1]), generator)
        return self.loc + (self.scale_tril @ z.unsqueeze(-1)).squeeze(-1) * mixing.unsqueeze(-1)

    def sample(self, sample_shape=(), generator: torch.Generator | None = None) -> torch.Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape, generator)

    def entropy(self) -> torch.Tensor:
        """Differential entropy (...) in nats (exact for every finite ν, see Notes)."""
        return student_t_entropy(self.df, half_logdet(self.scale_tril), self.event_shape[0])
