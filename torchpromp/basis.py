"""Normalised radial-basis-function ProMP basis (paper eq 1–2, footnote 4;
docs/concepts.md#promp-basis).

A trajectory ``tau`` of ``T`` steps and ``D`` dimensions is ``tau[:, j] = Phi1d @ w_j`` for each
dimension ``j``; the weight vector stacks the per-dimension weights **dimension-major**,
``w = [w_0 (M), w_1 (M), …, w_{D-1} (M)]``, i.e. ``Phi = I_D ⊗ Phi1d``.

Example
-------
>>> import torch, torchpromp as tp
>>> basis = tp.RBFBasis(n_basis=30, n_steps=639)
>>> traj = torch.sin(torch.linspace(0, 3, 639, dtype=torch.float64))[:, None].repeat(1, 2)
>>> w = basis.fit(traj)             # (60,)
>>> basis.trajectory(w).shape
torch.Size([639, 2])
"""

from __future__ import annotations

import copy
import math
from typing import Literal, Sequence

import torch

from ._validation import (DEFAULT_DTYPE, as_float_tensor, as_index, check_device, check_finite, check_float_dtype,
                          check_int)

__all__ = ["RBFBasis"]


class RBFBasis:
    r"""Normalised Gaussian RBF basis on the integer time grid ``t = 0 … n_steps - 1``.

    ``phi_m(t) = exp(-(t - c_m)^2 / (2 h))`` and ``Phi_m(t) = phi_m(t) / sum_n phi_n(t)``, with
    width ``h = ((T - 1) / M)^2`` by default.

    Parameters
    ----------
    n_basis:
        Number of basis functions ``M`` per dimension (the paper uses 30).
    n_steps:
        Number of time steps ``T`` (the paper uses 639).
    centers:
        ``"margin"`` (default, docs/concepts.md#promp-basis): centres evenly spaced in
        ``[-2 sqrt(h), T - 1 + 2 sqrt(h)]``,
        a well-conditioned basis of full rank. ``"paper"``: the paper's literal
        ``[-2h, T + 2h]``, which is **degenerate** (rank 12 of 30 for T = 639) and kept only for
        fidelity studies. A 1-D tensor of ``n_basis`` explicit centres is also accepted.
    width:
        The RBF variance ``h``; defaults to ``((T - 1) / M)^2``.
    ridge:
        Relative ridge ``λ`` of the least-squares fit, scaled by ``trace(PhiᵀPhi) / M``; 0 allowed.
    dtype, device:
        Where the basis matrix lives (float64 by default).
    """

    def __init__(
        self,
        n_basis: int = 30,
        n_steps: int = 639,
        centers: Literal["margin", "paper"] | torch.Tensor = "margin",
        width: float | None = None,
        ridge: float = 1e-10,
        dtype: torch.dtype = DEFAULT_DTYPE,
        device: torch.device | str | None = None,
    ) -> None:
        n_basis, n_steps = check_int(n_basis, "n_basis", 1), check_int(n_steps, "n_steps", 2)
        device = check_device(device)
        if ridge < 0 or not math.isfinite(ridge):
            raise ValueError(f"ridge must be a finite number >= 0; got {ridge!r}")
        self.n_basis = n_basis
        self.n_steps = n_steps
        self.ridge = float(ridge)
        self.width = float(((n_steps - 1) / n_basis) ** 2 if width is None else width)
        if not (self.width > 0 and math.isfinite(self.width)):
            raise ValueError(f"width must be a finite number > 0; got {width!r}")
        h = self.width
        if isinstance(centers, str):
            if centers == "margin":
                lo, hi = -2.0 * math.sqrt(h), n_steps - 1 + 2.0 * math.sqrt(h)
            elif centers == "paper":
                lo, hi = -2.0 * h, n_steps + 2.0 * h
            else:
                raise ValueError(f'centers must be "margin", "paper" or a tensor; got {centers!r}')
            c = torch.linspace(lo, hi, n_basis, dtype=dtype, device=device)
            self.centers_kind = centers
        else:
            c = as_float_tensor(centers, "centers", dtype=dtype, device=device)
            if c.shape != (n_basis,):
                raise ValueError(f"centers must have shape ({n_basis},); got {tuple(c.shape)}")
            check_finite(c, "centers")
            self.centers_kind = "custom"
        self.centers = c
        t = torch.arange(n_steps, dtype=dtype, device=device)
        log_phi = -((t[:, None] - c[None, :]) ** 2) / (2.0 * h)
        # normalise in log space: far-away centres underflow exp() otherwise
        self.matrix = torch.softmax(log_phi, dim=-1)  # (T, M)
        gram = self.matrix.T @ self.matrix
        lam = self.ridge * torch.diagonal(gram).sum() / n_basis
        self._gram_chol = torch.linalg.cholesky(gram + lam * torch.eye(n_basis, dtype=dtype, device=device))

    # ------------------------------------------------------------------ helpers
    def __repr__(self) -> str:
        return (f"RBFBasis(n_basis={self.n_basis}, n_steps={self.n_steps}, centers={self.centers_kind!r}, "
                f"width={self.width:.6g}, ridge={self.ridge:g})")

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> RBFBasis:
        """A copy on ``device`` and / or in ``dtype`` (the same tensors moved, not recomputed)."""
        device, dtype = check_device(device), check_float_dtype(dtype)
        new = copy.copy(self)
        for name in ("centers", "matrix", "_gram_chol"):
            setattr(new, name, getattr(self, name).to(device=device, dtype=dtype))
        return new

    @property
    def dtype(self) -> torch.dtype:
        return self.matrix.dtype

    @property
    def device(self) -> torch.device:
        return self.matrix.device

    def rank(self, tol: float | None = None) -> int:
        """Numerical rank of the normalised basis matrix (30 for the default, 12 for ``"paper"``)."""
        return int(torch.linalg.matrix_rank(self.matrix, rtol=tol))

    def n_weights(self, n_dims: int) -> int:
        return n_dims * self.n_basis

    # ------------------------------------------------------------------ maps
    def fit(self, trajectories: torch.Tensor) -> torch.Tensor:
        """Least-squares weights of trajectories (eq 2 with a ridge).

        Parameters
        ----------
        trajectories: (..., T, D)
            Any batch of trajectories; not modified.

        Returns
        -------
        torch.Tensor: (..., D * M)
            Dimension-major weights, differentiable with respect to ``trajectories``.
        """
        traj = as_float_tensor(trajectories, "trajectories", dtype=self.dtype, device=self.device, min_dim=2)
        if traj.shape[-2] != self.n_steps:
            raise ValueError(
                f"trajectories must have {self.n_steps} time steps on axis -2 (shape (..., T, D)); "
                f"got shape {tuple(traj.shape)}"
            )
        check_finite(traj, "trajectories")
        rhs = self.matrix.T @ traj  # (..., M, D)
        w = torch.cholesky_solve(rhs, self._gram_chol.expand(*rhs.shape[:-2], -1, -1))  # (..., M, D)
        return w.transpose(-1, -2).reshape(*traj.shape[:-2], -1)

    def trajectory(self, weights: torch.Tensor) -> torch.Tensor:
        """Trajectories from dimension-major weights ``(..., D * M) -> (..., T, D)``."""
        w = as_float_tensor(weights, "weights", dtype=self.dtype, device=self.device, min_dim=1)
        if w.shape[-1] % self.n_basis:
            raise ValueError(f"weights must have a last dimension that is a multiple of n_basis={self.n_basis}; "
                             f"got shape {tuple(w.shape)}")
        check_finite(w, "weights")
        w = w.reshape(*w.shape[:-1], -1, self.n_basis)  # (..., D, M)
        return (w @ self.matrix.T).transpose(-1, -2)

    def via_point_map(self, times: Sequence[int] | torch.Tensor | int, dims: Sequence[int] | torch.Tensor | int,
                      n_dims: int) -> torch.Tensor:
        """Linear map ``A`` from weights to trajectory values at chosen times and dimensions.

        Parameters
        ----------
        times:
            Time indices in ``0 … T-1`` (negative wrap: ``-1`` is the last step).
        dims:
            State dimensions in ``0 … n_dims-1``.
        n_dims:
            Number of state dimensions ``D`` of the weight vector.

        Returns
        -------
        torch.Tensor: (len(times) * len(dims), n_dims * M)
            Rows ordered time-major: row ``i * len(dims) + j`` gives dimension ``dims[j]`` at
            ``times[i]``, so ``A @ w == basis.trajectory(w)[times][:, dims].flatten()``.
        """
        n_dims = check_int(n_dims, "n_dims", 1)
        t_idx = as_index(times, self.n_steps, "times")
        d_idx = as_index(dims, n_dims, "dims")
        rows = self.matrix[t_idx.to(self.device)]  # (n_t, M)
        A = torch.zeros(t_idx.numel(), d_idx.numel(), n_dims, self.n_basis, dtype=self.dtype, device=self.device)
        A[:, torch.arange(d_idx.numel()), d_idx.to(self.device), :] = rows[:, None, :]
        return A.reshape(t_idx.numel() * d_idx.numel(), n_dims * self.n_basis)

