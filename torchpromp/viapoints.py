r"""Conditioning a ProMP on via points in one call: any blocks, exact or with a variance, batched.

A via point fixes (a derivative of) some state dimensions at one phase: with ``A`` the rows of the
basis map there (:meth:`~torchpromp.RBFBasis.phase_map`), it observes ``y = A w + ε``. For each
Student-t component (df ``ν``, location ``m``, scale ``S``) the conditional is again a t with

``m' = m + S Aᵀ G⁻¹ (y - A m)``, ``S' = (ν + δ)/(ν + k) (S - S Aᵀ G⁻¹ A S)``,
``ν' = ν + k``, ``G = A S Aᵀ + Σ_y``, ``δ = (y - A m)ᵀ G⁻¹ (y - A m)``, and the weights
``∝ π_k t(y | A m_k, G_k, ν_k)`` (the paper's eqs 8–12 with ``[I; A]``). A via-point variance
``Σ_y`` enters the scale, i.e. the noise shares the component's t mixing variable, as in
``StudentTMixture.affine(noise=…)``.

With ``Σ_y = 0`` (exact, the default) ``S'`` is singular: the weights lie on the affine subspace
``A w = y``. The computation therefore never forms ``[I; A]``: an orthogonal change of coordinates
``z = Qᵀ u`` (``Q`` from the QR factorisation of ``Aᵀ``, augmented by the noise coordinates when
some via points have a variance) turns "``A w = y``" into "the first ``k`` coordinates of ``z`` are
``R⁻ᵀ y``", conditions the full-rank mixture over ``z`` with ``StudentTMixture.condition`` and keeps
the free coordinates with the map back to the weights
(:class:`~torchpromp.trajectory.TrajectoryDistribution`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch

from ._shapes import broadcast_shapes
from ._validation import as_float_tensor, check_finite
from .distributions import StudentTMixture

__all__ = ["ViaPoint", "condition_linear"]


@dataclass(frozen=True)
class ViaPoint:
    """A desired value of some state dimensions of one block at one instant.

    Give exactly one of ``phase`` (in ``[0, 1]``), ``time`` or ``step`` (an index of the basis's
    step grid, ``-1`` the last). A ``time`` is seconds from the start of the movement being
    conditioned, in its own clock: ``phase = time / duration`` with that movement's duration
    (:meth:`~torchpromp.BayesianProMP.condition_on_via_points`'s ``duration=``, by default the
    mean of the demos' durations), so a demo's own end is ``time = its duration`` with
    ``duration = its duration`` — or simply ``phase=1``.

    Parameters
    ----------
    block:
        Block name (any block, including the one being predicted).
    value: (..., len(dims))
        Desired values; a leading batch of value sets is conditioned on in one call.
    phase, time, step:
        When.
    dims:
        Block-relative state dimensions (``None``: the whole block).
    variance:
        ``None`` / 0 for an exact via point, else a variance ``> 0`` (a number, or one per dim).
    derivative:
        0 position (default), 1 velocity, 2 acceleration (per second when a duration is known).

    Raises
    ------
    TypeError
        ``phase`` / ``time`` / ``step`` that is not a number (e.g. ``step="3"``), a ``bool``.
    ValueError
        A ``step`` that is not a whole number (``1.5``; ``3.0`` is step 3).
    """

    block: str
    value: Any
    phase: float | None = None
    time: float | None = None
    step: int | None = None
    dims: Sequence[int] | int | None = None
    variance: Any = None
    derivative: int = 0

    def __post_init__(self) -> None:
        for name in ("phase", "time", "step"):
            value = getattr(self, name)
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, numbers.Real)
            ):
                raise TypeError(
                    f"ViaPoint.{name} must be a number or None; got {type(value).__name__} "
                    f"{value!r}"
                )
        if self.step is not None:
            if not float(self.step).is_integer():
                raise ValueError(
                    f"ViaPoint.step must be a whole step index of the basis's grid (-1 the last); "
                    f"got {self.step!r}; give phase= for a point between steps"
                )
            object.__setattr__(self, "step", int(self.step))

    def resolve_phase(self, n_steps: int, duration: float | None) -> float:
        """The phase in ``[0, 1]`` of this via point for a basis of ``n_steps`` steps."""
        given = [name for name in ("phase", "time", "step") if getattr(self, name) is not None]
        if len(given) != 1:
            raise ValueError(
                f"a ViaPoint needs exactly one of phase, time or step; got {given or 'none'}"
            )
        if self.phase is not None:
            phase = float(self.phase)
        elif self.time is not None:
            if duration is None:
                raise ValueError(
                    "a ViaPoint given by time (seconds) needs a duration: pass duration=… or fit "
                    "with time stamps in seconds"
                )
            phase = float(self.time) / float(duration)
            if math.isfinite(phase) and not 0.0 <= phase <= 1.0:
                raise ValueError(
                    f"ViaPoint time {float(self.time):g} s lies outside the movement [0, "
                    f"{float(duration):g} s]: a time is read in the conditioned movement's own "
                    f"clock, phase = time / duration; pass that movement's duration (e.g. "
                    f"condition_on_via_points(..., duration=<its duration>)) or give phase="
                )
        else:
            step = self.step
            if not -n_steps <= step < n_steps:
                raise ValueError(f"ViaPoint.step must be in -{n_steps} … {n_steps - 1}; got {step}")
            phase = (step % n_steps) / (n_steps - 1)
        if not (math.isfinite(phase) and 0.0 <= phase <= 1.0):
            raise ValueError(
                f"a ViaPoint must lie in phase [0, 1] (time in [0, duration]); got phase {phase!r}"
            )
        return phase


def condition_linear(
    mix: StudentTMixture,
    A: torch.Tensor,
    y: torch.Tensor,
    variance: torch.Tensor | None = None,
    rtol: float = 1e-10,
) -> tuple[StudentTMixture, torch.Tensor, torch.Tensor]:
    r"""Condition a t-mixture over ``w`` on ``A w + ε = y``, exactly where ``variance`` is 0.

    Parameters
    ----------
    mix:
        Mixture over ``w (d,)`` with ``batch_shape ()``.
    A: (k, d)
        Observation rows; together with the noisy rows' identity it must have full row rank.
    y: (..., k)
        Observed values, a batch of value sets.
    variance: (k,), optional
        Per-row variance (``0``: exact). ``None``: all exact.
    rtol:
        Rows whose QR pivot is below ``rtol`` times the largest are rejected as linearly dependent.

    Returns
    -------
    (z_mixture, B, offset)
        ``w = offset + B z`` with ``z ~ z_mixture`` (batch ``(...)``, event ``d + k_noisy - k``),
        ``B (d, d + k_noisy - k)`` with orthonormal columns, ``offset (..., d)``.
    """
    d = mix.event_shape[0]
    dtype, device = mix.loc.dtype, mix.loc.device
    if tuple(mix.batch_shape):
        raise ValueError(f"mix must have an empty batch_shape; got {tuple(mix.batch_shape)}")
    k = A.shape[0]
    var = torch.zeros(k, dtype=dtype, device=device) if variance is None else variance.to(dtype)
    if (var < 0).any() or not torch.isfinite(var).all():
        raise ValueError("via-point variances must be finite and >= 0 (0 = exact)")
    noisy = (var > 0).nonzero().flatten()
    kn = noisy.numel()
    # u = [w ; ε_noisy] has scale blockdiag(S, diag(var_noisy)); y = A_u u
    A_u = torch.cat([A, torch.zeros(k, kn, dtype=dtype, device=device)], -1)
    A_u[noisy, d + torch.arange(kn, device=device)] = 1.0
    if kn:
        K = mix.n_components
        tril = torch.zeros(K, d + kn, d + kn, dtype=dtype, device=device)
        tril[:, :d, :d] = mix.scale_tril
        tril[:, d:, d:] = torch.diag(var[noisy].sqrt())
        loc = torch.cat([mix.loc, torch.zeros(K, kn, dtype=dtype, device=device)], -1)
        mix_u = StudentTMixture(
            None, mix.df, loc, tril, log_weights=mix.log_weights, validate_args=False
        )
    else:
        mix_u = mix
    n_u = d + kn
    if k >= n_u:
        raise ValueError(
            f"{k} via-point values determine all {d} weights (no freedom is left); use fewer "
            f"via points or give them a variance"
        )
    Q, R = torch.linalg.qr(A_u.mT, mode="complete")  # A_uᵀ = Q [R; 0]
    R = R[:k]
    pivots = R.diagonal().abs()
    if float(pivots.min()) <= rtol * float(pivots.max()):
        raise ValueError(
            "the via points are linearly dependent (e.g. two exact ones at the same phase and "
            "dimension): drop the duplicates or give them a variance"
        )
    z1 = torch.linalg.solve_triangular(R.mT, y.unsqueeze(-1), upper=False).squeeze(-1)  # (..., k)
    mix_z = mix_u.affine(Q.mT)  # orthogonal: the scale stays positive definite
    cond = mix_z.condition(torch.arange(k), z1)
    B = Q[:d, k:]
    offset = z1 @ Q[:d, :k].mT
    return cond, B, offset


def stack_via_points(
    via_points: Sequence[ViaPoint], rows_of, dtype: torch.dtype, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``A (k, d)``, values ``(..., k)`` and variances ``(k,)`` of a list of via points.

    ``rows_of(via_point) -> (A_j (k_j, d), n_dims_j)`` supplies each via point's rows.
    """
    if isinstance(via_points, ViaPoint):
        via_points = [via_points]
    if not isinstance(via_points, (list, tuple)) or not via_points:
        raise ValueError("via_points must be a non-empty list of ViaPoint")
    rows, values, variances = [], [], []
    for j, vp in enumerate(via_points):
        if not isinstance(vp, ViaPoint):
            raise TypeError(f"via_points[{j}] must be a ViaPoint; got {type(vp).__name__}")
        A_j, k_j = rows_of(vp)
        value = as_float_tensor(vp.value, f"via_points[{j}].value", dtype=dtype, device=device)
        value = value.reshape(1) if value.dim() == 0 else value
        if value.shape[-1] != k_j:
            raise ValueError(
                f"via_points[{j}].value must have trailing size {k_j} (one per dim); got shape "
                f"{tuple(value.shape)}"
            )
        check_finite(value, f"via_points[{j}].value")
        if vp.variance is None:
            var = torch.zeros(k_j, dtype=dtype, device=device)
        else:
            var = as_float_tensor(
                vp.variance, f"via_points[{j}].variance", dtype=dtype, device=device
            )
            if var.shape not in ((), (1,), (k_j,)):
                raise ValueError(
                    f"via_points[{j}].variance must be a number or {k_j} numbers (one per dim); "
                    f"got shape {tuple(var.shape)}"
                )
            var = var.expand(k_j).clone()
        if not torch.isfinite(var).all() or (var < 0).any():
            raise ValueError(
                f"via_points[{j}].variance must be finite and >= 0 (None or 0 = exact); "
                f"got {vp.variance!r}"
            )
        rows.append(A_j)
        values.append(value)
        variances.append(var)
    try:
        batch = broadcast_shapes(*(v.shape[:-1] for v in values))
    except RuntimeError:
        shapes = ", ".join(f"via_points[{j}] {tuple(v.shape[:-1])}" for j, v in enumerate(values))
        raise ValueError(
            f"the via points' value batches must have the same (or broadcastable) leading "
            f"shape: one value set per query; got {shapes}"
        ) from None
    y = torch.cat([v.expand(*batch, v.shape[-1]) for v in values], -1)
    return torch.cat(rows, 0), y, torch.cat(variances)
