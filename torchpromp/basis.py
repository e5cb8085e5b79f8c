"""Normalised radial-basis-function ProMP basis (paper eq 1–2, footnote 4;
docs/concepts.md#promp-basis).

A trajectory ``tau`` of ``T`` steps and ``D`` dimensions is ``tau[:, j] = Phi1d @ w_j`` for each
dimension ``j``; the weight vector stacks the per-dimension weights **dimension-major**,
``w = [w_0 (M), w_1 (M), …, w_{D-1} (M)]``, i.e. ``Phi = I_D ⊗ Phi1d``.

Examples
--------
>>> import torch, torchpromp as tp
>>> basis = tp.RBFBasis(n_basis=30, n_steps=639)
>>> traj = torch.sin(torch.linspace(0, 3, 639, dtype=torch.float64))[:, None].repeat(1, 2)
>>> w = basis.fit(traj)             # (60,)
>>> basis.trajectory(w).shape
torch.Size([639, 2])

Phase and derivatives
---------------------
The step grid is the phase grid ``s = t / (T - 1)`` in ``[0, 1]``; :meth:`RBFBasis.evaluate`
gives the basis (and its first and second derivatives, w.r.t. phase or, for a duration, w.r.t.
time in seconds) at any phases, so demonstrations of any length and time stamps fit
(:meth:`RBFBasis.fit_demos`) and velocities / accelerations follow from the weights
(:meth:`RBFBasis.trajectory_at`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
import torch

from ._validation import (
    DEFAULT_DTYPE,
    as_float_tensor,
    as_index,
    check_device,
    check_finite,
    check_float_dtype,
    check_int,
    check_real,
)

__all__ = ["RBFBasis", "normalised_phases"]

Derivative = Literal[0, 1, 2]


def normalised_phases(times: Any, name: str = "times") -> torch.Tensor:
    """Phases ``(t - t_0) / (t_end - t_0)`` in ``[0, 1]`` of strictly increasing stamps ``(T,)``.

    Raises ``ValueError`` (naming ``name``) for fewer than 2 stamps or non-finite or
    non-increasing ones.
    """
    t = as_float_tensor(times, name, dtype=DEFAULT_DTYPE)
    if t.dim() != 1 or t.numel() < 2:
        raise ValueError(
            f"{name} must be a 1-D array of at least 2 time stamps; got shape {tuple(t.shape)}"
        )
    check_finite(t, name)
    steps = t[1:] - t[:-1]
    if (steps <= 0).any():
        first = int((steps <= 0).nonzero()[0])
        raise ValueError(
            f"{name} must be strictly increasing; entry {first + 1} ({float(t[first + 1]):.6g}) "
            f"does not exceed entry {first} ({float(t[first]):.6g})"
        )
    phase = (t - t[0]) / (t[-1] - t[0])
    phase[-1] = 1.0  # exact end point despite round-off
    return phase


class RBFBasis:
    r"""Normalised Gaussian RBF basis on the integer time grid ``t = 0 … n_steps - 1``.

    ``phi_m(t) = exp(-(t - c_m)^2 / (2 h))`` and ``Phi_m(t) = phi_m(t) / sum_n phi_n(t)``, with
    width ``h = ((T - 1) / M)^2`` by default.

    Parameters
    ----------
    n_basis:
        Number of basis functions ``M`` per dimension (the paper uses 30).
    n_steps:
        Number of time steps ``T`` of the basis' own grid: the length of the trajectories that
        :meth:`fit` and :meth:`trajectory` work on step by step (the paper uses 639). Demos
        recorded with their own time stamps are placed by phase (:meth:`demo_phases`), where the
        default ``"margin"`` basis does not depend on ``T``: the centres and width scale with
        ``T - 1``, so in phase they span ``[-2/M, 1 + 2/M]`` with standard deviation ``1/M``
        for any ``T``.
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
        n_steps: int = 100,
        centers: Literal["margin", "paper"] | torch.Tensor = "margin",
        width: float | None = None,
        ridge: float = 1e-10,
        dtype: torch.dtype = DEFAULT_DTYPE,
        device: torch.device | str | None = None,
    ) -> None:
        n_basis, n_steps = check_int(n_basis, "n_basis", 1), check_int(n_steps, "n_steps", 2)
        device = check_device(device)
        ridge = check_real(ridge, "ridge", 0.0)
        dtype = check_float_dtype(dtype) or DEFAULT_DTYPE
        if width is not None:
            width = check_real(width, "width", 0.0, low_open=True)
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
        chol, info = torch.linalg.cholesky_ex(
            gram + lam * torch.eye(n_basis, dtype=dtype, device=device)
        )
        if int(info) != 0:
            raise ValueError(
                f"the basis Gram matrix is singular (centres coincide or lie far outside "
                f"the {n_steps} steps); use ridge > 0 (got ridge={self.ridge:g}) or "
                "distinct centers"
            )
        self._gram_chol = chol

    # ------------------------------------------------------------------ helpers
    def __repr__(self) -> str:
        return (
            f"RBFBasis(n_basis={self.n_basis}, n_steps={self.n_steps}, centers={self.centers_kind!r}, "
            f"width={self.width:.6g}, ridge={self.ridge:g})"
        )

    def to(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> RBFBasis:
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
        traj = as_float_tensor(
            trajectories, "trajectories", dtype=self.dtype, device=self.device, min_dim=2
        )
        if traj.shape[-2] != self.n_steps:
            raise ValueError(
                f"trajectories must have {self.n_steps} time steps on axis -2 (shape (..., T, D)); "
                f"got shape {tuple(traj.shape)}"
            )
        check_finite(traj, "trajectories")
        if traj.numel() == 0:
            raise ValueError(
                f"trajectories is empty (shape {tuple(traj.shape)}); pass at least one "
                "trajectory with at least one dimension"
            )
        rhs = self.matrix.T @ traj  # (..., M, D)
        w = torch.cholesky_solve(
            rhs, self._gram_chol.expand(*rhs.shape[:-2], -1, -1)
        )  # (..., M, D)
        return w.transpose(-1, -2).reshape(*traj.shape[:-2], -1)

    def trajectory(self, weights: torch.Tensor) -> torch.Tensor:
        """Trajectories from dimension-major weights ``(..., D * M) -> (..., T, D)``."""
        w = as_float_tensor(weights, "weights", dtype=self.dtype, device=self.device, min_dim=1)
        if w.shape[-1] % self.n_basis:
            raise ValueError(
                f"weights must have a last dimension that is a multiple of n_basis={self.n_basis}; "
                f"got shape {tuple(w.shape)}"
            )
        check_finite(w, "weights")
        w = w.reshape(*w.shape[:-1], -1, self.n_basis)  # (..., D, M)
        return (w @ self.matrix.T).transpose(-1, -2)

    def via_point_map(
        self,
        times: Sequence[int] | torch.Tensor | int,
        dims: Sequence[int] | torch.Tensor | int,
        n_dims: int,
    ) -> torch.Tensor:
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
        A = torch.zeros(
            t_idx.numel(), d_idx.numel(), n_dims, self.n_basis, dtype=self.dtype, device=self.device
        )
        A[:, torch.arange(d_idx.numel()), d_idx.to(self.device), :] = rows[:, None, :]
        return A.reshape(t_idx.numel() * d_idx.numel(), n_dims * self.n_basis)

    # ------------------------------------------------------------------ arbitrary phases
    def _check_phase(self, phase: Any) -> torch.Tensor:
        s = as_float_tensor(phase, "phase", dtype=self.dtype, device=self.device)
        s = s.reshape(-1) if s.dim() == 0 else s
        if s.numel() == 0:
            return s
        low, high = (float(v) for v in torch.aminmax(s.detach()))  # NaN in either if any is NaN
        if not (0.0 <= low and high <= 1.0):
            check_finite(s, "phase")
            raise ValueError(
                f"phase must lie in [0, 1] (0 = first step, 1 = last step); got values in "
                f"[{low:.6g}, {high:.6g}]"
            )
        return s

    def _time_scale(self, duration: float | None) -> float:
        """d(step)/d(variable): ``T - 1`` per unit phase, ``(T - 1) / duration`` per second."""
        if duration is None:
            return float(self.n_steps - 1)
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
            raise ValueError(
                f"duration must be a finite number of seconds > 0 (or None for phase "
                f"derivatives); got {duration!r}"
            )
        return (self.n_steps - 1) / float(duration)

    def evaluate(
        self, phase: Any, derivative: Derivative = 0, duration: float | None = None
    ) -> torch.Tensor:
        r"""The normalised basis, or a derivative of it, at arbitrary phases.

        The phase ``s`` in ``[0, 1]`` maps to the continuous step ``t = s (T - 1)``; with
        ``a_m = -(t - c_m)^2 / (2h)``, ``b_m = da_m/dt = -(t - c_m)/h`` and ``Φ = softmax(a)``:
        ``dΦ_m/dt = Φ_m (b_m - b̄)`` and ``d²Φ_m/dt² = Φ_m ((b_m - b̄)² - Var_Φ(b))`` with
        ``b̄ = Σ_n Φ_n b_n`` (the ``-1/h`` of ``d b_m/dt`` cancels). The chain rule scales the
        ``r``-th derivative by ``(T - 1)^r`` per unit phase or ``((T - 1)/duration)^r`` per second.

        Parameters
        ----------
        phase: (n,)
            Phases in ``[0, 1]`` (a scalar is read as one phase). At ``arange(T) / (T - 1)`` the
            value equals :attr:`matrix` (to round-off in ``s (T - 1)``); see :meth:`evaluate_steps`
            for the exact step grid.
        derivative:
            0 (value), 1 or 2.
        duration:
            Movement duration in seconds: derivatives are per second (``None``: per unit phase).

        Returns
        -------
        torch.Tensor: (n, M)
        """
        scale = self._time_scale(duration)
        return self._at_steps(self._check_phase(phase) * (self.n_steps - 1), derivative, scale)

    def evaluate_steps(
        self, steps: Any, derivative: Derivative = 0, duration: float | None = None
    ) -> torch.Tensor:
        """:meth:`evaluate` at continuous steps ``t`` in ``[0, T - 1]``: ``(n,) -> (n, M)``.

        ``evaluate_steps(arange(T))`` reproduces :attr:`matrix` exactly.
        """
        t = as_float_tensor(steps, "steps", dtype=self.dtype, device=self.device)
        t = t.reshape(-1) if t.dim() == 0 else t
        check_finite(t, "steps")
        if (t < 0).any() or (t > self.n_steps - 1).any():
            raise ValueError(
                f"steps must lie in [0, T - 1 = {self.n_steps - 1}]; got values in "
                f"[{float(t.min()):.6g}, {float(t.max()):.6g}]"
            )
        return self._at_steps(t, derivative, self._time_scale(duration))

    def _at_steps(self, t: torch.Tensor, derivative: int, scale: float) -> torch.Tensor:
        if derivative not in (0, 1, 2):
            raise ValueError(
                f"derivative must be 0 (position), 1 (velocity) or 2 (acceleration); "
                f"got {derivative!r}"
            )
        diff = t[..., None] - self.centers  # (n, M)
        phi = torch.softmax(-(diff**2) / (2.0 * self.width), dim=-1)
        if derivative == 0:
            return phi
        b = -diff / self.width
        centred = b - (phi * b).sum(-1, keepdim=True)
        if derivative == 1:
            return scale * phi * centred
        var = (phi * centred**2).sum(-1, keepdim=True)
        return scale**2 * phi * (centred**2 - var)

    def phase_map(
        self,
        phase: Any,
        dims: Sequence[int] | torch.Tensor | int,
        n_dims: int,
        derivative: Derivative = 0,
        duration: float | None = None,
    ) -> torch.Tensor:
        """Linear map from weights to (derivatives of) trajectory values at arbitrary phases.

        The phase generalisation of :meth:`via_point_map`, with the same row order.

        Returns
        -------
        torch.Tensor: (len(phase) * len(dims), n_dims * M)
            Row ``i * len(dims) + j`` gives dimension ``dims[j]`` at ``phase[i]``.
        """
        n_dims = check_int(n_dims, "n_dims", 1)
        d_idx = as_index(dims, n_dims, "dims").to(self.device)
        rows = self.evaluate(phase, derivative, duration)  # (n, M)
        A = torch.zeros(
            rows.shape[0], d_idx.numel(), n_dims, self.n_basis, dtype=self.dtype, device=self.device
        )
        A[:, torch.arange(d_idx.numel()), d_idx, :] = rows[:, None, :]
        return A.reshape(rows.shape[0] * d_idx.numel(), n_dims * self.n_basis)

    def trajectory_at(
        self,
        weights: torch.Tensor,
        phase: Any,
        derivative: Derivative = 0,
        duration: float | None = None,
    ) -> torch.Tensor:
        """Position, velocity or acceleration of trajectories from weights at arbitrary phases.

        Parameters
        ----------
        weights: (..., D * M)
            Dimension-major weights.
        phase: (n,)
            Phases in ``[0, 1]``.
        derivative, duration:
            As in :meth:`evaluate` (velocity per second when ``duration`` is given).

        Returns
        -------
        torch.Tensor: (..., n, D)
        """
        w = as_float_tensor(weights, "weights", dtype=self.dtype, device=self.device, min_dim=1)
        if w.shape[-1] % self.n_basis:
            raise ValueError(
                f"weights must have a last dimension that is a multiple of n_basis={self.n_basis}; "
                f"got shape {tuple(w.shape)}"
            )
        rows = self.evaluate(phase, derivative, duration)
        w = w.reshape(*w.shape[:-1], -1, self.n_basis)  # (..., D, M)
        return (w @ rows.T).transpose(-1, -2)

    def demo_phases(
        self, demos: Sequence[Any], times: Sequence[Any] | None = None, name: str = "demos"
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Each demo as ``(values (T_i, D), phases (T_i,))``, checked, by the rule of
        :meth:`fit_demos`: time stamps normalised by the demo's own start and end
        (:func:`normalised_phases`), or ``T_i`` phases spread uniformly over ``[0, 1]``.

        ``demos`` must be a list (a ``(N, T, D)`` array is split); errors name ``{name}[i]`` and
        ``times[i]``: fewer than 2 samples, NaN / infinite values, a different width from demo 0,
        time stamps of the wrong length or not strictly increasing.
        """
        out, width = [], None
        for i, demo in enumerate(demos):
            traj = as_float_tensor(demo, f"{name}[{i}]", dtype=self.dtype, device=self.device)
            if traj.dim() != 2:
                raise ValueError(f"{name}[{i}] must have shape (T_i, D); got {tuple(traj.shape)}")
            if traj.shape[0] < 2:
                raise ValueError(f"{name}[{i}] must have at least 2 samples; got {traj.shape[0]}")
            width = traj.shape[1] if width is None else width
            if traj.shape[1] != width:
                raise ValueError(
                    f"{name}[{i}] has {traj.shape[1]} columns but {name}[0] has {width}; every "
                    f"demo needs the same state width D"
                )
            check_finite(traj, f"{name}[{i}]")
            if times is None:
                phase = torch.linspace(
                    0.0, 1.0, traj.shape[0], dtype=self.dtype, device=self.device
                )
            else:
                phase = normalised_phases(times[i], f"times[{i}]").to(self.dtype).to(self.device)
                if phase.numel() != traj.shape[0]:
                    raise ValueError(
                        f"times[{i}] has {phase.numel()} stamps but {name}[{i}] has "
                        f"{traj.shape[0]} samples"
                    )
            out.append((traj, phase))
        return out

    def fit_demos(self, demos: Sequence[Any], times: Sequence[Any] | None = None) -> torch.Tensor:
        """Least-squares weights of demonstrations of any lengths and time stamps.

        Each demo's time stamps (seconds, or phases — anything strictly increasing) are normalised
        to phases in ``[0, 1]`` by its own start and end (:func:`normalised_phases`); without
        ``times`` a demo of ``T_i`` samples is spread uniformly over ``[0, 1]``. Demo ``i`` is
        fitted by ``w_i = (Φ_iᵀ Φ_i + λ I)⁻¹ Φ_iᵀ τ_i`` with ``Φ_i`` the basis at its phases and the
        same relative ridge as :meth:`fit`.

        Parameters
        ----------
        demos:
            ``N`` arrays ``(T_i, D)``, all with the same ``D``.
        times:
            ``None`` or ``N`` arrays ``(T_i,)`` of time stamps.

        Returns
        -------
        torch.Tensor: (N, D * M)
            Dimension-major weights.

        Raises
        ------
        ValueError
            Naming the demo's index: fewer than 2 samples, NaN / infinite values, a different width
            ``D`` from demo 0, time stamps of the wrong length or not strictly increasing, or (with
            ``ridge=0``) fewer samples than needed to determine the weights.
        """
        if isinstance(demos, (torch.Tensor, np.ndarray)) and demos.ndim == 3:
            demos = list(demos)
        if not isinstance(demos, (list, tuple)) or not demos:
            raise TypeError(
                f"demos must be a non-empty list of (T_i, D) arrays; got {type(demos).__name__}"
            )
        if times is not None and (not isinstance(times, (list, tuple)) or len(times) != len(demos)):
            raise ValueError(
                f"times must be None or a list of {len(demos)} arrays (one per demo); got "
                f"{type(times).__name__} of length {getattr(times, '__len__', lambda: '?')()}"
            )
        weights = []
        for i, (traj, phase) in enumerate(self.demo_phases(demos, times)):
            rows = self.evaluate(phase)  # (T_i, M)
            gram = rows.T @ rows
            lam = self.ridge * torch.diagonal(gram).sum() / self.n_basis
            chol, info = torch.linalg.cholesky_ex(
                gram + lam * torch.eye(self.n_basis, dtype=self.dtype, device=self.device)
            )
            if int(info) != 0:
                raise ValueError(
                    f"demos[{i}]: its {traj.shape[0]} samples do not determine the {self.n_basis} "
                    f"weights per dimension; use ridge > 0 or more samples"
                )
            w = torch.cholesky_solve(rows.T @ traj, chol)  # (M, D)
            weights.append(w.T.reshape(-1))
        return torch.stack(weights)
