r"""Conditioning a ProMP on via points in one call: any blocks, exact or with a variance, batched.

A via point fixes (a derivative of) some state dimensions at one phase: with ``A`` the rows of the
basis map there (:meth:`~torchpromp.RBFBasis.phase_map`), it observes ``y = A w + ε``. For each
Student-t component (df ``ν``, location ``m``, scale ``S``) the conditional is again a t with

``m' = m + S Aᵀ G⁻¹ (y - A m)``, ``S' = (ν + δ)/(ν + k) (S - S Aᵀ G⁻¹ A S)``,
``ν' = ν + k``, ``G = A S Aᵀ + Σ_y``, ``δ = (y - A m)ᵀ G⁻¹ (y - A m)``, and the weights
``∝ π_k t(y | A m_k, G_k, ν_k)`` (the paper's eqs 8–12 with ``[I; A]``). A via-point variance
``Σ_y`` enters the scale, i.e. the noise shares the component's t mixing variable, as in
``StudentTMixture.affine(noise=…)``.

This is ``StudentTMixture.condition_affine`` (the Kalman form: ``[I; A]`` then ``condition``,
without forming the joint), split into ``observation(A, noise)`` (everything that does not read
``y``: ``A m``, the factor of ``G``, ``S Aᵀ``; prepared once per set of via-point places by
:meth:`~torchpromp.BayesianProMP.condition_on_via_points`) and its ``condition(y)``. With ``Σ_y = 0`` (exact, the default) ``S'`` is singular: the weights
lie on the affine subspace ``A w = y``. Means and covariances need no factor of ``S'``;
:class:`~torchpromp.trajectory.TrajectoryDistribution` changes to the free coordinates of that
subspace only for samples, modes and weight mixtures.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ._shapes import broadcast_shapes
from ._validation import as_float_tensor, check_finite

__all__ = ["ViaPoint"]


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

    def resolve_dims(self, size: int) -> tuple[int, ...]:
        """The block-relative dims of this via point for a block of ``size`` state dimensions:
        unique integers in ``0 … size-1`` (negative indices wrap), checked in Python."""
        if self.dims is None:
            return tuple(range(size))
        dims = (
            self.dims.tolist() if isinstance(self.dims, (torch.Tensor, np.ndarray)) else self.dims
        )
        dims = [dims] if not isinstance(dims, (list, tuple, range)) else dims
        valid = all(
            isinstance(j, (int, np.integer))
            and not isinstance(j, (bool, np.bool_))
            and -size <= j < size
            for j in dims
        )
        wrapped = tuple(int(j) % size for j in dims) if valid else ()
        if not wrapped or len(set(wrapped)) != len(wrapped):
            raise ValueError(
                f"ViaPoint.dims must be unique integers in -{size} … {size - 1} (the "
                f"block's dimensions, negative ones wrap); got {self.dims!r}"
            )
        return wrapped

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


def check_via_points(via_points: Sequence[ViaPoint] | ViaPoint) -> list[ViaPoint] | tuple:
    """``via_points`` as a non-empty list (or tuple) of :class:`ViaPoint` (one is a list of one)."""
    if isinstance(via_points, ViaPoint):
        return [via_points]
    if not isinstance(via_points, (list, tuple)) or not via_points:
        raise ValueError("via_points must be a non-empty list of ViaPoint")
    for j, vp in enumerate(via_points):
        if not isinstance(vp, ViaPoint):
            raise TypeError(f"via_points[{j}] must be a ViaPoint; got {type(vp).__name__}")
    return via_points


def stack_values(
    via_points: Sequence[ViaPoint], sizes: Sequence[int], dtype: torch.dtype, device: torch.device
) -> torch.Tensor:
    """The via points' values ``(..., k)`` (``k = Σ sizes``, their batches broadcast), checked:
    ``via_points[j].value`` must have trailing size ``sizes[j]`` and finite entries."""
    values = []
    for j, (vp, k_j) in enumerate(zip(via_points, sizes)):
        value = as_float_tensor(vp.value, f"via_points[{j}].value", dtype=dtype, device=device)
        value = value.reshape(1) if value.dim() == 0 else value
        if value.shape[-1] != k_j:
            raise ValueError(
                f"via_points[{j}].value must have trailing size {k_j} (one per dim); got shape "
                f"{tuple(value.shape)}"
            )
        values.append(value)
    if len(values) == 1:
        y = values[0]
    else:
        try:
            batch = broadcast_shapes(*(v.shape[:-1] for v in values))
        except RuntimeError:
            shapes = ", ".join(
                f"via_points[{j}] {tuple(v.shape[:-1])}" for j, v in enumerate(values)
            )
            raise ValueError(
                f"the via points' value batches must have the same (or broadcastable) leading "
                f"shape: one value set per query; got {shapes}"
            ) from None
        y = torch.cat([v.expand(*batch, v.shape[-1]) for v in values], -1)
    if y.numel() and not math.isfinite(float(y.detach().sum())):  # one check for all of them
        for j, value in enumerate(values):
            check_finite(value, f"via_points[{j}].value")
    return y


def stack_variances(
    via_points: Sequence[ViaPoint], sizes: Sequence[int], dtype: torch.dtype, device: torch.device
) -> torch.Tensor | None:
    """The via points' variances ``(k,)`` (0 where a via point gives none: exact), checked; ``None``
    where no via point gives one (all exact)."""
    if all(vp.variance is None for vp in via_points):
        return None
    variances = []
    for j, (vp, k_j) in enumerate(zip(via_points, sizes)):
        if vp.variance is None:
            variances.append(torch.zeros(k_j, dtype=dtype, device=device))
            continue
        var = as_float_tensor(vp.variance, f"via_points[{j}].variance", dtype=dtype, device=device)
        if var.shape not in ((), (1,), (k_j,)):
            raise ValueError(
                f"via_points[{j}].variance must be a number or {k_j} numbers (one per dim); "
                f"got shape {tuple(var.shape)}"
            )
        var = var.expand(k_j)
        if not bool((torch.isfinite(var) & (var >= 0)).all()):
            raise ValueError(
                f"via_points[{j}].variance must be finite and >= 0 (None or 0 = exact); "
                f"got {vp.variance!r}"
            )
        variances.append(var)
    return variances[0] if len(variances) == 1 else torch.cat(variances)
