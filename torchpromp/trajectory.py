"""Distributions over trajectories: a Student-t mixture over the ``D·M`` ProMP weights ``w``.

A fitted :class:`~torchpromp.BayesianProMP` has a t-mixture over all its weights. Conditioning it
*exactly* on via points (``StudentTMixture.condition_affine`` with variance 0) confines the
weights to the affine subspace ``A_e w = y_e`` of the exact rows: the conditional's component
scales are singular. Its means and covariances need no factor of them; for samples, modes and
weight mixtures :class:`TrajectoryDistribution` changes, on first use, to the free coordinates
``z = Bᵀ w`` (``B`` an orthonormal basis of the null space of ``A_e``, from the QR factorisation
of ``A_eᵀ``), where the mixture has full rank, and maps back by ``w = offset + B z``.
Positions, velocities and accelerations at any phase follow from the basis derivatives
(:meth:`~torchpromp.RBFBasis.phase_map`).

Moments of a t-mixture (moment matching)
----------------------------------------
For a component with df ``ν``, location ``m`` and scale ``S``, the mean of ``Ψ w`` is ``Ψ m``
(defined for ``ν > 1``) and its covariance ``ν/(ν-2) Ψ S Ψᵀ`` (finite only for ``ν > 2``); the
mixture's are ``Σ π_k μ_k`` and ``Σ π_k (Σ_k + μ_k μ_kᵀ) - μ μᵀ``. Where a component has
``ν ≤ 2`` the covariance is infinite: :class:`TrajectoryMoments` then holds ``inf`` covariance
entries and ``finite = False`` — never NaN.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import torch

from ._validation import check_int
from .basis import Derivative, RBFBasis
from .distributions import StudentTMixture
from .distributions.student_t import student_t_log_density
from .layout import Layout

__all__ = ["TrajectoryDistribution", "TrajectoryMoments"]


@dataclass(frozen=True)
class TrajectoryMoments:
    """Mean and covariance of position, velocity or acceleration at a set of phases.

    Attributes
    ----------
    mean: (..., n, D)
        Mean at each of the ``n`` phases for the ``D`` selected state dimensions.
    covariance: (..., n, D, D)
        Covariance between the dimensions at each phase; ``inf`` everywhere in a batch entry
        whose ``finite`` is False.
    finite: (...)
        False where a component with non-negligible weight has ``df ≤ 2`` (infinite covariance).
    finite_mean: (...)
        False where such a component has ``df ≤ 1``: the mean does not exist and ``mean`` holds
        the weighted component locations instead.
    infinite_components: (..., K)
        Which components have an infinite covariance (``df ≤ 2``) and weight above the threshold.
    derivative:
        0 (position), 1 (velocity) or 2 (acceleration).
    duration:
        Seconds per phase unit of the derivatives (``None``: per unit phase).
    """

    mean: torch.Tensor
    covariance: torch.Tensor
    finite: torch.Tensor
    finite_mean: torch.Tensor
    infinite_components: torch.Tensor
    derivative: int
    duration: float | None

    @property
    def units(self) -> str:
        """What ``mean`` is measured in: ``"data units"`` for positions; for derivatives per
        second (``duration`` known) or per unit phase (the whole movement is one unit)."""
        if self.derivative == 0:
            return "data units"
        power = "" if self.derivative == 1 else "²"
        per = "second" if self.duration is not None else "unit phase"
        return f"data units per {per}{power}"

    @property
    def std(self) -> torch.Tensor:
        """Standard deviations ``(..., n, D)`` (``inf`` where the covariance is infinite)."""
        return self.covariance.diagonal(dim1=-2, dim2=-1).clamp_min(0.0).sqrt()


class TrajectoryDistribution:
    r"""Distribution over ProMP weights: a Student-t mixture, possibly held to exact via points.

    Parameters
    ----------
    mixture:
        Student-t mixture over the weights ``w (D·M,)``, ``batch_shape (...)``; where ``constraint``
        is given its scales may be singular (a conditional on exact via points).
    basis:
        The basis mapping weights to trajectories.
    blocks:
        A :class:`~torchpromp.layout.Layout` or what it accepts (ordered ``name -> number of state
        dimensions``); ``D`` is its ``n_dims``.
    constraint: (k, D·M), optional
        Rows ``A_e`` of linearly independent exact constraints: ``A_e w`` is the same for every
        ``w`` of every component (the exact via points the mixture was conditioned on), so the
        mixture has full rank on the null space of ``A_e``.

    Examples
    --------
    >>> import torch, torchpromp as tp
    >>> basis = tp.RBFBasis(n_basis=6, n_steps=40)
    >>> t = torch.linspace(0, 1, 40, dtype=torch.float64)
    >>> demos = torch.stack([torch.stack([a * t, a * t ** 2], -1) for a in (0.5, 1.0, 1.5, 2.0)])
    >>> model = tp.BayesianProMP(basis, blocks={"arm": 2}, n_components=1).fit(demos)
    >>> dist = model.trajectory_distribution()
    >>> dist.moments(torch.linspace(0, 1, 5), derivative=1).mean.shape
    torch.Size([5, 2])
    """

    def __init__(
        self,
        mixture: StudentTMixture,
        basis: RBFBasis,
        blocks: Layout | Mapping[str, int],
        constraint: torch.Tensor | None = None,
    ) -> None:
        if not isinstance(mixture, StudentTMixture):
            raise TypeError(f"mixture must be a StudentTMixture; got {type(mixture).__name__}")
        if not isinstance(basis, RBFBasis):
            raise TypeError(f"basis must be an RBFBasis; got {type(basis).__name__}")
        self.mixture = mixture
        self.basis = basis
        self.layout = Layout(blocks)
        n_w = self.n_dims * basis.n_basis
        if mixture.event_shape[0] != n_w:
            raise ValueError(
                f"the mixture must be over all {n_w} weights; got event size {mixture.event_shape[0]}"
            )
        if constraint is not None and (
            constraint.dim() != 2
            or constraint.shape[-1] != n_w
            or not 0 < constraint.shape[0] < n_w
        ):
            raise ValueError(
                f"constraint must have shape (k, {n_w}) with 0 < k < {n_w}; got {tuple(constraint.shape)}"
            )
        self.constraint = constraint

    def __repr__(self) -> str:
        k = 0 if self.constraint is None else self.constraint.shape[0]
        return (
            f"TrajectoryDistribution(blocks={self.blocks}, batch_shape={tuple(self.batch_shape)}, "
            f"free_dims={self.mixture.event_shape[0] - k}, K={self.mixture.n_components})"
        )

    # ------------------------------------------------------------------ layout
    @property
    def blocks(self) -> dict[str, int]:
        """The blocks ``name -> width`` in state order (a copy of :attr:`layout`)."""
        return dict(self.layout)

    @property
    def n_dims(self) -> int:
        """State dimensions ``D`` of a trajectory."""
        return self.layout.n_dims

    @property
    def batch_shape(self) -> torch.Size:
        return self.mixture.batch_shape

    def _dims(self, block: str | None) -> range:
        """The state dimensions of ``block`` (``None``: all ``D``)."""
        if block is None:
            return range(self.n_dims)
        block = self.layout.check(block, "block")
        start = self.layout.offset(block)
        return range(start, start + self.layout[block])

    def _weight_index(self, block: str | None) -> torch.Tensor:
        if block is None:
            index = torch.arange(self.n_dims * self.basis.n_basis)
        else:
            index = self.layout.weight_index(self.layout.check(block, "block"), self.basis.n_basis)
        return index.to(self.mixture.loc.device)

    @cached_property
    def _null_basis(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B (D·M, D·M - k), P (D·M, k))``: orthonormal bases of the null space of the
        constraint and of its row space (the complete QR factorisation of ``A_eᵀ``)."""
        k = self.constraint.shape[0]
        Q, _ = torch.linalg.qr(self.constraint.mT, mode="complete")
        return Q[:, k:], Q[:, :k]

    @cached_property
    def _free(self) -> tuple[StudentTMixture, torch.Tensor | None, torch.Tensor | None]:
        """``(mixture over z, B, offset (..., D·M))`` with ``w = offset + B z`` and a full-rank
        mixture over ``z`` (``B``, ``offset`` None: ``z = w``), formed on first use."""
        if self.constraint is None:
            return self.mixture, None, None
        B, P = self._null_basis
        # every component's locations share their row-space part P Pᵀ w = A_e⁺ y_e
        offset = (self.mixture.mean @ P) @ P.mT
        return self.mixture.affine(B.mT), B, offset

    def _to_weights(self, z: torch.Tensor) -> torch.Tensor:
        _, B, offset = self._free
        return z if B is None else offset + z @ B.mT

    # ------------------------------------------------------------------ weights
    @property
    def mean_weights(self) -> torch.Tensor:
        """Mean of the weights ``(..., D·M)`` (the weighted component locations)."""
        return self.mixture.mean

    def mode_weights(self, n_iter: int = 20) -> torch.Tensor:
        """Most probable weights ``(..., D·M)``: the mode over the free coordinates ``z`` mapped
        back to the weights (the map is injective, so the mode of the density on the affine
        subspace of the exact via points is the image of the mode)."""
        return self._to_weights(self._free[0].find_mode(n_iter=n_iter))

    def sample_weights(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """Weight draws ``(n, ..., D·M)``, reproducible with ``generator``."""
        n = check_int(n, "n", 1)
        return self._to_weights(self._free[0].sample((n,), generator=generator))

    def sample_trajectories(
        self,
        n: int,
        phase: Any,
        derivative: Derivative = 0,
        duration: float | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Trajectory draws ``(n, ..., len(phase), D)`` (positions or derivatives)."""
        return self.basis.trajectory_at(
            self.sample_weights(n, generator), phase, derivative, duration
        )

    def log_prob_trajectory(
        self,
        values: torch.Tensor,
        phase: Any,
        noise: float = 0.0,
        derivative: Derivative = 0,
        duration: float | None = None,
    ) -> torch.Tensor:
        r"""Log density of observed trajectories ``values (..., n, D)`` at the phases ``(n,)``.

        With ``Ψ = basis.phase_map(phase, all dims)`` ``(n·D, D·M)`` and ``y`` the values
        flattened step-major ``(..., n·D)``: the mixture over the weights pushed through ``Ψ``
        plus ``noise·I`` in every component's scale,
        ``Σ_k π_k t(y | Ψ w̄_k, Ψ B S_k Bᵀ Ψᵀ + noise·I, ν_k)`` (``w̄_k = offset + B m_k``, ``w = offset + B z``
        the free coordinates of exact via points; without them ``B = I``).
        ``Ψ B S Bᵀ Ψᵀ`` must be full rank where ``noise = 0``. With ``noise > 0`` the
        ``n·D``-dimensional scale is never formed: with ``U = Ψ B L_k`` (``L_k L_kᵀ = S_k``, ``q``
        columns), ``log|C| = (n·D - q) log noise + log|noise·I + UᵀU|`` and
        ``rᵀ C⁻¹ r = (rᵀr - rᵀU (noise·I + UᵀU)⁻¹ Uᵀr) / noise`` (Woodbury), so the cost is
        linear in ``n``.
        """
        if not (isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0):
            raise ValueError(f"noise must be a finite variance >= 0; got {noise!r}")
        rows = self.basis.phase_map(phase, range(self.n_dims), self.n_dims, derivative, duration)
        if values.shape[-2:] != (rows.shape[0] // self.n_dims, self.n_dims):
            raise ValueError(
                f"values must have shape (..., n = {rows.shape[0] // self.n_dims}, D = "
                f"{self.n_dims}) (one row per phase); got {tuple(values.shape)}"
            )
        # in the free coordinates z (w = offset + B z): full rank also under exact via points
        mix, B, offset = self._free
        G, off = (rows, None) if B is None else (rows @ B, offset @ rows.mT)
        y = values.flatten(-2)
        if noise == 0:
            return mix.affine(G, off, noise=noise).log_prob(y)
        loc = mix.loc @ G.mT  # (..., K, p)
        if off is not None:
            loc = loc + off.unsqueeze(-2)
        r = y.unsqueeze(-2) - loc
        U = G @ mix.scale_tril  # (..., K, p, q)
        p, q = U.shape[-2], U.shape[-1]
        eye = torch.eye(q, dtype=U.dtype, device=U.device)
        inner = torch.linalg.cholesky(noise * eye + U.mT @ U)
        proj = torch.linalg.solve_triangular(inner, (U.mT @ r.unsqueeze(-1)), upper=False)
        maha = ((r.square().sum(-1) - proj.squeeze(-1).square().sum(-1)) / noise).clamp_min(0.0)
        half_logdet = 0.5 * (p - q) * math.log(noise) + inner.diagonal(dim1=-2, dim2=-1).log().sum(
            -1
        )
        log_comp = student_t_log_density(mix.df, maha, half_logdet, p)
        return torch.logsumexp(mix.log_weights + log_comp, -1)

    def weights_mixture(self, block: str | None = None, jitter: float = 0.0) -> StudentTMixture:
        """The t-mixture over the weights of ``block`` (``None``: all), batch ``(...)``.

        Where exact via points constrain these weights (the null-space basis of the constraint,
        restricted to them, has a singular value below ``1e-8``: constrained directions have
        singular value 0) no full-rank mixture exists and a ``ValueError`` says so;
        ``jitter > 0`` adds ``jitter · I`` to each component scale instead.
        """
        if not (jitter >= 0 and math.isfinite(jitter)):
            raise ValueError(f"jitter must be a finite variance >= 0; got {jitter!r}")
        idx = self._weight_index(block)
        if jitter > 0:
            loc = self.mixture.loc
            eye = torch.eye(self.mixture.event_shape[0], dtype=loc.dtype, device=loc.device)
            return self.mixture.affine(eye[idx], noise=jitter)
        if self.constraint is not None:
            B = self._null_basis[0][idx]
            if idx.numel() > B.shape[-1] or float(torch.linalg.svdvals(B).min()) < 1e-8:
                raise ValueError(
                    f"the weights of block {block!r} are exactly constrained by the via points "
                    f"(their scale is singular); use moments()/sample_weights() of this "
                    f"distribution, give the via points a variance, or pass jitter > 0"
                )
        return self.mixture.marginal(idx)

    # ------------------------------------------------------------------ trajectories
    def mean_trajectory(
        self,
        phase: Any,
        derivative: Derivative = 0,
        duration: float | None = None,
        block: str | None = None,
    ) -> torch.Tensor:
        """Mean position / velocity / acceleration ``(..., n, D_block)`` at the phases: the basis
        at ``phase (n,)`` applied to :attr:`mean_weights` (as :meth:`moments`' mean, without the
        covariance)."""
        mean = self.mean_weights
        if block is not None:
            mean = mean[..., self._weight_index(block)]
        return self.basis.trajectory_at(mean, phase, derivative, duration)

    def moments(
        self,
        phase: Any,
        derivative: Derivative = 0,
        duration: float | None = None,
        block: str | None = None,
        min_weight: float = 0.0,
    ) -> TrajectoryMoments:
        """Mean and per-phase covariance of position, velocity or acceleration.

        Parameters
        ----------
        phase: (n,)
            Phases in ``[0, 1]``.
        derivative:
            0 (position ``q``), 1 (velocity ``q̇``) or 2 (acceleration ``q̈``).
        duration:
            Seconds of the movement: derivatives per second (``None``: per unit phase).
        block:
            Restrict to the state dimensions of one block (``None``: all ``D``).
        min_weight:
            Components with mixture weight at or below this are left out of the moments (and the
            rest renormalised); the default 0 keeps every component, so one with ``df ≤ 2``
            makes the covariance infinite.

        Returns
        -------
        TrajectoryMoments
            ``mean (..., n, D_block)``, ``covariance (..., n, D_block, D_block)`` and the flags.
        """
        if not (0.0 <= min_weight < 1.0):
            raise ValueError(f"min_weight must lie in [0, 1); got {min_weight!r}")
        dims = self._dims(block)
        phi = self.basis.evaluate(phase, derivative, duration)  # (n, M)
        M, Db = phi.shape[-1], len(dims)
        # the weights are dimension-major: the rows of Ψ at phase i are φ_i in each block of
        # ``dims``, so only the block's weights enter: (Ψ_i m)_a = φ_iᵀ m_a, (Ψ_i S Ψ_iᵀ)_ab = φ_iᵀ S_ab φ_i
        lo, hi = dims.start * M, dims.stop * M
        mix = self.mixture
        loc_b = mix.loc[..., lo:hi]
        loc = (loc_b.reshape(*loc_b.shape[:-1], Db, M) @ phi.mT).mT  # (..., K, n, Db)
        weights = mix.weights
        keep = weights > min_weight
        weights = torch.where(keep, weights, torch.zeros_like(weights))
        weights = weights / weights.sum(-1, keepdim=True)
        df = mix.df
        infinite = keep & (df <= 2)
        no_mean = keep & (df <= 1)
        mean = (weights[..., None, None] * loc).sum(-3)  # (..., n, Db)
        # from the scale itself (singular for exact via points: no factor needed)
        scale = mix.scale[..., lo:hi, lo:hi]  # (..., K, Db·M, Db·M)
        blocks = scale.reshape(*scale.shape[:-2], Db, M, Db, M) @ phi.mT  # (..., K, Db, M, Db, n)
        quad = (blocks * phi.mT.unsqueeze(-2)).sum(-3).movedim(-1, -3)  # (..., K, n, Db, Db)
        factor = torch.where(df > 2, df / (df - 2).clamp_min(1e-300), torch.zeros_like(df))
        comp_cov = factor[..., None, None, None] * quad
        centred = loc - mean.unsqueeze(-3)
        second = comp_cov + centred.unsqueeze(-1) * centred.unsqueeze(-2)
        cov = (weights[..., None, None, None] * second).sum(-4)  # (..., n, Db, Db)
        finite = ~infinite.any(-1)
        cov = torch.where(finite[..., None, None, None], cov, torch.full_like(cov, float("inf")))
        return TrajectoryMoments(
            mean=mean,
            covariance=cov,
            finite=finite,
            finite_mean=~no_mean.any(-1),
            infinite_components=infinite,
            derivative=int(derivative),
            duration=duration,
        )

    def block_index(self, block: str) -> torch.Tensor:
        """Weight indices of ``block`` (dimension-major, :meth:`Layout.weight_index`)."""
        return self.layout.weight_index(self.layout.check(block, "block"), self.basis.n_basis)
