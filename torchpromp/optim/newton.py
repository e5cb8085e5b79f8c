"""Batched multi-start projected Newton ascent with finite-difference Hessians, for small boxes.

The acquisitions of active learning live in boxes of a few dimensions (a 2-D goal, a 2-D plane of
robot weights, a 3-D goal), and their cost per call is mostly fixed overhead: evaluating 10 points
per start costs about what 1 does. This method spends that free width on curvature and on a
line search. Each iteration makes **one** batched value-and-gradient call holding, for every
start, two candidate steps (inside its trust radius and four times it; where the full Newton step
fits, that step and a quarter of it), each with a central-difference stencil of ``2q`` points
whose gradients give the Hessian there. Steps are saddle-free Newton steps (the negative
Hessian's eigenvalues taken in magnitude, floored), with the bound-constrained active set of
Bertsekas (1982) and clipped to the box, accepted by an Armijo test, so every start ascends
monotonically. Near a maximum the convergence is quadratic: a start needs about 5-10 calls where
first-order steps need 25-40.

Starts are chosen as for ``"gradient"`` (the best of a scrambled Sobol sequence and the box
corners), and trailing starts are pruned by the same rule.
"""

from __future__ import annotations

import torch

from .base import TrackedObjective, register_method, sobol_starts, trailing_starts, unit_value_and_grad

__all__ = ["newton_ascent"]

_ARMIJO = 1e-4
_SHRINK = 0.25
_MEMORY = 5


@register_method("newton")
def newton_ascent(objective: TrackedObjective, bounds: torch.Tensor, *, seed: int,
                  raw_samples: int = 256, num_restarts: int = 16, max_iter: int = 20,
                  xtol: float = 1e-7, ftol: float = 1e-9, corners: bool | None = None,
                  prune: bool = True, fd_step: float = 1e-6, radius: float = 0.25) -> None:
    """Multi-start projected Newton ascent (finite-difference Hessians in the same batch).

    Parameters
    ----------
    objective:
        Tracked objective ``(n, q) -> (n,)``, differentiable in torch (twice differentiable in
        the interior for the quadratic convergence).
    bounds: (2, q)
        Validated box.
    seed:
        Seed of the scrambled Sobol raw samples.
    raw_samples, num_restarts, corners:
        As for ``"gradient"``: Sobol points evaluated in one batch (with the ``2^q`` box corners
        by default when ``q <= 4``), of which the best ``num_restarts`` are refined together.
    max_iter:
        Maximum number of iterations (one batched call of ``num_restarts · (2q + 1)`` points each).
    xtol:
        A start stops when its step, in units of the box width, is below ``xtol`` ...
    ftol:
        ... or when an accepted step gains less than ``ftol * max(1, |f|)``.
    prune:
        Stop starts that cannot catch up with the best one at their current rate of ascent (as
        for ``"gradient"``).
    fd_step:
        Central-difference step of the Hessian, in units of the box width (one-sided at a bound).
    radius:
        Initial trust radius (largest step per coordinate, in units of the box width).
    """
    if not 0 < fd_step < 0.5 or not 0 < radius <= 1:
        raise ValueError(f"need 0 < fd_step < 0.5 and 0 < radius <= 1; got {fd_step}, {radius}")
    starts = sobol_starts(objective, bounds, seed, raw_samples, num_restarts, corners)
    _newton(objective, bounds, starts, int(max_iter), float(xtol), float(ftol), bool(prune),
            float(fd_step), float(radius))


