"""Finite mixtures of multivariate Student-t and Gaussian distributions.

Both mixtures store their components on an explicit axis ``K`` that trails the batch dimensions:
``log_weights (..., K)``, ``loc (..., K, d)``, ``scale_tril (..., K, d, d)`` (and ``df (..., K)``
for the t-mixture). ``batch_shape`` is ``(...)`` — typically the queries of a conditioning — and
``event_shape`` is ``(d,)``. Marginals, affine maps and conditionals are closed-form and return
mixtures of the same family; the t-mixture's conditional can be split into its aleatoric and
epistemic parts (paper eqs 13–15) and moment-matched to a Gaussian mixture (eq 16).

A conditional keeps its scales factored: every component's conditional scale is a per-query
scalar times a query-independent matrix (the Schur complement, eqs 10–12), so a conditioned
mixture stores one shared Cholesky factor per component and one scalar per query and component
(``scale_tril_factors``), O(K·d_o² + M·K·d_o) memory for M queries. ``log_prob``, ``sample``,
``marginal``, ``affine``, ``condition`` and ``moment_match`` work on the factored form; the dense
per-query ``scale_tril`` (..., K, d, d) is formed only when it is read. The per-query component
locations (..., K, d_o) are formed only when ``loc`` is read too: the mixture ``mean`` of a
conditional needs only the weighted inputs and the K gains.
"""

from __future__ import annotations

import math
import numbers
from typing import Literal

import torch
from torch.distributions import Distribution, constraints
from torch.distributions.utils import lazy_property

from .._shapes import broadcast_shapes
from .._validation import (
    as_float_tensor,
    as_index,
    check_finite,
    check_probability_vector,
    check_scale_tril,
    complement_index,
    safe_cholesky,
)
from ._contract import (
    check_df,
    check_sample_shape,
    check_value,
    parse_to,
    resolve_validate,
    split_infinite,
)
from .._linalg import (
    add_rowvec_matmul,
    exp_or_inf,
    gram,
    tril_gram,
    half_logdet,
    mahalanobis,
    sub_matrix,
    whiten,
)
from .._random import categorical, standard_normal, student_t_mixing
from .student_t import student_t_log_density, t_covariance

__all__ = ["StudentTMixture", "GaussianMixture", "AffineObservation", "DELTA_FLOOR"]

#: Floor on the Mahalanobis distance δ of the epistemic scale ``δ/(ν+d_i)·C``
#: (docs/concepts.md#aleatoric-and-epistemic-parts): at
#: ``x = m^i`` the epistemic part vanishes and its log-determinant would be ``-inf``.
DELTA_FLOOR = 1e-12

Part = Literal["full", "aleatoric", "epistemic"]


def _check_noise(
    noise, k: int | None = None, like: torch.Tensor | None = None
) -> float | torch.Tensor:
    """An observation variance: a finite real number >= 0 or, where ``k`` rows are observed, a
    tensor of ``k`` such variances (returned as ``like``'s dtype and device, or as the float 0
    when every entry is 0)."""
    if k is not None and isinstance(noise, torch.Tensor) and noise.dim():
        if noise.shape != (k,):
            raise ValueError(
                f"noise must be a number or have shape (k={k},) (one variance per row); "
                f"got shape {tuple(noise.shape)}"
            )
        noise = noise.to(dtype=like.dtype, device=like.device)
        if not bool((torch.isfinite(noise) & (noise >= 0)).all()):
            raise ValueError("noise must hold finite variances >= 0 (0 = exact)")
        return noise if bool((noise > 0).any()) else 0.0
    if isinstance(noise, torch.Tensor) and noise.dim() == 0:
        noise = float(noise)
    if isinstance(noise, bool) or not isinstance(noise, numbers.Real):
        raise TypeError(
            f"noise must be a real number (a variance >= 0); got {type(noise).__name__}"
        )
    if not (noise >= 0 and math.isfinite(noise)):
        raise ValueError(f"noise must be a finite variance >= 0; got {noise!r}")
    return float(noise)


def _check_part_eps(part, eps) -> None:
    if part not in ("full", "aleatoric", "epistemic"):
        raise ValueError(f'part must be "full", "aleatoric" or "epistemic"; got {part!r}')
    if (
        isinstance(eps, bool)
        or not isinstance(eps, (int, float))
        or not (math.isfinite(eps) and eps > 0)
    ):
        raise ValueError(f"eps must be a positive finite number (the floor on δ); got {eps!r}")


def _expand(tensor: torch.Tensor, shape: tuple) -> torch.Tensor:
    """``tensor.expand(shape)``, or ``tensor`` itself where it has that shape already."""
    return tensor if tensor.shape == shape else tensor.expand(shape)


class _PendingCholesky:
    """A symmetric positive-definite matrix (..., d, d) — or a function computing it — whose
    Cholesky factor is taken only when first needed (a conditional's Schur complements: its mean
    and weights never need them). ``shape`` is known without computing the matrix."""

    def __init__(self, matrix, name: str, shape: torch.Size | None = None) -> None:
        self._matrix, self.name = matrix, name
        self._shape = matrix.shape if shape is None else shape

    @property
    def shape(self) -> torch.Size:
        return self._shape

    @property
    def matrix(self) -> torch.Tensor:
        if callable(self._matrix):
            matrix = self._matrix()
            self._matrix = 0.5 * (matrix + matrix.mT)
        return self._matrix

    def factor(self) -> torch.Tensor:
        return safe_cholesky(self.matrix, self.name)


def _pending_schur(prior_scale, gain_t: torch.Tensor) -> _PendingCholesky:
    """The Schur complement ``S_oo − S_oi S_ii⁻¹ S_io = prior_scale() − gain_tᵀ gain_t`` and its
    factor, formed on first use only; ``gain_t (..., d_i, d_o)`` is ``L_i⁻¹ S_io``."""
    d_o = gain_t.shape[-1]
    return _PendingCholesky(
        lambda: prior_scale() - gain_t.mT @ gain_t,
        "conditional scale (Schur complement)",
        torch.Size((*gain_t.shape[:-2], d_o, d_o)),
    )


