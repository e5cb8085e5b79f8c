"""Multivariate Student-t distribution, parametrised by degrees of freedom, location and the
Cholesky factor of its *scale* matrix ``S`` (``Cov = ν / (ν - 2) · S`` for ``ν > 2``)."""

from __future__ import annotations

import math

import torch
from torch.distributions import Distribution, constraints
from torch.distributions.utils import lazy_property

from .._validation import check_finite, check_positive
from ._linalg import gram, half_logdet, log1p_ratio, mahalanobis
from ._random import standard_normal, student_t_mixing

__all__ = ["MultivariateStudentT"]


def student_t_log_density(df: torch.Tensor, maha: torch.Tensor, half_logdet_scale: torch.Tensor,
                          d: int, log_maha: torch.Tensor | None = None) -> torch.Tensor:
    """Log density of a d-variate t from its squared Mahalanobis distance and ``½ log|S|``;
    ``log_maha`` (``log δ``, see :func:`~torchpromp.distributions._linalg.whiten`) keeps it finite
    where δ overflows."""
    log1p = torch.log1p(maha / df) if log_maha is None else log1p_ratio(maha, log_maha, df)
    return (torch.lgamma(0.5 * (df + d)) - torch.lgamma(0.5 * df) - 0.5 * d * torch.log(df * math.pi)
            - half_logdet_scale - 0.5 * (df + d) * log1p)


def t_covariance_factor(df: torch.Tensor) -> torch.Tensor:
    """``ν/(ν-2)``, the ratio of a t's covariance to its scale, ``inf`` where ``ν ≤ 2``: df (...) -> (...)."""
    return torch.where(df > 2, df / (df - 2), torch.full_like(df, float("inf")))


class MultivariateStudentT(Distribution):
    r"""Multivariate Student-t ``t(x | loc, S, ν)`` with ``S = scale_tril @ scale_tril.T``.

    Parameters
    ----------
    df: (...)
        Degrees of freedom ``ν > 0``.
    loc: (..., d)
        Location (the mean when ``ν > 1``).
    scale_tril: (..., d, d)
        Lower-triangular Cholesky factor of the scale matrix, positive diagonal.
    validate_args:
        As in ``torch.distributions``.

    Notes
    -----
    ``log_prob`` matches ``scipy.stats.multivariate_t(loc, S, df)`` (tested to 1e-10).
    ``entropy`` is the closed form
    ``-log Γ((ν+d)/2) + log Γ(ν/2) + d/2 log(νπ) + ½ log|S| + (ν+d)/2 [ψ((ν+d)/2) - ψ(ν/2)]``.
    """

    arg_constraints = {"df": constraints.positive, "loc": constraints.real_vector,
                       "scale_tril": constraints.lower_cholesky}
    support = constraints.real_vector
    has_rsample = True

    def __init__(self, df, loc: torch.Tensor, scale_tril: torch.Tensor, validate_args: bool | None = None) -> None:
        if loc.dim() < 1:
            raise ValueError(f"loc must be at least one-dimensional (..., d); got shape {tuple(loc.shape)}")
        if scale_tril.dim() < 2 or scale_tril.shape[-2:] != (loc.shape[-1], loc.shape[-1]):
            raise ValueError(f"scale_tril must have shape (..., {loc.shape[-1]}, {loc.shape[-1]}) to match loc; "
                             f"got {tuple(scale_tril.shape)}")
        df = torch.as_tensor(df, dtype=loc.dtype, device=loc.device)
        if validate_args is not False:  # torch's constraints let infinite df and loc through
            check_positive(df, "df")
            check_finite(loc, "loc")
        batch_shape = torch.broadcast_shapes(df.shape, loc.shape[:-1], scale_tril.shape[:-2])
        d = loc.shape[-1]
        self.df = df.expand(batch_shape)
        self.loc = loc.expand(*batch_shape, d)
        self.scale_tril = scale_tril.expand(*batch_shape, d, d)
        super().__init__(batch_shape, torch.Size([d]), validate_args=validate_args)

    def expand(self, batch_shape, _instance=None):
        batch_shape = torch.Size(batch_shape)
        d = self.event_shape[0]
        return MultivariateStudentT(self.df.expand(batch_shape), self.loc.expand(*batch_shape, d),
                                    self.scale_tril.expand(*batch_shape, d, d), validate_args=False)

    @lazy_property
    def scale(self) -> torch.Tensor:
        """Scale matrix ``S`` (..., d, d)."""
        return gram(self.scale_tril)

    @property
    def mean(self) -> torch.Tensor:
        nan = torch.full_like(self.loc, float("nan"))
        return torch.where((self.df > 1)[..., None], self.loc, nan)

    @property
    def mode(self) -> torch.Tensor:
        return self.loc

    @property
    def covariance_matrix(self) -> torch.Tensor:
        """``ν/(ν-2) · S`` for ``ν > 2``, ``inf`` otherwise (as ``torch.distributions.StudentT``)."""
        return t_covariance_factor(self.df)[..., None, None] * self.scale

    @property
    def variance(self) -> torch.Tensor:
        return self.covariance_matrix.diagonal(dim1=-2, dim2=-1)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        if self._validate_args:
            self._validate_sample(value)
        d = self.event_shape[0]
        maha = mahalanobis(self.scale_tril, value - self.loc)
        return student_t_log_density(self.df, maha, half_logdet(self.scale_tril), d)

    def rsample(self, sample_shape=torch.Size(), generator: torch.Generator | None = None) -> torch.Tensor:
        """Reparametrised draw ``loc + L z · sqrt(ν / χ²_ν)``; ``generator`` makes it reproducible."""
        shape = self._extended_shape(sample_shape)
        z = standard_normal(shape, self.loc, generator)
        mixing = student_t_mixing(self.df.expand(shape[:-1]), generator)
        return self.loc + (self.scale_tril @ z.unsqueeze(-1)).squeeze(-1) * mixing.unsqueeze(-1)

    def sample(self, sample_shape=torch.Size(), generator: torch.Generator | None = None) -> torch.Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape, generator)

    def entropy(self) -> torch.Tensor:
        d = self.event_shape[0]
        nu = self.df
        return (-torch.lgamma(0.5 * (nu + d)) + torch.lgamma(0.5 * nu) + 0.5 * d * torch.log(nu * math.pi)
                + half_logdet(self.scale_tril)
                + 0.5 * (nu + d) * (torch.digamma(0.5 * (nu + d)) - torch.digamma(0.5 * nu)))
