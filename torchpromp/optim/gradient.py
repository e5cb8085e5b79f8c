"""Batched multi-start projected gradient ascent (the default acquisition optimiser).

Raw points (a scrambled Sobol sequence, plus the box corners when ``q`` is small) are evaluated in
one batch; the best ``num_restarts`` of them are refined together by projected gradient ascent in
the unit cube with Barzilai–Borwein step sizes and a per-restart Armijo test (spectral projected
gradient, Birgin, Martínez & Raydan 2000). Every restart ascends monotonically, and restarts leave
the batch as they converge — or, with ``prune``, as soon as they cannot catch up: a restart whose
value plus its largest recent gain times the iterations left stays below the best restart's value
would need to speed up to matter, and only the best restart is returned. Projection, not a sigmoid
reparametrisation, so maxima on the boundary of the box are reached exactly
(docs/design_choices.md#active-learning).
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

__all__ = ["gradient_ascent"]

_ARMIJO = 1e-4
_SHRINK = 0.25
_MEMORY = 5


@register_method("gradient")
def gradient_ascent(
    objective: TrackedObjective,
    bounds: torch.Tensor,
    *,
    seed: int,
    raw_samples: int = 256,
    num_restarts: int = 16,
    max_iter: int = 100,
    xtol: float = 1e-7,
    ftol: float = 1e-9,
    corners: bool | None = None,
    prune: bool = True,
) -> None:
    """Multi-start projected gradient ascent.

    Parameters
    ----------
    objective:
        Tracked objective ``(n, q) -> (n,)``, differentiable in torch.
    bounds: (2, q)
        Validated box.
    seed:
        Seed of the scrambled Sobol raw samples.
    raw_samples:
        Number of Sobol points evaluated (in one batch) to choose the starts from.
    num_restarts:
        Number of best raw points refined in one batched ascent.
    max_iter:
        Maximum number of ascent iterations (one batched gradient evaluation each).
    xtol:
        A restart stops when its step, in units of the box width, is below ``xtol`` ...
    ftol:
        ... or when an accepted step gains less than ``ftol * max(1, |f|)``.
    corners:
        Also evaluate the ``2^q`` box corners (and allow them as starts); default when ``q <= 4``.
    prune:
        Stop restarts that cannot catch up with the best one at their current rate of ascent
        (the largest of their last 5 accepted gains, kept up over the iterations left). Restarts
        slow down as they converge, so the extrapolation is optimistic: the result equals the
        unpruned one to the convergence tolerance (a pruned restart in the leader's basin could
        have ended a rounding error above it) unless a trailing restart would have accelerated
        past the leader. ``False`` refines every restart to convergence.
    """
    check_stopping(max_iter, xtol, ftol)
    starts = sobol_starts(objective, bounds, seed, raw_samples, num_restarts, corners)
    _projected_ascent(
        objective, bounds, starts, int(max_iter), float(xtol), float(ftol), bool(prune)
    )


def _projected_ascent(
    objective: TrackedObjective,
    bounds: torch.Tensor,
    u: torch.Tensor,
    max_iter: int,
    xtol: float,
    ftol: float,
    prune: bool,
) -> None:
    """Spectral projected gradient ascent of all starts ``u (k, q)`` in the unit cube at once."""
    if max_iter == 0:
        return
    f, g = unit_value_and_grad(objective, bounds, u, "gradient")
    tiny = torch.finfo(u.dtype).tiny
    step = 0.1 / g.abs().amax(-1).clamp_min(tiny)
    recent = f[:, None].repeat(1, _MEMORY)
    active = torch.ones(u.shape[0], dtype=torch.bool, device=u.device)
    gains = torch.full_like(recent, float("inf"))  # last _MEMORY accepted gains (inf: not yet seen)
    for it in range(max_iter):
        idx = active.nonzero().flatten()
        if idx.numel() == 0:
            break
        u0, f0, g0, eta = u[idx], f[idx], g[idx], step[idx]
        trial = (u0 + eta[:, None] * g0).clamp(0.0, 1.0)
        f1, g1 = unit_value_and_grad(objective, bounds, trial, "gradient")
        s = trial - u0
        reference = recent[idx].amin(-1)
        accept = torch.isfinite(f1) & (f1 >= reference + _ARMIJO * (g0 * s).sum(-1))
        curvature = -(s * (g1 - g0)).sum(-1)
        bb = torch.where(curvature > 0, (s * s).sum(-1) / curvature.clamp_min(tiny), 4.0 * eta)
        bb = torch.minimum(bb, 1.0 / g1.abs().amax(-1).clamp_min(tiny))
        step[idx] = torch.where(accept, bb, _SHRINK * eta)
        moved = s.abs().amax(-1)
        stalled = (moved < xtol) | ((f1 - f0).abs() <= ftol * f0.abs().clamp_min(1.0))
        done = torch.where(accept, stalled, eta * g0.abs().amax(-1) < xtol)
        keep = idx[accept]
        gains[keep] = torch.cat([gains[keep, 1:], (f1 - f0)[accept, None]], -1)
        u[keep], f[keep], g[keep] = trial[accept], f1[accept], g1[accept]
        recent[keep] = torch.cat([recent[keep, 1:], f1[accept, None]], -1)
        active[idx[done]] = False
        if prune:
            active &= ~trailing_starts(f, gains, max_iter - it - 1)