class _PendingLoc:
    """A conditional's component locations ``base + rows @ matrix`` (..., K, d_o), formed only
    when read. The mixture mean needs only their weighted sum: one product of the weighted rows
    ``(M, K + K·d_i)`` with the stacked ``[base; gains]`` ``(K + K·d_i, d_o)``, never the
    ``(M, K, d_o)`` tensor.

    Parameters
    ----------
    base: (*B, K, m)
    rows: (*Q, *B, K, n)
    matrix: (*B', K, n, m)
        ``B'`` broadcastable to ``B``.
    """

    def __init__(self, base: torch.Tensor, rows: torch.Tensor, matrix: torch.Tensor) -> None:
        self.base, self.rows, self.matrix = base, rows, matrix
        self.shape = torch.Size(
            (*broadcast_shapes(rows.shape[:-1], base.shape[:-1]), base.shape[-1])
        )

    def value(self) -> torch.Tensor:
        return add_rowvec_matmul(self.base, self.rows, self.matrix)

    def weighted_sum(self, weights: torch.Tensor) -> torch.Tensor:
        """``Σ_k weights_k loc_k``: weights (*Q, *B, K) -> (*Q, *B, m)."""
        base, rows = self.base, self.rows
        batch, (K, m), n = base.shape[:-2], base.shape[-2:], rows.shape[-1]
        n_lead = rows.dim() - base.dim()
        if (
            n_lead < 0
            or rows.shape[n_lead:-1] != base.shape[:-1]
            or weights.shape != rows.shape[:-1]
        ):
            return (weights.unsqueeze(-1) * self.value()).sum(-2)
        lead = rows.shape[:n_lead]
        stacked = torch.cat(
            [base, self.matrix.expand(*batch, K, n, m).reshape(*batch, K * n, m)], -2
        )
        coef = torch.cat(
            [weights, (weights.unsqueeze(-1) * rows).flatten(-2)], -1
        )  # (*Q, *B, K + K n)
        coef = coef.reshape(-1, *batch, K * (n + 1)).movedim(0, -2)  # (*B, Q, K + K n)
        return (coef @ stacked).movedim(-2, 0).reshape(*lead, *batch, m)


