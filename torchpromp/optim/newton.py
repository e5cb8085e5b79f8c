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
monotonically. Near a maximum the convergence is quadratic: on 12 of benchmark 1's Alg 2 problems a
maximisation takes a median of 10 calls (raw samples included) where first-order steps take 44.

Starts are chosen as for ``"gradient"`` (the best of a scrambled Sobol sequence and the box
corners), from a denser sequence (2048 points, the best 8 refined): in a box of a few dimensions
one batch of raw samples costs about what one Newton iteration does, and the acquisitions' global
maxima can sit in basins narrower than a 256-point sequence resolves. On 100 Alg 2 objectives
(benchmark 1's models, seeds 0–99) 256 points and 16 restarts missed the maximum by more than
1e-3 on 10, 2048 and 8 on 1 (on the 50 they were chosen on: 4 and 0; on the next 50: 6 and 1);
on an Alg 3 iteration's intrinsic proposal on 6 of 40 seeds and 0; in 0.8–1.0 of the time. Trailing
starts are pruned by the same rule as ``"gradient"``'s, with the last gain as the pace.
"""

from __future__ import annotations

import torch

from .base import (
    TrackedObjective,
    check_stopping,
    register_method,
    sobol_starts,
    trailing_starts,
    unit_value_and_grad,
)

__all__ = ["newton_ascent"]

_ARMIJO = 1e-4
_SHRINK = 0.25
_MEMORY = 1  # Newton's gains shrink fast: the last one is the pace ("gradient" keeps 5)


@register_method("newton")
def newton_ascent(
    objective: TrackedObjective,
    bounds: torch.Tensor,
    *,
    seed: int,
    raw_samples: int = 2048,
    num_restarts: int = 8,
    max_iter: int = 20,
    xtol: float = 1e-7,
    ftol: float = 1e-9,
    corners: bool | None = None,
    prune: bool = True,
    fd_step: float = 1e-6,
    radius: float = 0.25,
) -> None:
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
        As for ``"gradient"`` (whose defaults are 256 and 16): Sobol points evaluated in one batch
        (with the ``2^q`` box corners by default when ``q <= 4``), of which the best
        ``num_restarts`` are refined together.
    max_iter:
        Maximum number of iterations (one batched call of at most ``2 · num_restarts · (2q + 1)``
        points each).
    xtol:
        A start stops when its step, in units of the box width, is below ``xtol`` ...
    ftol:
        ... or when an accepted step gains less than ``ftol * max(1, |f|)``.
    prune:
        Stop starts that cannot catch up with the best one at their current rate of ascent: the
        last accepted gain, kept up for every iteration left (``"gradient"`` takes the largest of
        its last 5, as its first-order gains fluctuate; Newton's shrink from step to step).
    fd_step:
        Central-difference step of the Hessian, in units of the box width (one-sided at a bound).
    radius:
        Initial trust radius (largest step per coordinate, in units of the box width).
    """
    check_stopping(max_iter, xtol, ftol)
    if not 0 < fd_step < 0.5 or not 0 < radius <= 1:
        raise ValueError(f"need 0 < fd_step < 0.5 and 0 < radius <= 1; got {fd_step}, {radius}")
    starts = sobol_starts(objective, bounds, seed, raw_samples, num_restarts, corners)
    _newton(
        objective,
        bounds,
        starts,
        int(max_iter),
        float(xtol),
        float(ftol),
        bool(prune),
        float(fd_step),
        float(radius),
    )


def _stencil(
    objective: TrackedObjective, bounds: torch.Tensor, u: torch.Tensor, offsets: torch.Tensor
) -> torch.Tensor:
    """``f``, its gradient and its Hessian with respect to unit-cube coordinates at ``u (k, q)``.

    One call of ``k (2q + 1)`` points: ``u`` and ``u ± h e_i`` (``offsets (2q, q)`` stacks
    ``h I`` over ``-h I``) clipped to the cube; row ``i`` of the Hessian is the difference of the
    two gradients over their actual spacing (``2h`` inside, ``h`` at a bound), symmetrised.

    Returns
    -------
    torch.Tensor: (k, 1 + q + q²)
        ``[f, ∇f, vec(H)]`` per point (see :func:`_unpack`).
    """
    k, q = u.shape
    around = (u[:, None, :] + offsets).clamp(0.0, 1.0)  # (k, 2q, q)
    value, grad = unit_value_and_grad(
        objective, bounds, torch.cat([u, around.reshape(-1, q)]), "newton"
    )
    g_around = grad[k:].reshape(k, 2, q, q)
    spacing = (around[:, :q] - around[:, q:]).diagonal(dim1=-2, dim2=-1)  # (k, q)
    hess = (g_around[:, 0] - g_around[:, 1]) / spacing[..., None]
    return torch.cat([value[:k, None], grad[:k], (0.5 * (hess + hess.mT)).flatten(1)], 1)


def _unpack(state: torch.Tensor, q: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Views ``f (k,)``, ``∇f (k, q)`` and ``H (k, q, q)`` of a packed state ``(k, 1 + q + q²)``."""
    return state[:, 0], state[:, 1 : 1 + q], state[:, 1 + q :].unflatten(1, (q, q))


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
    lam, vec = torch.linalg.eigh(torch.lerp(eye, -hess, mask))  # held coordinates decouple
    lam = lam.abs()
    lam = lam.clamp_min(1e-8 * lam.amax(-1, keepdim=True).clamp_min(1.0))
    return (vec @ ((vec.mT @ (g * free)[..., None]) / lam[..., None])).squeeze(-1)


def _newton(
    objective: TrackedObjective,
    bounds: torch.Tensor,
    u: torch.Tensor,
    max_iter: int,
    xtol: float,
    ftol: float,
    prune: bool,
    h: float,
    radius0: float,
) -> None:
    """Projected Newton ascent of all starts ``u (k, q)`` in the unit cube at once."""
    if max_iter == 0:
        return
    q = u.shape[1]
    eye = torch.eye(q, dtype=u.dtype, device=u.device)
    offsets = torch.cat([h * eye, -h * eye])
    tiny = torch.finfo(u.dtype).tiny
    state = _stencil(objective, bounds, u, offsets)  # (k, 1 + q + q²)
    radius = torch.full((u.shape[0],), radius0, dtype=u.dtype, device=u.device)
    active = torch.ones_like(radius, dtype=torch.bool)
    gains = torch.full((u.shape[0], _MEMORY), float("inf"), dtype=u.dtype, device=u.device)
    for it in range(max_iter):
        idx = active.nonzero().flatten()
        if idx.numel() == 0:
            break
        u0, s0, r0 = u[idx], state[idx], radius[idx]
        f0, g0, h0 = _unpack(s0, q)
        p = _newton_direction(u0, g0, h0)
        length = p.abs().amax(-1)
        fits = length <= r0
        tol = ftol * f0.abs().clamp_min(1.0)
        # converged by the model: the full (trusted) Newton step would gain less than ftol
        converged = fits & ((p * (g0 + 0.5 * (h0 @ p[..., None]).squeeze(-1))).sum(-1) <= tol)
        if bool(converged.any()):
            active[idx[converged]] = False
            keep = ~converged
            idx, u0, s0, r0, p, length, fits, tol = (
                t[keep] for t in (idx, u0, s0, r0, p, length, fits, tol)
            )
            if idx.numel() == 0:
                break
            f0, g0, h0 = _unpack(s0, q)
        k = idx.numel()
        # two candidates per start in the same call: the step inside the trust radius and one of
        # four times the radius (or, where the full Newton step fits, that step and a quarter of it)
        lengths = torch.stack(
            [torch.where(fits, length, r0 / _SHRINK), torch.where(fits, _SHRINK * length, r0)]
        )
        scale = (lengths / length.clamp_min(tiny)).clamp(max=1.0)  # (2, k)
        trials = (u0 + scale[..., None] * p).clamp(0.0, 1.0)  # (2, k, q)
        new = _stencil(objective, bounds, trials.reshape(2 * k, q), offsets).unflatten(0, (2, k))
        s = trials - u0
        gain = new[..., 0] - f0  # (2, k)
        slope = (g0 * s).sum(-1)
        predicted = slope + 0.5 * (s * (h0 @ s[..., None]).squeeze(-1)).sum(-1)
        accept = torch.isfinite(gain) & (gain >= _ARMIJO * slope.clamp_min(0.0)) & (gain >= 0)
        long = accept[0] & (~accept[1] | (gain[0] >= gain[1]))  # take the long step
        took = long | accept[1]
        trial = torch.where(long[:, None], trials[0], trials[1])
        chosen = torch.where(long[:, None], new[0], new[1])
        gain, predicted = (
            torch.where(long, gain[0], gain[1]),
            torch.where(long, predicted[0], predicted[1]),
        )
        moved = (trial - u0).abs().amax(-1)
        # trust region: grow after a step the model predicted well, shrink after a poor one
        ratio = gain / predicted.clamp_min(tiny)
        grown = torch.where(ratio > 0.75, torch.maximum(2.0 * moved, r0), torch.maximum(moved, r0))
        radius[idx] = torch.where(
            took & (ratio >= 0.25), grown.clamp(max=1.0), _SHRINK * moved.clamp_min(xtol)
        )
        done = torch.where(took, (moved < xtol) | (gain.abs() <= tol), moved < xtol)
        u[idx] = torch.where(took[:, None], trial, u0)
        state[idx] = torch.where(took[:, None], chosen, s0)
        recent = gains[idx]
        gains[idx] = torch.where(
            took[:, None], torch.cat([recent[:, 1:], gain[:, None]], -1), recent
        )
        active[idx] = ~done
        if prune:
            active &= ~trailing_starts(state[:, 0], gains, max_iter - it - 1)
