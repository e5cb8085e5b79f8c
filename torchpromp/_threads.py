"""A single-thread region for kernels whose parallel regions are too small to pay.

On a machine where another process holds a core, every OpenMP / MKL parallel region waits for its
slowest thread, i.e. for a scheduler time slice (milliseconds) whenever a thread shares its core:
LAPACK on a few hundred dimensions (an ``eigh`` is thousands of level-2 BLAS regions) and
element-wise ops of a few hundred thousand numbers then run 3–15× slower with two threads than
with one (docs/design_choices.md, 'Threads').
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """Run the body with ``torch.set_num_threads(1)`` (intra-op threads, MKL included), then
    restore the caller's setting, also on error."""
    n = torch.get_num_threads()
    if n == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)