class _Mixture(Distribution):
    """Shared machinery: shapes, log_prob, sampling, marginals, affine maps, conditioning.

    Subclasses supply the component family through ``_component_log_prob``,
    ``_component_noise`` and ``_conditional_scale``, and carry their per-component parameters in
    ``_params`` (a dict of tensors of shape (..., K)).
    """

    support = constraints.real_vector
    has_rsample = False
    # each parameter's event covers the component axis K: loc (..., K, d), scale_tril (..., K, d, d),
    # log_weights and df (..., K), so ``constraint.check(value)`` has the mixture's batch shape
    arg_constraints = {
        "log_weights": constraints.real_vector,
        "loc": constraints.independent(constraints.real, 2),
        "scale_tril": constraints.independent(constraints.lower_cholesky, 1),
    }

    def __init__(
        self,
        log_weights: torch.Tensor,
        loc: torch.Tensor,
        scale_tril: torch.Tensor,
        params: dict[str, torch.Tensor],
        validate_args: bool | None,
        tril_root: torch.Tensor | None = None,
    ) -> None:
        K, d = loc.shape[-2], loc.shape[-1]
        shapes = [
            log_weights.shape[:-1],
            loc.shape[:-2],
            scale_tril.shape[:-3],
            *(p.shape[:-1] for p in params.values()),
        ]
        if tril_root is not None:
            shapes.append(tril_root.shape[:-1])
        try:
            batch_shape = broadcast_shapes(*shapes)
        except RuntimeError as exc:
            raise ValueError(
                "the weights, loc, scale_tril (and df) do not broadcast to one batch "
                f"shape: {tuple(log_weights.shape)}, {tuple(loc.shape)}, "
                f"{tuple(scale_tril.shape)}"
            ) from exc
        self.log_weights = _expand(log_weights, (*batch_shape, K))
        # a conditional's locations may be pending (a _PendingLoc): formed on first read of ``loc``
        self._loc_value = (
            loc if isinstance(loc, _PendingLoc) else _expand(loc, (*batch_shape, K, d))
        )
        # the component scale factors are ``tril_root[..., None, None] * _tril``: ``_tril`` keeps
        # its own (broadcastable) batch shape, shared by the queries; ``scale_tril`` is lazy, and
        # ``_tril`` itself may be pending (a _PendingCholesky of the shared scale)
        self._tril_value = scale_tril
        self._tril_root = None if tril_root is None else _expand(tril_root, (*batch_shape, K))
        self._params = {name: _expand(p, (*batch_shape, K)) for name, p in params.items()}
        for name, p in self._params.items():
            setattr(self, name, p)
        super().__init__(batch_shape, torch.Size([d]), validate_args=False)
        self._validate_args = resolve_validate(validate_args)

    # ---------------------------------------------------------------- construction helpers
    @staticmethod
    def _check_parts(weights, log_weights, loc, scale_tril, validate: bool):
        """Normalise the weight parametrisation and validate shapes / values."""
        if loc.dim() < 2:
            raise ValueError(f"loc must have shape (..., K, d); got {tuple(loc.shape)}")
        K, d = loc.shape[-2:]
        if scale_tril.dim() < 3 or scale_tril.shape[-3:] != (K, d, d):
            raise ValueError(
                f"scale_tril must have shape (..., K={K}, d={d}, d={d}) to match loc; "
                f"got {tuple(scale_tril.shape)}"
            )
        if (weights is None) == (log_weights is None):
            raise ValueError("give exactly one of weights or log_weights")
        if log_weights is None:
            weights = as_float_tensor(weights, "weights", dtype=loc.dtype, device=loc.device)
            if weights.dim() < 1 or weights.shape[-1] != K:
                raise ValueError(
                    f"weights must have shape (..., K={K}); got {tuple(weights.shape)}"
                )
            if validate:
                check_probability_vector(weights, "weights")
            log_weights = torch.log(weights)
        else:
            log_weights = as_float_tensor(
                log_weights, "log_weights", dtype=loc.dtype, device=loc.device
            )
            if log_weights.dim() < 1 or log_weights.shape[-1] != K:
                raise ValueError(
                    f"log_weights must have shape (..., K={K}); got {tuple(log_weights.shape)}"
                )
            if validate and torch.isnan(log_weights).any():
                raise ValueError("log_weights contains NaN")
            log_weights = torch.log_softmax(log_weights, -1)
        if validate:
            check_finite(loc, "loc")
            check_scale_tril(scale_tril, "scale_tril")
        return log_weights

    @classmethod
    def _from_parts(
        cls, log_weights, loc, scale_tril, params, tril_root=None, validate_args: bool = False
    ) -> "_Mixture":
        """An instance from already validated, normalised parts (no parameter checks); with
        ``tril_root`` (..., K) the component factors are ``tril_root[..., None, None] * scale_tril``;
        ``validate_args`` only sets whether ``log_prob`` validates its values."""
        obj = cls.__new__(cls)
        _Mixture.__init__(
            obj,
            log_weights,
            loc,
            scale_tril,
            params,
            validate_args=bool(validate_args),
            tril_root=tril_root,
        )
        return obj

    @property
    def _tril(self) -> torch.Tensor:
        """The shared Cholesky factors (batch shape of their own, broadcastable), factored on
        first use when pending."""
        if isinstance(self._tril_value, _PendingCholesky):
            self._tril_value = self._tril_value.factor()
        return self._tril_value

    def _root_times(self, factor: torch.Tensor) -> torch.Tensor:
        """``factor`` (..., K) times the per-query scalar of the factored scales (if any)."""
        return factor if self._tril_root is None else self._tril_root * factor

    def _select_params(self, fn) -> dict[str, torch.Tensor]:
        return {k: fn(v) for k, v in self._params.items()}

    # ---------------------------------------------------------------- basic properties
    @property
    def weights(self) -> torch.Tensor:
        """Mixture weights (..., K)."""
        return self.log_weights.exp()

    @property
    def loc(self) -> torch.Tensor:
        """Component locations (..., K, d) (formed on first read for a conditional)."""
        if isinstance(self._loc_value, _PendingLoc):
            self._loc_value = self._loc_value.value().expand(
                *self.batch_shape, *self._loc_value.shape[-2:]
            )
        return self._loc_value

    @property
    def n_components(self) -> int:
        return self.log_weights.shape[-1]

    @property
    def scale_tril_factors(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The factored component scales: ``(shared (..., K, d, d), root (..., K) or None)``.

        ``scale_tril == root[..., None, None] * shared``. ``shared`` has its own batch shape,
        broadcastable to ``batch_shape`` (for a conditional: that of the unconditioned mixture,
        not the queries'); ``root`` is None when the scales are not factored (root 1).
        """
        return self._tril, self._tril_root

    @lazy_property
    def scale_tril(self) -> torch.Tensor:
        """Cholesky factors of the component scales (..., K, d, d), formed from
        ``scale_tril_factors`` on first access (a dense per-query tensor for a conditional)."""
        K, d = self.n_components, self.event_shape[0]
        if self._tril_root is None:
            return self._tril.expand(*self.batch_shape, K, d, d)
        return self._tril_root[..., None, None] * self._tril

    @lazy_property
    def _shared_scale(self) -> torch.Tensor:
        """``gram`` of the shared factors (batch shape of ``_tril``), computed once."""
        if isinstance(self._tril_value, _PendingCholesky):
            return self._tril_value.matrix
        return tril_gram(self._tril)

    @lazy_property
    def scale(self) -> torch.Tensor:
        """Component scale matrices (..., K, d, d) (covariances for the Gaussian mixture)."""
        shared = self._shared_scale
        if self._tril_root is None:
            return shared.expand(*self.batch_shape, *shared.shape[-3:])
        return self._tril_root.square()[..., None, None] * shared

    def expand(self, batch_shape, _instance=None):
        """The same mixture broadcast to ``batch_shape`` (subclass and validation kept)."""
        batch_shape = torch.Size(batch_shape)
        K, d = self.loc.shape[-2:]
        root = None if self._tril_root is None else self._tril_root.expand(*batch_shape, K)
        return self._from_parts(
            self.log_weights.expand(*batch_shape, K),
            self.loc.expand(*batch_shape, K, d),
            self._tril_value,
            self._select_params(lambda p: p.expand(*batch_shape, K)),
            root,
            validate_args=self._validate_args,
        )

    def to(self, *args, **kwargs):
        """A copy on another device and/or dtype, arguments as ``torch.Tensor.to``
        (e.g. ``mix.to("cuda", torch.float32)``); an unavailable CUDA device is a ValueError."""
        device, dtype = parse_to(*args, **kwargs)

        def move(t):
            return None if t is None else t.to(device=device, dtype=dtype)

        return self._from_parts(
            move(self.log_weights),
            move(self.loc),
            move(self._tril),
            self._select_params(move),
            move(self._tril_root),
            validate_args=self._validate_args,
        )

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(batch_shape={tuple(self.batch_shape)}, K={self.n_components}, "
            f"d={self.event_shape[0]})"
        )

    @property
    def mean(self) -> torch.Tensor:
        """Mixture mean (..., d); a conditional's without forming its per-query component locations."""
        if self.n_components == 1:  # the one component has all the weight
            pending = self._loc_value
            if isinstance(pending, _PendingLoc):  # base + rows @ matrix of the one component
                rows = pending.rows[..., 0, None, :]
                mean = pending.base[..., 0, :] + (rows @ pending.matrix[..., 0, :, :]).squeeze(-2)
                return mean.expand(*self.batch_shape, mean.shape[-1])
            return self.component_mean[..., 0, :]
        if isinstance(self._loc_value, _PendingLoc):
            return self._loc_value.weighted_sum(self.weights)
        return (self.weights.unsqueeze(-1) * self.component_mean).sum(-2)

    @property
    def mixture_covariance(self) -> torch.Tensor:
        """Covariance of the whole mixture (..., d, d): ``Σ π_k (Σ_k + μ_k μ_kᵀ) - μ μᵀ``.

        (``covariance_matrix`` holds the *component* covariances (..., K, d, d), matching the
        ``GaussianMixture`` constructor argument of that name.)
        """
        mu = self.mean
        centred = self.component_mean - mu.unsqueeze(-2)
        w = self.weights[..., None, None]
        terms = w * (self.covariance_matrix + centred.unsqueeze(-1) * centred.unsqueeze(-2))
        return torch.where(w > 0, terms, 0.0).sum(-3)  # a zero-weight component adds nothing

    @property
    def variance(self) -> torch.Tensor:
        """Marginal variances of the mixture (..., d)."""
        return self.mixture_covariance.diagonal(dim1=-2, dim2=-1)

    @property
    def component_mean(self) -> torch.Tensor:
        return self.loc

    # ---------------------------------------------------------------- densities and samples
    def component_log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """Per-component log density, value (..., d) -> (..., K): ``−inf`` at infinite values,
        finite at every finite one (t components); NaN values are a ValueError when validating."""
        value, infinite = split_infinite(check_value(self, value, self.loc))
        d = self.event_shape[0]
        w = whiten(self._tril, value.unsqueeze(-2), self.loc)
        maha, log_maha, half_logdet_scale = w.maha, w.log_maha, half_logdet(self._tril)
        if self._tril_root is not None:
            maha = maha / self._tril_root.square()
            log_maha = log_maha - 2.0 * torch.log(self._tril_root)
            half_logdet_scale = half_logdet_scale + d * torch.log(self._tril_root)
        out = self._component_log_prob(maha, half_logdet_scale, d, log_maha)
        return out if infinite is None else torch.where(infinite.unsqueeze(-1), -math.inf, out)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """Mixture log density, value (..., d) -> (...) (broadcast against ``batch_shape``);
        ``−inf`` at infinite values, ValueError for NaN values when validating."""
        return torch.logsumexp(self.log_weights + self.component_log_prob(value), -1)

    def sample(
        self, sample_shape=torch.Size(), generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Draws of shape ``(*sample_shape, *batch_shape, d)``, reproducible with ``generator``."""
        sample_shape = check_sample_shape(sample_shape)
        n = math.prod(sample_shape)
        if n == 0:
            return self.loc.new_empty((*sample_shape, *self.batch_shape, self.event_shape[0]))
        with torch.no_grad():
            comp = categorical(self.log_weights, n, generator)  # (n, ...)
            K, d = self.loc.shape[-2:]
            z = standard_normal((n, *self.batch_shape, K, d), self.loc, generator)
            noise = self._component_noise((n, *self.batch_shape, K), generator)
            z = z * self._root_times(noise).unsqueeze(-1)
            draws = self.loc + (self._tril @ z.unsqueeze(-1)).squeeze(-1)  # (n, ..., K, d)
            index = comp[..., None, None].expand(n, *self.batch_shape, 1, d)
            out = draws.gather(-2, index).squeeze(-2)
        return out.reshape(*sample_shape, *self.batch_shape, d)

    # ---------------------------------------------------------------- closed-form transformations
    def marginal(self, idx) -> "_Mixture":
        """Mixture over the dimensions ``idx`` (any order; duplicates rejected)."""
        d = self.event_shape[0]
        i = as_index(idx, d, "idx").to(self.loc.device)
        k = i.numel()
        if isinstance(self._tril_value, _PendingCholesky):
            pending = self._tril_value
            tril = _PendingCholesky(
                lambda: sub_matrix(pending.matrix, i, i),
                "marginal scale",
                torch.Size((*pending.shape[:-2], k, k)),
            )
        elif torch.equal(i.cpu(), torch.arange(k)):
            tril = self._tril[..., :k, :k]
        else:
            tril = safe_cholesky(sub_matrix(self._shared_scale, i, i), "marginal scale")
        return self._from_parts(
            self.log_weights,
            self.loc.index_select(-1, i),
            tril,
            self._params,
            self._tril_root,
            validate_args=self._validate_args,
        )

    def _linear_map(self, A, batched: bool) -> torch.Tensor:
        """``A`` as a finite tensor of this mixture's dtype and device with ``d`` columns:
        ``(..., k, d)`` if ``batched``, else ``(k, d)``."""
        d = self.event_shape[0]
        A = as_float_tensor(A, "A", dtype=self.loc.dtype, device=self.loc.device, min_dim=2)
        if A.shape[-1] != d or (not batched and A.dim() != 2):
            raise ValueError(
                f"A must have shape ({'..., ' if batched else ''}k, d={d}); got {tuple(A.shape)}"
            )
        return check_finite(A, "A")

    def _offset(self, b, k: int, batched: bool) -> torch.Tensor:
        """``b`` as a finite tensor of this mixture's dtype and device: ``(..., k)`` if ``batched``,
        else ``(k,)``."""
        b = as_float_tensor(
            b, "b", dtype=self.loc.dtype, device=self.loc.device, min_dim=1 if batched else 0
        )
        if batched and b.shape[-1] != k:
            raise ValueError(
                f"b must have trailing dimension {k} (rows of A); got {tuple(b.shape)}"
            )
        if not batched and b.shape != (k,):
            raise ValueError(f"b must have shape (k={k},); got {tuple(b.shape)}")
        return check_finite(b, "b")

    def affine(
        self, A: torch.Tensor, b: torch.Tensor | None = None, noise: float = 0.0
    ) -> "_Mixture":
        """Distribution of ``A x + b + ε`` with ``ε ~ N(0, noise · I)`` folded into each scale.

        Parameters
        ----------
        A: (k, d) or (..., k, d)
            Linear map, e.g. a ProMP via-point map stacked with an identity block.
        b: (k,) or (..., k), optional
        noise:
            Variance of isotropic via-point noise added to ``A S Aᵀ`` (default 0); required > 0 when
            ``A`` does not have full row rank.
        """
        A = self._linear_map(A, batched=True)
        noise = _check_noise(noise)
        A_ = A.unsqueeze(-3)  # (..., 1, k, d)
        loc = (A_ @ self.loc.unsqueeze(-1)).squeeze(-1)
        if b is not None:
            loc = loc + self._offset(b, A.shape[-2], batched=True).unsqueeze(-2)
        if isinstance(self._tril_value, _PendingCholesky):  # A S Aᵀ without factoring S
            scale = A_ @ self._tril_value.matrix @ A_.mT
            scale = 0.5 * (scale + scale.mT)
        else:
            scale = gram(A_ @ self._tril)
        root = self._tril_root
        if noise > 0:
            if root is not None:  # root² A S Aᵀ + noise I is not a scalar times one matrix
                scale, root = root.square()[..., None, None] * scale, None
            scale = scale + noise * torch.eye(A.shape[-2], dtype=scale.dtype, device=scale.device)
        tril = safe_cholesky(scale, "A S Aᵀ (the mapped scale; give A full row rank or noise > 0)")
        return self._from_parts(
            self.log_weights, loc, tril, self._params, root, validate_args=self._validate_args
        )

    def condition(
        self, idx, x: torch.Tensor, part: Part = "full", eps: float = DELTA_FLOOR
    ) -> "_Mixture":
        """Conditional mixture of the remaining dimensions given ``x`` on the dimensions ``idx``.

        Eqs 8–12 (corrected, docs/concepts.md#conditioning-a-t-mixture): per component,
        ``m^{o|i} = m^o + S^{oi} S^{ii⁻¹}(x - m^i)``, ``C = S^{oo} - S^{oi} S^{ii⁻¹} S^{io}``,
        weights ``∝ π_k p_k(x | m^i_k, S^{ii}_k)``; the family decides the conditional scale and df.

        Parameters
        ----------
        idx:
            Conditioned (input) dimensions, any subset in any order.
        x: (..., len(idx))
            A batch of input values; broadcast against ``batch_shape``.
        part:
            ``"full"`` (default), ``"aleatoric"`` or ``"epistemic"`` (Student-t mixtures only).
        eps:
            Floor on δ for the epistemic part (see ``DELTA_FLOOR``).

        Returns
        -------
        A mixture of the same family over the output dimensions (increasing index order) with
        batch_shape ``broadcast(x.shape[:-1], batch_shape)``. Its scales stay factored (see
        ``scale_tril_factors``): one Schur-complement factor per component, shared by the queries,
        and one scalar per query and component; the dense ``scale_tril`` is formed only if read.
        """
        d = self.event_shape[0]
        i = as_index(idx, d, "idx").to(self.loc.device)
        o = complement_index(i.cpu(), d).to(self.loc.device)
        if o.numel() == 0:
            raise ValueError(f"idx must leave at least one output dimension; it covers all {d}")
        x = as_float_tensor(x, "x", dtype=self.loc.dtype, device=self.loc.device, min_dim=1)
        if x.shape[-1] != i.numel():
            raise ValueError(
                f"x must have trailing dimension len(idx)={i.numel()}; got shape {tuple(x.shape)}"
            )
        check_finite(x, "x")
        _check_part_eps(part, eps)
        # on the shared factors: with S = c·B (c the squared root of factored scales), the gain
        # S_oi S_ii⁻¹ = B_oi B_ii⁻¹ does not depend on c, δ is δ_B / c and the Schur complement c·C_B
        scale = self._shared_scale
        tril_i = safe_cholesky(sub_matrix(scale, i, i), "input block of the scale")
        gain_t = torch.linalg.solve_triangular(
            tril_i, sub_matrix(scale, i, o), upper=False
        )  # L_i⁻¹ S_io
        return self._conditioned(
            x,
            tril_i,
            gain_t,
            self.loc.index_select(-1, i),
            self.loc.index_select(-1, o),
            _pending_schur(lambda: sub_matrix(scale, o, o), gain_t),
            self._tril_root,
            part,
            eps,
        )

    def condition_affine(
        self,
        A: torch.Tensor,
        y: torch.Tensor,
        b: torch.Tensor | None = None,
        noise: float | torch.Tensor = 0.0,
        part: Part = "full",
        eps: float = DELTA_FLOOR,
        *,
        validate_args: bool = True,
    ) -> "_Mixture":
        """Conditional mixture of ``x`` given an affine observation ``y = A x + b + ε``, ``ε ~ N(0, Σ_y)``.

        The Kalman form of a via point (docs/concepts.md#conditioning-a-t-mixture): per component,
        ``m' = m + S Aᵀ G⁻¹ (y − A m − b)`` and ``C = S − S Aᵀ G⁻¹ A S`` with ``G = A S Aᵀ + Σ_y``,
        weights ``∝ π_k p_k(y | A m_k + b, G_k)``; for t components the scale is ``(ν + δ)/(ν + k) C``
        and the df ``ν + k``. The result equals ``affine([I; A], [0; b])`` with the noise on the
        ``y`` rows only, then ``condition`` on those rows, without forming the ``(d + k)``-dimensional
        joint: its cost is O(K·k·d²), and the conditional scale ``C`` is formed only if read (its
        Cholesky factor only if a factor is needed). The noise shares each t component's mixing
        variable, as in :meth:`affine`. Where a row is exact (variance 0) ``C`` is singular: the
        conditional lies on the affine subspace where that row holds, so its moments and ``scale``
        exist but ``log_prob``, ``sample`` and ``mode`` (which need a factor) raise a ValueError
        (:class:`~torchpromp.TrajectoryDistribution` samples such a conditional in free coordinates).

        ``mix.condition_affine(A, y, b, noise)`` is ``mix.observation(A, b, noise).condition(y)``:
        to condition on many values of one observation, prepare it once with :meth:`observation`.

        Parameters
        ----------
        A: (k, d)
            Observation rows, e.g. a ProMP basis at one phase (:meth:`torchpromp.RBFBasis.phase_map`).
        y: (..., k)
            A batch of observed values; broadcast against ``batch_shape``.
        b: (k,), optional
            Offset of the observation.
        noise: float or (k,)
            Observation variance ``Σ_y`` (``noise · I``, or one variance per row; default 0, exact:
            then ``A`` needs full row rank).
        part, eps:
            As in :meth:`condition`.
        validate_args:
            False skips the checks of the arguments' values (finite ``A``, ``y``, ``b``, variances
            ``>= 0``) for a caller that has made them: ``A`` and ``y`` must then be tensors of the
            mixture's dtype and device, ``noise`` a float or a tensor with an entry ``> 0``.
            Shapes and the factorisation of ``G`` are checked either way.

        Returns
        -------
        A mixture of the same family over ``x`` (event ``(d,)``) with batch_shape
        ``broadcast(y.shape[:-1], batch_shape)``.
        """
        if validate_args:
            _check_part_eps(part, eps)
        observation = self.observation(A, b, noise, validate_args=validate_args)
        return observation.condition(y, part, eps, validate_args=validate_args)

    def observation(
        self,
        A: torch.Tensor,
        b: torch.Tensor | None = None,
        noise: float | torch.Tensor = 0.0,
        *,
        validate_args: bool = True,
    ) -> "AffineObservation":
        """This mixture prepared for conditioning on ``y = A x + b + ε`` at any values ``y``.

        The part of :meth:`condition_affine` that does not depend on ``y``, computed once: the
        observed locations ``A m_k + b``, the Cholesky factor ``L_G`` of ``G = A S Aᵀ + Σ_y`` and
        ``L_G⁻¹ A S`` per component. ``observation(A, b, noise).condition(y)`` equals
        ``condition_affine(A, y, b, noise)``, number for number.

        Parameters
        ----------
        A, b, noise, validate_args:
            As in :meth:`condition_affine`.

        Returns
        -------
        AffineObservation
            Its :meth:`~AffineObservation.condition` gives the conditional at values ``y``.

        Raises
        ------
        ValueError
            ``A`` not of shape ``(k, d)``, non-finite ``A`` / ``b``, negative variances (when
            validating), or a ``G`` that is not positive definite (dependent exact rows).
        """
        if validate_args:
            A = self._linear_map(A, batched=False)
            noise = _check_noise(noise, A.shape[0], self.loc)
        k = A.shape[0]
        if A.dim() != 2 or A.shape[-1] != self.event_shape[0]:
            raise ValueError(
                f"A must have shape (k, d={self.event_shape[0]}); got {tuple(A.shape)}"
            )
        loc_i = self.loc @ A.mT  # (..., K, k)
        if b is not None:
            loc_i = loc_i + self._offset(b, k, batched=False)
        a_scale, g, prior, root = self._observation_scale(A, noise)
        tril_i = safe_cholesky(
            g,
            "A S Aᵀ + noise (the observation rows are linearly dependent, e.g. two "
            "exact via points at the same phase and dimension: give A full row "
            "rank or noise > 0)",
        )
        gain_t = torch.linalg.solve_triangular(tril_i, a_scale, upper=False)  # L_G⁻¹ A S
        return AffineObservation(self, loc_i, tril_i, gain_t, _pending_schur(prior, gain_t), root)

    def _observation_scale(self, A: torch.Tensor, noise: float | torch.Tensor):
        """``(A S, G = A S Aᵀ + Σ_y, S as a callable, root)`` for an observation ``A (k, d)`` with
        variances ``noise`` (a float, 0 exact, or a tensor (k,) with at least one entry > 0).

        ``S`` and ``root`` are the factored scales' shared matrix and per-query scalar; where both
        a root and noise are present (``root² A B Aᵀ + noise I`` is not a scalar times one matrix)
        the root is folded into the factor and the returned root is None.
        """
        root = self._tril_root
        noisy = isinstance(noise, torch.Tensor) or noise > 0
        if root is None or not noisy:
            shared = self._shared_scale  # formed once per mixture (never factored if pending)
            a_scale = A @ shared  # (..., K, k, d)
            prior = lambda: shared  # noqa: E731
        else:
            tril, root = root[..., None, None] * self._tril, None
            a_scale = (A @ tril) @ tril.mT
            prior = lambda: tril_gram(tril)  # noqa: E731
        g = a_scale @ A.mT  # the Cholesky factorisation reads its lower triangle only
        if noisy:
            g.diagonal(dim1=-2, dim2=-1).add_(noise)  # g is this call's own tensor
        return a_scale, g, prior, root

    def _conditioned(
        self, x, tril_i, gain_t, loc_i, loc_o, schur, tril_root, part, eps
    ) -> "_Mixture":
        """The conditional given the factor ``L_i`` of the inputs' scale and ``L_i⁻¹ S_io``.

        Parameters
        ----------
        x: (..., d_i)
        tril_i: (..., K, d_i, d_i)
        gain_t: (..., K, d_i, d_o)
        loc_i, loc_o: (..., K, d_i), (..., K, d_o)
            Component locations of the inputs and the outputs.
        schur:
            The Schur complement ``S_oo − S_oi S_ii⁻¹ S_io`` (a :func:`_pending_schur`, formed only
            if the conditional scale is read; shared by every conditional of one observation).
        tril_root: (..., K) or None
            Per-query scalar of factored scales (``S = root² · B``; the blocks above are ``B``'s).
        """
        d_in = x.shape[-1]
        # overflow-safe: for inputs so far out that δ overflows, white is 2^-k L_i⁻¹(x − m^i)
        w = whiten(tril_i, x.unsqueeze(-2), loc_i)  # (..., K, di)
        if w.exponent is None:
            loc = _PendingLoc(loc_o, w.white, gain_t)
        else:
            shift = torch.ldexp(
                (w.white.unsqueeze(-2) @ gain_t).squeeze(-2), w.exponent.unsqueeze(-1)
            )
            loc = loc_o + shift
        delta, log_delta = w.maha, w.log_maha
        if tril_root is not None:
            delta = delta / tril_root.square()
            log_delta = log_delta - 2.0 * torch.log(tril_root)
        if self.n_components == 1:  # the one component keeps all the weight: log 1 = 0, exactly
            log_w = self.log_weights.expand(delta.shape)
        else:
            half_logdet_i = half_logdet(tril_i)
            if tril_root is not None:
                half_logdet_i = half_logdet_i + d_in * torch.log(tril_root)
            log_w = torch.log_softmax(
                self.log_weights + self._component_log_prob(delta, half_logdet_i, d_in, log_delta),
                -1,
            )
        if w.exponent is not None and self.n_components > 1 and bool(torch.isnan(log_w).any()):
            # every component density underflowed (a Gaussian at an input beyond float range): the
            # nearest components take all the weight, the limit of the exact weights
            nearest = log_delta == log_delta.amin(-1, keepdim=True)
            limit = torch.where(nearest, self.log_weights - half_logdet_i, -math.inf)
            log_w = torch.where(torch.isnan(log_w), torch.log_softmax(limit, -1), log_w)
        root, params = self._conditional_scale(delta, log_delta, d_in, part, eps)
        root = root if tril_root is None else tril_root * root
        return self._from_parts(log_w, loc, schur, params, root, validate_args=self._validate_args)

    # ---------------------------------------------------------------- family hooks
    def _component_log_prob(self, maha, half_logdet_scale, d, log_maha=None):  # pragma: no cover
        raise NotImplementedError

    def _component_noise(self, shape, generator):  # pragma: no cover - abstract
        raise NotImplementedError

    def _conditional_scale(self, delta, log_delta, d_in, part, eps):  # pragma: no cover - abstract
        """``(sqrt of the scale factor (..., K), conditional params)``; ``log_delta`` may be None
        (then formed from ``delta`` where needed)."""
        raise NotImplementedError

    @property
    def covariance_matrix(self) -> torch.Tensor:  # pragma: no cover - abstract
        """Component covariances (..., K, d, d)."""
        raise NotImplementedError


class AffineObservation:
    """A mixture prepared for conditioning on ``y = A x + b + ε`` (:meth:`StudentTMixture.observation`).

    Holds what :meth:`StudentTMixture.condition_affine` computes before it reads ``y``: the
    observed locations ``A m_k + b`` (..., K, k), the Cholesky factors ``L_G`` of
    ``G = A S Aᵀ + Σ_y`` (..., K, k, k) and ``L_G⁻¹ A S`` (..., K, k, d), and the conditional
    scale's Schur complement ``S − S Aᵀ G⁻¹ A S``, formed on first read and shared by every
    conditional it gives. :meth:`condition` does the per-value rest.
    """

    def __init__(self, mixture, loc_i, tril_i, gain_t, schur, root) -> None:
        self.mixture = mixture
        self.loc_i, self.tril_i, self.gain_t = loc_i, tril_i, gain_t
        self._schur, self._root = schur, root

    @property
    def k(self) -> int:
        """Number of observed values."""
        return self.loc_i.shape[-1]

    def condition(
        self, y: torch.Tensor, part: Part = "full", eps: float = DELTA_FLOOR, *, validate_args=True
    ) -> "_Mixture":
        """The conditional mixture given the observed values ``y (..., k)``, as
        :meth:`StudentTMixture.condition_affine` gives it (``part``, ``eps`` as there).

        ``validate_args=False`` skips the checks of ``part``, ``eps`` and of the values of ``y``
        (then a finite tensor of the mixture's dtype and device); its shape is checked either way.
        """
        mix = self.mixture
        if validate_args:
            _check_part_eps(part, eps)
            y = as_float_tensor(y, "y", dtype=mix.loc.dtype, device=mix.loc.device, min_dim=1)
        if y.dim() == 0 or y.shape[-1] != self.k:
            raise ValueError(
                f"y must have trailing dimension k={self.k} (rows of A); got shape {tuple(y.shape)}"
            )
        if validate_args:
            check_finite(y, "y")
        return mix._conditioned(
            y, self.tril_i, self.gain_t, self.loc_i, mix.loc, self._schur, self._root, part, eps
        )


class StudentTMixture(_Mixture):
    r"""Mixture of multivariate Student-t distributions (the BGMM posterior predictive, eq 6).

    Parameters
    ----------
    weights: (..., K)
        Mixture weights (non-negative, summing to one). Alternatively pass ``log_weights``.
    df: (..., K)
        Degrees of freedom ``ν_k > 0``.
    loc: (..., K, d)
    scale_tril: (..., K, d, d)
        Cholesky factors of the component *scale* matrices ``S_k`` (``Cov_k = ν_k/(ν_k-2) S_k``).
    log_weights: (..., K), optional
        Unnormalised log weights (normalised with ``log_softmax``).
    validate_args:
        Check values (probability vector, finite, positive-definite factors); default True.

    Examples
    --------
    >>> import torch, torchpromp as tp
    >>> K, d = 2, 3
    >>> mix = tp.StudentTMixture(torch.tensor([0.3, 0.7]), torch.tensor([5.0, 8.0]),
    ...                          torch.zeros(K, d), torch.eye(d).expand(K, d, d))
    >>> cond = mix.condition([0], torch.randn(10, 1), part="epistemic")  # batch (10,), d_out = 2
    >>> cond.batch_shape, cond.event_shape
    (torch.Size([10]), torch.Size([2]))
    """

    arg_constraints = {
        **_Mixture.arg_constraints,
        "df": constraints.independent(constraints.positive, 1),
    }

    def __init__(
        self,
        weights: torch.Tensor | None,
        df: torch.Tensor,
        loc: torch.Tensor,
        scale_tril: torch.Tensor,
        *,
        log_weights: torch.Tensor | None = None,
        validate_args: bool | None = None,
    ) -> None:
        validate = resolve_validate(validate_args)
        loc = as_float_tensor(loc, "loc")
        scale_tril = as_float_tensor(scale_tril, "scale_tril", dtype=loc.dtype, device=loc.device)
        log_weights = self._check_parts(weights, log_weights, loc, scale_tril, validate)
        df = as_float_tensor(df, "df", dtype=loc.dtype, device=loc.device)
        if df.dim() < 1 or df.shape[-1] != loc.shape[-2]:
            raise ValueError(f"df must have shape (..., K={loc.shape[-2]}); got {tuple(df.shape)}")
        if validate:
            check_df(df, "df")
        super().__init__(log_weights, loc, scale_tril, {"df": df}, validate)

    def _component_log_prob(self, maha, half_logdet_scale, d, log_maha=None):
        return student_t_log_density(self.df, maha, half_logdet_scale, d, log_maha)

    def _component_noise(self, shape, generator):
        return student_t_mixing(self.df.expand(shape), generator)

    def _conditional_scale(self, delta, log_delta, d_in, part, eps):
        nu = self.df
        denom = nu + d_in
        if part == "full":
            factor = (nu + delta) / denom
        elif part == "aleatoric":
            factor = (nu / denom).expand_as(delta)
        else:
            factor = delta.clamp_min(eps) / denom
        root = factor.sqrt()
        # a finite sum proves every factor finite (one reduction), else look entry by entry
        if not (math.isfinite(float(factor.detach().sum())) or bool(torch.isfinite(factor).all())):
            finite = torch.isfinite(factor)  # δ overflowed: the same factor from log δ
            if log_delta is None:
                log_delta = delta.clamp_min(torch.finfo(delta.dtype).tiny).log()
            if part == "full":
                log_factor = torch.logaddexp(torch.log(nu).expand_as(log_delta), log_delta)
            else:
                log_factor = log_delta.clamp_min(math.log(eps))
            log_factor = torch.where(finite, 0.0, log_factor - torch.log(denom))
            root = torch.where(finite, root, exp_or_inf(0.5 * log_factor))
        return root, {"df": denom.expand_as(delta)}

    @property
    def covariance_matrix(self) -> torch.Tensor:
        """Component covariances ``ν_k/(ν_k-2) S_k`` (..., K, d, d); every entry ``inf`` where
        ``ν_k ≤ 2`` (the covariance does not exist)."""
        return t_covariance(self.df, self.scale)

    @property
    def component_distribution(self):
        from .student_t import MultivariateStudentT

        comp = MultivariateStudentT(self.df, self.loc, self.scale_tril, validate_args=False)
        comp._validate_args = self._validate_args
        return comp

    @property
    def mode(self) -> torch.Tensor:
        """A mode (most probable point) of the mixture, ``(*batch_shape, d)``: :meth:`find_mode`
        with its default settings (a property, as ``torch.distributions.Distribution.mode``)."""
        return self.find_mode()

    def find_mode(self, n_iter: int = 20, tol: float = 1e-10) -> torch.Tensor:
        r"""A mode (most probable point) of the mixture, batched: ``(*batch_shape, d)``.

        Starts at the component mean with the highest mixture density and iterates the
        minorise–maximise (generalised mean-shift) step
        ``x ← (Σ_k w_k P_k)⁻¹ Σ_k w_k P_k m_k`` with
        ``w_k = r_k(x) (ν_k + d)/(ν_k + δ_k(x))``, ``P_k = S_k⁻¹`` and ``r_k`` the
        responsibilities — each step does not decrease the mixture log density, and a fixed point is a stationary point of it. Costs one ``d³`` inverse per
        component and query, then ``K d²`` per step; stops after ``n_iter`` steps or when a step
        moves no coordinate by more than ``tol · (1 + max |x|)``.
        """
        loc, tril, df = self.loc, self.scale_tril, self.df  # (..., K, d), (..., K, d, d), (..., K)
        d = loc.shape[-1]
        batch = self.batch_shape
        loc, tril, df = (
            loc.expand(*batch, *loc.shape[-2:]),
            tril.expand(*batch, *tril.shape[-3:]),
            df.expand(*batch, df.shape[-1]),
        )
        at_means = self.log_prob(loc.movedim(-2, 0)).movedim(0, -1)  # (..., K): at each mean
        best = at_means.argmax(-1)
        x = loc.gather(-2, best[..., None, None].expand(*batch, 1, d)).squeeze(-2)
        prec = torch.cholesky_inverse(tril)
        prec_loc = (prec @ loc.unsqueeze(-1)).squeeze(-1)
        half_logdet_scale = half_logdet(tril)
        for _ in range(n_iter):
            delta = mahalanobis(tril, x.unsqueeze(-2) - loc)  # (..., K), shared below
            log_comp = student_t_log_density(df, delta, half_logdet_scale, d)
            resp = torch.softmax(self.log_weights + log_comp, -1)
            w = resp * (df + d) / (df + delta)
            hessian = (w[..., None, None] * prec).sum(-3)
            chol = safe_cholesky(hessian, "mode-finding curvature")
            x_new = torch.cholesky_solve(
                (w[..., None] * prec_loc).sum(-2).unsqueeze(-1), chol
            ).squeeze(-1)
            step = (x_new - x).abs().max()
            x = x_new
            if float(step) <= tol * (1.0 + float(x.abs().max())):
                break
        return x

    def moment_match(self) -> "GaussianMixture":
        """Gaussian mixture with each component's mean and covariance (eq 16).

        Raises
        ------
        ValueError
            If any ``ν_k ≤ 2`` (the component has no finite covariance).
        """
        bad = self.df <= 2
        if bad.any():
            raise ValueError(
                f"moment matching needs df > 2 for every component; got min df "
                f"{float(self.df.min()):.4g} (component(s) {sorted(set(bad.nonzero()[:, -1].tolist()))})"
            )
        factor = torch.sqrt(self.df / (self.df - 2))
        return GaussianMixture._from_parts(
            self.log_weights,
            self.loc,
            self._tril_value,
            {},
            self._root_times(factor),
            validate_args=self._validate_args,
        )


class GaussianMixture(_Mixture):
    r"""Mixture of multivariate normal distributions.

    Parameters
    ----------
    weights: (..., K)
        Mixture weights; or pass ``log_weights``.
    loc: (..., K, d)
    covariance_matrix: (..., K, d, d), optional
        Component covariances; or pass their Cholesky factors as ``scale_tril``.
    """

    def __init__(
        self,
        weights: torch.Tensor | None,
        loc: torch.Tensor,
        covariance_matrix: torch.Tensor | None = None,
        *,
        scale_tril: torch.Tensor | None = None,
        log_weights: torch.Tensor | None = None,
        validate_args: bool | None = None,
    ) -> None:
        validate = resolve_validate(validate_args)
        loc = as_float_tensor(loc, "loc")
        if (covariance_matrix is None) == (scale_tril is None):
            raise ValueError("give exactly one of covariance_matrix or scale_tril")
        if scale_tril is None:
            cov = as_float_tensor(
                covariance_matrix, "covariance_matrix", dtype=loc.dtype, device=loc.device
            )
            if cov.dim() < 3 or cov.shape[-2] != cov.shape[-1]:
                raise ValueError(
                    f"covariance_matrix must have shape (..., K, d, d); got {tuple(cov.shape)}"
                )
            check_finite(cov, "covariance_matrix")
            if not torch.allclose(cov, cov.transpose(-1, -2), rtol=1e-10, atol=1e-12):
                raise ValueError("covariance_matrix must be symmetric")
            scale_tril = safe_cholesky(cov, "covariance_matrix")
        scale_tril = as_float_tensor(scale_tril, "scale_tril", dtype=loc.dtype, device=loc.device)
        log_weights = self._check_parts(weights, log_weights, loc, scale_tril, validate)
        super().__init__(log_weights, loc, scale_tril, {}, validate)

    @property
    def covariance_matrix(self) -> torch.Tensor:
        """Component covariances (..., K, d, d)."""
        return self.scale

    def _component_log_prob(self, maha, half_logdet_scale, d, log_maha=None):
        return -0.5 * (d * math.log(2 * math.pi) + maha) - half_logdet_scale

    def _component_noise(self, shape, generator):
        return torch.ones(shape, dtype=self.loc.dtype, device=self.loc.device)

    def _conditional_scale(self, delta, log_delta, d_in, part, eps):
        if part != "full":
            raise ValueError(
                f'a Gaussian mixture has no aleatoric/epistemic split; part must be "full", got {part!r}'
            )
        return torch.ones_like(delta), {}

    @property
    def component_distribution(self):
        comp = torch.distributions.MultivariateNormal(
            self.loc, scale_tril=self.scale_tril, validate_args=False
        )
        comp._validate_args = self._validate_args
        return comp
