"""Search spaces of the acquisition problems: the goal box of Alg 1 and the PCA plane of Alg 2."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .._validation import as_float_tensor, check_finite
from ..task import Task, box_grid, goal_set

__all__ = ["box_grid", "default_ee_grid", "PCAPlane", "pca_plane"]


def default_ee_grid(task: Task) -> torch.Tensor:
    """The goals of the expectation of eq 20 when none are given: ``(G, q)``.

    A 10-per-axis grid over the goal box for ``q <= 2`` (the paper's 10 × 10), a fixed set of 100
    scrambled Sobol points (seed 0) for ``q > 2``, where a grid would grow as ``10**q``.
    """
    if task.goal_size <= 2:
        return task.grid(10)
    return goal_set(task.goal_bounds, 100, "sobol", seed=0)


def ee_grid(grid: torch.Tensor | None, task: Task) -> torch.Tensor:
    """The goals of the expectation of eq 20: ``grid (G, q)``, by default :func:`default_ee_grid`."""
    if grid is None:
        return default_ee_grid(task)
    grid = check_finite(as_float_tensor(grid, "goal_grid"), "goal_grid")
    q = task.goal_size
    if grid.dim() != 2 or grid.shape[0] == 0 or grid.shape[1] != q:
        raise ValueError(
            f"goal_grid must be (G, {q}) with G >= 1 goals; got shape {tuple(grid.shape)}"
        )
    return grid


@dataclass(frozen=True)
class PCAPlane:
    """Affine 2-D plane through the robot weights: ``w = mean + directions @ z``.

    Attributes
    ----------
    mean: (d,) mean of the robot weights.
    directions: (d, 2) orthonormal columns (first two principal directions).
    std: (2,) standard deviation of the projected weights (the second floored).
    n_std: half-width of the search box in units of ``std``.
    """

    mean: torch.Tensor
    directions: torch.Tensor
    std: torch.Tensor
    n_std: float

    @property
    def bounds(self) -> torch.Tensor:
        """Search box ``(2, 2)``: ``±n_std · std`` around the mean."""
        half = self.n_std * self.std
        return torch.stack([-half, half])

    def lift(self, z: torch.Tensor) -> torch.Tensor:
        """Plane coordinates ``z (..., 2)`` -> robot weights ``(..., d)``."""
        return self.mean + z @ self.directions.T

    def project(self, w: torch.Tensor) -> torch.Tensor:
        """Robot weights ``w (..., d)`` -> plane coordinates ``(..., 2)``."""
        return (w - self.mean) @ self.directions


def _fix_sign(v: torch.Tensor) -> torch.Tensor:
    """Make the largest-magnitude entry positive (SVD directions are defined up to sign)."""
    return v * torch.sign(v[v.abs().argmax()])


def pca_plane(weights: torch.Tensor, n_std: float = 3.0, min_std_ratio: float = 0.05) -> PCAPlane:
    """First two principal directions of ``weights (N, d)`` and the ``±n_std`` search box
    (docs/active_learning.md#alg-2-active-intrinsic-motivation).

    With two data points the second direction is degenerate (zero variance): it is replaced by a
    deterministic unit vector orthogonal to the first (Gram–Schmidt of the coordinate axis least
    aligned with it), and every std is floored at ``min_std_ratio`` times the first.
    """
    w = check_finite(as_float_tensor(weights, "weights", min_dim=2), "weights")
    if w.dim() != 2 or w.shape[0] < 2 or w.shape[1] < 2:
        raise ValueError(
            f"weights must be (N, d) with N >= 2 data points and d >= 2; got {tuple(w.shape)}"
        )
    if not (n_std > 0 and math.isfinite(n_std)):
        raise ValueError(f"n_std must be a finite number > 0; got {n_std!r}")
    if not 0 < min_std_ratio <= 1:
        raise ValueError(f"min_std_ratio must lie in (0, 1]; got {min_std_ratio!r}")
    mean = w.mean(0)
    centred = w - mean
    _, sing, vh = torch.linalg.svd(centred, full_matrices=False)
    std = sing / math.sqrt(w.shape[0] - 1)
    if std[0] <= 1e-12 * max(1.0, float(mean.abs().max())):
        raise ValueError(
            "weights has (numerically) zero spread: the PCA plane is undefined; "
            "give at least two distinct demonstrations"
        )
    u1 = _fix_sign(vh[0])
    if sing.numel() > 1 and std[1] > 1e-8 * std[0]:
        u2 = _fix_sign(vh[1] - (vh[1] @ u1) * u1)
        s2 = std[1]
    else:
        axis = torch.zeros_like(u1)
        axis[u1.abs().argmin()] = 1.0
        u2 = _fix_sign(axis - (axis @ u1) * u1)
        s2 = torch.zeros_like(std[0])
    u2 = u2 / u2.norm()
    stds = torch.stack([std[0], torch.maximum(s2, min_std_ratio * std[0])])
    return PCAPlane(mean=mean, directions=torch.stack([u1, u2], -1), std=stds, n_std=float(n_std))
