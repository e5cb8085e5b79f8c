"""Shape arithmetic without torch's per-call overhead (hot paths build shapes on every query)."""

from __future__ import annotations

from collections.abc import Sequence

import torch


def broadcast_shapes(*shapes: Sequence[int]) -> torch.Size:
    """The broadcast of ``shapes``, as ``torch.broadcast_shapes`` (numpy's rules) computes it.

    Pure Python: ``torch.broadcast_shapes`` costs ~15 µs a call through its reference
    implementation, this ~1 µs for the few short shapes of a distribution's batch.

    Raises
    ------
    RuntimeError
        If two sizes other than 1 differ in one dimension (the error torch raises).
    """
    ndim = max((len(s) for s in shapes), default=0)
    out = [1] * ndim
    for shape in shapes:
        for i, size in enumerate(shape, ndim - len(shape)):
            if size != 1:
                if out[i] == 1:
                    out[i] = size
                elif out[i] != size:
                    raise RuntimeError(
                        f"shapes {[tuple(s) for s in shapes]} cannot be broadcast together: "
                        f"sizes {out[i]} and {size} in dimension {i - ndim}"
                    )
    return torch.Size(out)
