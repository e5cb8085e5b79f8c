"""Benchmark 3b: Alg 2's epistemic bound on a 2-D plane of 210 robot inputs (issue 5).

Alg 2 conditions the ProMP-weight mixture on the *robot* weights (``d_i = 7·30 = 210`` inputs, the
``d_o = 90`` object weights are the outputs) and searches a 2-D PCA plane ``x = b + A z`` of them.
The same K = 5, d = 300 BGMM-like mixture as benchmark 3 (``conditioning_entropy.py``) is
conditioned on its first 210 dimensions, with the plane through the mean of the components' input
means along their two leading principal directions, and the bound is computed for a batch of
plane points ``z`` by

- ``plane``: ``EpistemicLowerBound(mix, idx).on_affine_inputs(b, A)`` — coefficients projected
  onto the plane once, O(K² q²) per query (what ``active.IntrinsicObjective`` uses);
- ``full inputs``: ``EpistemicLowerBound(mix, idx)`` at the lifted points ``b + A z``, O(K d_i² +
  K² d_o d_i) per query (what it used before);
- ``numpy loop``: the gmr / pbdlib-style per-query reference of benchmark 3 at the lifted points.

Rates (queries/s) are compared in the same run, one thread. Writes
``benchmarks/results/alg2_plane.md``.

Run: ``python benchmarks/alg2_plane.py [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from _common import best_time, markdown_table, write_result
from conditioning_entropy import ALPHA, D, numpy_loop, realistic_mixture
from torchpromp.entropy import EpistemicLowerBound

ROBOT = list(range(210))
FAST_N = [10, 100, 1_000, 10_000]
NUMPY_N = 10


def plane_of(mix) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Offset (d_i,), directions (d_i, 2) and the ``(2, 2)`` box of ±3 std of the projected means."""
    means = mix.loc[:, ROBOT]
    offset = means.mean(0)
    _, s, vh = torch.linalg.svd(means - offset, full_matrices=False)
    directions = vh[:2].T
    spread = 3.0 * s[:2] / np.sqrt(means.shape[0])
    return offset, directions, torch.stack([-spread, spread])


def plane_queries(box: torch.Tensor, n: int, seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return box[0] + (box[1] - box[0]) * torch.rand(n, 2, generator=g, dtype=torch.float64)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer queries and one timing run")
    args = parser.parse_args()
    torch.set_num_threads(1)
    repeat = 1 if args.quick else 3
    sizes = FAST_N[:3] if args.quick else FAST_N
    start = time.perf_counter()
    load_start = os.getloadavg()[0]
    with threadpool_limits(1):
        mix = realistic_mixture()
        offset, directions, box = plane_of(mix)
        t0 = time.perf_counter()
        full = EpistemicLowerBound(mix, ROBOT, ALPHA)
        setup_full = time.perf_counter() - t0
        t0 = time.perf_counter()
        plane = full.on_affine_inputs(offset, directions)
        setup_plane = time.perf_counter() - t0

        def lift(z):
            return offset + z @ directions.T

        rows, rates = [], {}
        for label, fn in (("plane", plane), ("full inputs", lambda z: full(lift(z)))):
            for n in sizes:
                z = plane_queries(box, n)
                seconds = best_time(lambda: fn(z), repeat=repeat)
                rates[label, n] = n / seconds
                rows.append([label, n, seconds * 1e3, n / seconds])
            z = plane_queries(box, sizes[-1]).requires_grad_()
            seconds = best_time(lambda: torch.autograd.grad(fn(z).sum(), z), repeat=repeat)
            rows.append([f"{label} + grad", sizes[-1], seconds * 1e3, sizes[-1] / seconds])
        z = plane_queries(box, NUMPY_N)
        arrays = [t.numpy() for t in (mix.weights, mix.df, mix.loc, mix.scale)]
        t0 = time.perf_counter()
        reference = numpy_loop(*arrays, np.array(ROBOT), lift(z).numpy())
        seconds = time.perf_counter() - t0
        numpy_rate = NUMPY_N / seconds
        rows.append(["numpy loop", NUMPY_N, seconds * 1e3, numpy_rate])
        agree_numpy = float(np.abs(plane(z).numpy() - reference).max())
        z_many = plane_queries(box, 1000, seed=2)
        agree_full = float((plane(z_many) - full(lift(z_many))).abs().max())
    n_ref = 1000 if 1000 in sizes else sizes[-1]
    table = markdown_table(["method", "queries", "time (ms)", "queries/s"], rows)
    body = (
        f"K = 5, d = {D}, conditioning on {len(ROBOT)} robot dims (d_o = {D - len(ROBOT)}), queries on a "
        f"2-D plane, α = {ALPHA}, one thread; best of {repeat} run(s) (numpy loop: 1 run); 1-minute load "
        f"average {load_start:.1f} at the start and {os.getloadavg()[0]:.1f} at the end. Set-up once per "
        f"model: {setup_full * 1e3:.1f} ms for the bound, {setup_plane * 1e3:.1f} ms more for the plane.\n\n"
        f"{table}\n\n"
        f"At {n_ref} queries the plane-restricted bound runs {rates['plane', n_ref]:.3g} queries/s: "
        f"{rates['plane', n_ref] / rates['full inputs', n_ref]:.3g}× the bound at the lifted 210-D points "
        f"and {rates['plane', n_ref] / numpy_rate:.3g}× the numpy loop ({numpy_rate:.3g}/s).\n\n"
        f"Agreement: max |plane − numpy loop| = {agree_numpy:.2g} over {NUMPY_N} queries, "
        f"max |plane − full inputs| = {agree_full:.2g} over 1000. Benchmark wall time "
        f"{time.perf_counter() - start:.0f} s."
    )
    write_result(
        "alg2_plane",
        "Alg 2's bound on a plane of 210 inputs (benchmark 3b)",
        body,
        command="python benchmarks/alg2_plane.py",
    )


if __name__ == "__main__":
    main()