def _stencil_value_grad_hessian(objective: TrackedObjective, bounds: torch.Tensor, u: torch.Tensor,
                                h: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``f``, its gradient and its Hessian with respect to unit-cube coordinates at ``u (k, q)``.

    One call of ``k (2q + 1)`` points: ``u`` and ``u ± h e_i`` clipped to the cube; row ``i`` of
    the Hessian is the difference of the two gradients over their actual spacing (``2h`` inside,
    ``h`` at a bound), symmetrised.
    """
    k, q = u.shape
    eye = torch.eye(q, dtype=u.dtype, device=u.device)
    plus = (u[:, None, :] + h * eye).clamp(0.0, 1.0)      # (k, q, q)
    minus = (u[:, None, :] - h * eye).clamp(0.0, 1.0)
    points = torch.cat([u, plus.reshape(-1, q), minus.reshape(-1, q)])
    value, grad = unit_value_and_grad(objective, bounds, points, "newton")
    g_plus, g_minus = grad[k:k * (q + 1)].reshape(k, q, q), grad[k * (q + 1):].reshape(k, q, q)
    spacing = (plus - minus).diagonal(dim1=-2, dim2=-1)   # (k, q)
    hess = (g_plus - g_minus) / spacing[..., None]
    return value[:k], grad[:k], 0.5 * (hess + hess.mT)


def _newton_direction(u: torch.Tensor, g: torch.Tensor, hess: torch.Tensor) -> torch.Tensor:
    """Projected saddle-free Newton direction of every start ``(k, q)``.

    Coordinates at a bound whose gradient points out of the cube are held (the active set);
    on the others, ``p = |N|⁻¹ g`` with ``N = −H`` restricted to them and ``|N|`` its eigenvalues'
    magnitudes floored at ``1e-8 · max(1, |λ|_max)``: an ascent direction wherever ``g ≠ 0``.
    """
    held = ((u <= 0.0) & (g < 0.0)) | ((u >= 1.0) & (g > 0.0))
    free = (~held).to(u.dtype)
    mask = free[:, :, None] * free[:, None, :]
    eye = torch.eye(u.shape[1], dtype=u.dtype, device=u.device)
    lam, vec = torch.linalg.eigh(-hess * mask + (1.0 - mask) * eye)   # held coordinates decouple
    floor = 1e-8 * lam.abs().amax(-1, keepdim=True).clamp_min(1.0)
    return (vec @ ((vec.mT @ (g * free)[..., None]).squeeze(-1) / lam.abs().clamp_min(floor))[..., None]).squeeze(-1)


def _trial(u: torch.Tensor, p: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
    """``u + p`` with ``p`` shortened to max-norm ``length`` (k,) where longer, clipped to the cube."""
    scale = (length / p.abs().amax(-1).clamp_min(torch.finfo(u.dtype).tiny)).clamp(max=1.0)
    return (u + scale[:, None] * p).clamp(0.0, 1.0)


def _newton(objective: TrackedObjective, bounds: torch.Tensor, u: torch.Tensor, max_iter: int,
            xtol: float, ftol: float, prune: bool, h: float, radius0: float) -> None:
    """Projected Newton ascent of all starts ``u (k, q)`` in the unit cube at once."""
    if max_iter == 0:
        return
    f, g, hess = _stencil_value_grad_hessian(objective, bounds, u, h)
    radius = torch.full_like(f, radius0)
    active = torch.ones_like(f, dtype=torch.bool)
    gains = torch.full((f.shape[0], _MEMORY), float("inf"), dtype=f.dtype, device=f.device)
    for it in range(max_iter):
        idx = active.nonzero().flatten()
        if idx.numel() == 0:
            break
        p = _newton_direction(u[idx], g[idx], hess[idx])
        length = p.abs().amax(-1)
        fits = length <= radius[idx]
        # converged by the model: the full (trusted) Newton step would gain less than ftol
        model_gain = (g[idx] * p).sum(-1) + 0.5 * (p[:, None, :] @ hess[idx] @ p[..., None]).flatten()
        converged = fits & (model_gain <= ftol * f[idx].abs().clamp_min(1.0))
        active[idx[converged]] = False
        idx, p, length, fits = idx[~converged], p[~converged], length[~converged], fits[~converged]
        k = idx.numel()
        if k == 0:
            break
        u0, f0, g0, h0, r0 = u[idx], f[idx], g[idx], hess[idx], radius[idx]
        # two candidates per start in the same call: the step inside the trust radius and one of
        # four times the radius (or, where the full Newton step fits, that step and a quarter of it)
        trials = torch.stack([_trial(u0, p, torch.where(fits, length, r0 / _SHRINK)),   # long
                              _trial(u0, p, torch.where(fits, _SHRINK * length, r0))])  # short
        f1, g1, h1 = _stencil_value_grad_hessian(objective, bounds, trials.reshape(2 * k, -1), h)
        s = trials - u0                                                      # (2, k, q)
        gain = f1.reshape(2, k) - f0
        predicted = (g0 * s).sum(-1) + 0.5 * (s[..., None, :] @ h0 @ s[..., None]).flatten(1)
        accept = (torch.isfinite(gain) & (gain >= _ARMIJO * (g0 * s).sum(-1).clamp_min(0.0))
                  & (gain >= 0))
        pick = (accept[0] & (~accept[1] | (gain[0] >= gain[1]))).long()   # 1: long, 0: short
        which = 1 - pick                                                 # row of the pick in s
        rows = torch.arange(k, device=u.device)
        trial, s, gain, predicted = trials[which, rows], s[which, rows], gain[which, rows], predicted[which, rows]
        took = accept[which, rows]
        f1, g1, h1 = (t.reshape(2, k, *t.shape[1:])[which, rows] for t in (f1, g1, h1))
        moved = s.abs().amax(-1)
        # trust region: grow after a step the model predicted well, shrink after a poor one
        ratio = gain / predicted.clamp_min(torch.finfo(f.dtype).tiny)
        grown = torch.where(ratio > 0.75, torch.maximum(2.0 * moved, r0), torch.maximum(moved, r0))
        radius[idx] = torch.where(took & (ratio >= 0.25), grown.clamp(max=1.0),
                                  _SHRINK * moved.clamp_min(xtol))
        stalled = (moved < xtol) | (gain.abs() <= ftol * f0.abs().clamp_min(1.0))
        done = torch.where(took, stalled, moved < xtol)
        keep = idx[took]
        gains[keep] = torch.cat([gains[keep, 1:], gain[took, None]], -1)
        u[keep], f[keep], g[keep], hess[keep] = trial[took], f1[took], g1[took], h1[took]
        active[idx[done]] = False
        if prune:
            active &= ~trailing_starts(f, gains, max_iter - it - 1)
