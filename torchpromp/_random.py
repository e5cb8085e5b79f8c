"""Random draws that honour an optional ``torch.Generator``.

``torch.distributions`` samplers take no generator; the library promises "same seed, same result",
so every draw goes through these helpers.
"""

from __future__ import annotations

from typing import Callable, TypeVar

import torch

T = TypeVar("T")


def standard_normal(shape, like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    return torch.randn(shape, dtype=like.dtype, device=like.device, generator=generator)


def run_seeded(
    generator: torch.Generator | None, draw: Callable[[], T], device: torch.device | None = None
) -> T:
    """Run ``draw`` (a sampler without a generator argument) reproducibly from ``generator``.

    A seed is drawn from ``generator`` and ``draw`` runs on a forked global RNG seeded with it:
    same generator state, same result, and the caller's global RNG state is left untouched.
    Without a generator, ``draw`` simply uses the global RNG.
    """
    if generator is None:
        return draw()
    seed = int(torch.randint(0, 2**62, (1,), generator=generator, device=generator.device))
    devices = [device] if device is not None and device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        return draw()


def standard_chi2(df: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """χ²_ν draws of shape ``df.shape``, reparametrised through ``torch._standard_gamma``
    (which takes no generator, hence :func:`run_seeded`)."""
    return run_seeded(generator, lambda: 2.0 * torch._standard_gamma(0.5 * df), df.device)


def student_t_mixing(df: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """``sqrt(ν / χ²_ν)`` draws of shape ``df.shape``: a Student-t draw is ``loc + L z`` times this
    (z standard normal), reparametrised in ``df``."""
    return torch.sqrt(df / standard_chi2(df, generator))


def categorical(
    log_weights: torch.Tensor, n: int, generator: torch.Generator | None
) -> torch.Tensor:
    """``n`` component indices per batch element: log_weights (..., K) -> (n, ...)."""
    flat = log_weights.reshape(-1, log_weights.shape[-1])
    idx = torch.multinomial(
        torch.softmax(flat, -1), n, replacement=True, generator=generator
    )  # (B, n)
    return idx.T.reshape(n, *log_weights.shape[:-1])
