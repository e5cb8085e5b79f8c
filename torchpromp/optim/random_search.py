"""Uniform random search, the simplest baseline."""

from __future__ import annotations

import torch

from .base import TrackedObjective, box_corners, register_method

__all__ = ["random_search"]


@register_method("random")
def random_search(
    objective: TrackedObjective,
    bounds: torch.Tensor,
    *,
    seed: int,
    n_samples: int = 1000,
    batch_size: int = 1000,
    corners: bool = False,
) -> None:
    """Evaluate ``n_samples`` points drawn uniformly in the box, ``batch_size`` at a time.

    Parameters
    ----------
    n_samples:
        Number of uniform points.
    batch_size:
        Points per call of the objective.
    corners:
        Also evaluate the ``2^q`` box corners (off by default: a plain baseline).
    """
    if int(n_samples) < 1 or int(batch_size) < 1:
        raise ValueError(f"n_samples and batch_size must be >= 1; got {n_samples}, {batch_size}")
    generator = torch.Generator(device=bounds.device).manual_seed(seed)
    q = bounds.shape[1]
    remaining = int(n_samples)
    while remaining > 0:
        n = min(int(batch_size), remaining)
        u = torch.rand(n, q, generator=generator, dtype=torch.float64, device=bounds.device)
        objective.evaluate(torch.lerp(bounds[0], bounds[1], u))
        remaining -= n
    if corners:
        objective.evaluate(box_corners(bounds))
