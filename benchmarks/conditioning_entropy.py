"""Benchmark 3: conditioning + epistemic entropy lower bound, 10 to 100,000 queries (issues 2 and 6).

A K = 5, d = 300 Student-t mixture shaped like a BGMM predictive of ProMP weights (prior 0.01·I plus
the scatter of 8 smooth demonstrations per component, df = 9) is conditioned on a 2-D input and the
Kolchinsky–Tracey (Bhattacharyya) lower bound of the moment-matched epistemic part is computed for
a batch of queries by

- ``fast``: :class:`torchpromp.entropy.EpistemicLowerBound` (per-model set-up once, then
  O(K² d_o) per query), with and without gradients in x; also on general mixtures: random SPD
  scales (no shared prior, so no generalised eigenvalues to merge: each pair's sums are
  compressed to a few poles once per model; also timed with the compression switched off, the
  previous path) and different low-rank-plus-ridge scales (rank 40 + 0.01 I);
- ``naive torch``: ``mix.condition(idx, x, "epistemic").moment_match()`` then ``lower_bound``
  (per-query Choleskies of every pair), in blocks of 8 queries to bound memory;
- ``numpy loop``: one query at a time as gmr / pbdlib do it: per component ``np.linalg.inv`` of
  the input block, gain, Schur complement, t density; per pair ``slogdet`` and ``solve``.

The slow references run on fewer queries; rates (queries/s) are compared. All run with the same
number of threads. Targets: fast ≥ 1e5 queries/s at 10,000 queries and ≥ 50× the numpy loop.
Writes ``benchmarks/results/conditioning_entropy.md`` and a log-log plot ``conditioning_entropy.png``.

Run: ``python benchmarks/conditioning_entropy.py [--threads 1] [--device cpu] [--quick]``.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from _common import RESULTS_DIR, best_time, markdown_table, write_result
from torchpromp.distributions import StudentTMixture
from torchpromp.entropy import EpistemicLowerBound, naive_epistemic_lower_bound

K, D, IDX, ALPHA = 5, 300, [298, 299], 0.5
FAST_N = [10, 100, 1_000, 10_000, 100_000]
NAIVE_N = [10, 30, 100]
NUMPY_N = [10, 30, 100]
NAIVE_BLOCK = 8


def realistic_mixture(seed: int = 0, device: str = "cpu", n_demos: int = 8) -> StudentTMixture:
    """BGMM-predictive-like mixture: per component, 8 smooth 300-D demonstrations (20 shared smooth
    factors plus noise), scale ``(0.01 I + scatter) / n``, df ``n + 1``."""
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    t = torch.linspace(0, 1, D, dtype=f64)
    factors = torch.exp(-0.5 * ((t[:, None] - torch.linspace(0, 1, 20, dtype=f64)) / 0.05) ** 2)  # (D, 20)
    locs, scales = [], []
    for _ in range(K):
        centre = torch.randn(20, generator=g, dtype=f64)
        demos = (centre + 0.4 * torch.randn(n_demos, 20, generator=g, dtype=f64)) @ factors.T
        demos = demos + 0.05 * torch.randn(n_demos, D, generator=g, dtype=f64)
        mean = demos.mean(0)
        resid = demos - mean
        locs.append(mean)
        scales.append((0.01 * torch.eye(D, dtype=f64) + resid.T @ resid) / n_demos)
    weights = torch.rand(K, generator=g, dtype=f64) + 0.5
    mix = StudentTMixture(weights / weights.sum(), torch.full((K,), n_demos + 1.0, dtype=f64),
                          torch.stack(locs), torch.linalg.cholesky(torch.stack(scales)))
    return mix if device == "cpu" else StudentTMixture(mix.weights.to(device), mix.df.to(device),
                                                       mix.loc.to(device), mix.scale_tril.to(device))


def random_spd_mixture(seed: int = 0, device: str = "cpu") -> StudentTMixture:
    """No shared structure: scales ``A Aᵀ / d + 0.1 I`` with Gaussian ``A``, df 9 (no generalised
    eigenvalues coincide, so the fast path does the full O(K² d_o) work per query)."""
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    a = torch.randn(K, D, D, generator=g, dtype=f64) / math.sqrt(D)
    scale = a @ a.mT + 0.1 * torch.eye(D, dtype=f64)
    weights = torch.rand(K, generator=g, dtype=f64) + 0.5
    return StudentTMixture((weights / weights.sum()).to(device), torch.full((K,), 9.0, dtype=f64, device=device),
                           torch.randn(K, D, generator=g, dtype=f64).to(device),
                           torch.linalg.cholesky(scale).to(device))


def lowrank_mixture(seed: int = 0, device: str = "cpu", rank: int = 40) -> StudentTMixture:
    """Different low-rank-plus-ridge scales ``A Aᵀ / rank + 0.01 I`` per component, df 9: a pair's
    generalised eigenvalues coincide only on the directions both ridges share."""
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    a = torch.randn(K, D, rank, generator=g, dtype=f64) / math.sqrt(rank)
    scale = a @ a.mT + 0.01 * torch.eye(D, dtype=f64)
    weights = torch.rand(K, generator=g, dtype=f64) + 0.5
    return StudentTMixture((weights / weights.sum()).to(device), torch.full((K,), 9.0, dtype=f64, device=device),
                           torch.randn(K, D, generator=g, dtype=f64).to(device),
                           torch.linalg.cholesky(scale).to(device))


def uncompressed_bound(mix) -> EpistemicLowerBound:
    """The bound with the pole compression of the pair sums switched off (the previous path)."""
    from torchpromp.entropy import _pairs
    saved, _pairs.RATIONAL_MIN_VALUES = _pairs.RATIONAL_MIN_VALUES, 10**9
    try:
        return EpistemicLowerBound(mix, IDX, ALPHA)
    finally:
        _pairs.RATIONAL_MIN_VALUES = saved


def queries(mix: StudentTMixture, n: int, seed: int = 1) -> torch.Tensor:
    """Uniform queries over the box spanned by the components' input means ± 3 input std."""
    g = torch.Generator().manual_seed(seed)
    centre, std = mix.loc[:, IDX].cpu(), mix.scale[:, IDX, IDX].diagonal(dim1=-2, dim2=-1).sqrt().cpu()
    lo, hi = (centre - 3 * std).min(0).values, (centre + 3 * std).max(0).values
    return (lo + (hi - lo) * torch.rand(n, 2, generator=g, dtype=torch.float64)).to(mix.loc.device)


def numpy_loop(weights, df, loc, scale, idx, xs, alpha=ALPHA, eps=1e-12):
    """Per-query reference in the style of gmr / pbdlib (explicit inverses, loops over components)."""
    o = np.setdiff1d(np.arange(loc.shape[1]), idx)
    d_i, d_o = len(idx), len(o)
    out = np.empty(len(xs))
    for q, x in enumerate(xs):
        log_pi, mus, covs = np.empty(K), [], []
        for k in range(K):
            s_ii, s_oi = scale[k][np.ix_(idx, idx)], scale[k][np.ix_(o, idx)]
            prec = np.linalg.inv(s_ii)
            gain = s_oi @ prec
            r = x - loc[k, idx]
            delta = r @ prec @ r
            mus.append(loc[k, o] + gain @ r)
            covs.append(max(delta, eps) / (df[k] + d_i - 2) * (scale[k][np.ix_(o, o)] - gain @ s_oi.T))
            log_pi[k] = (np.log(weights[k]) + math.lgamma((df[k] + d_i) / 2) - math.lgamma(df[k] / 2)
                         - d_i / 2 * np.log(df[k] * np.pi) - 0.5 * np.linalg.slogdet(s_ii)[1]
                         - (df[k] + d_i) / 2 * np.log1p(delta / df[k]))
        pi = np.exp(log_pi - np.logaddexp.reduce(log_pi))
        logdets = np.array([np.linalg.slogdet(c)[1] for c in covs])
        div = np.zeros((K, K))
        for i in range(K):
            for j in range(K):
                if i != j:
                    c_a = (1 - alpha) * covs[i] + alpha * covs[j]
                    diff = mus[i] - mus[j]
                    div[i, j] = (0.5 * alpha * (1 - alpha) * diff @ np.linalg.solve(c_a, diff)
                                 + 0.5 * (np.linalg.slogdet(c_a)[1] - (1 - alpha) * logdets[i] - alpha * logdets[j]))
        entropy = 0.5 * (d_o * np.log(2 * np.pi * np.e) + logdets)
        out[q] = np.sum(pi * (entropy - np.log((pi[None, :] * np.exp(-div)).sum(1))))
    return out


def naive_torch(mix, x: torch.Tensor) -> torch.Tensor:
    return torch.cat([naive_epistemic_lower_bound(mix, IDX, xb, ALPHA) for xb in x.split(NAIVE_BLOCK)])


def with_grad(fn, x: torch.Tensor):
    x = x.detach().requires_grad_()
    fn(x).sum().backward()
    return x.grad


def sync(device: str) -> None:
    if device == "cuda":
        torch.cuda.synchronize()


def timed(fn, device: str, repeat: int) -> float:
    def run():
        fn()
        sync(device)
    return best_time(run, repeat=repeat)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--quick", action="store_true", help="fewer queries (smoke run)")
    args = parser.parse_args()
    start, load_start = time.perf_counter(), os.getloadavg()[0]
    torch.set_num_threads(args.threads)
    fast_n, naive_n, numpy_n = (FAST_N[:3], NAIVE_N[:1], NUMPY_N[:1]) if args.quick else (FAST_N, NAIVE_N, NUMPY_N)
    with threadpool_limits(args.threads):
        mix = realistic_mixture(device=args.device)
        setup = timed(lambda: EpistemicLowerBound(mix, IDX, ALPHA), args.device, 3)
        bound = EpistemicLowerBound(mix, IDX, ALPHA)
        x_all = queries(mix, max(fast_n))
        random_mix = random_spd_mixture(device=args.device)
        random_setup = timed(lambda: EpistemicLowerBound(random_mix, IDX, ALPHA), args.device, 3)
        random_bound = EpistemicLowerBound(random_mix, IDX, ALPHA)
        random_plain = uncompressed_bound(random_mix)
        x_random = queries(random_mix, max(fast_n))
        lowrank_mix = lowrank_mixture(device=args.device)
        lowrank_bound = EpistemicLowerBound(lowrank_mix, IDX, ALPHA)
        x_lowrank = queries(lowrank_mix, max(fast_n))
        times: dict[str, dict[int, float]] = {
            "fast": {}, "fast + grad": {}, "fast, random SPD": {}, "fast + grad, random SPD": {},
            "fast, random SPD, uncompressed": {}, "fast, low-rank + ridge": {},
            "fast + grad, low-rank + ridge": {}, "naive torch": {}, "naive torch + grad": {},
            "numpy loop": {}}
        cases = (("fast", bound, x_all), ("fast, random SPD", random_bound, x_random),
                 ("fast, random SPD, uncompressed", random_plain, x_random),
                 ("fast, low-rank + ridge", lowrank_bound, x_lowrank))
        for n in fast_n:
            for name, bnd, xs in cases:
                with torch.no_grad():
                    times[name][n] = timed(lambda: bnd(xs[:n]), args.device, 3)
                if name.replace("fast", "fast + grad") in times:
                    times[name.replace("fast", "fast + grad")][n] = timed(
                        lambda: with_grad(bnd, xs[:n]), args.device, 3)
        for n in naive_n:
            x = x_all[:n]
            with torch.no_grad():
                times["naive torch"][n] = timed(lambda: naive_torch(mix, x), args.device, 1)
            if n <= naive_n[0]:
                times["naive torch + grad"][n] = timed(lambda: with_grad(lambda z: naive_torch(mix, z), x),
                                                       args.device, 1)
        np_parts = [t.detach().cpu().numpy() for t in (mix.weights, mix.df, mix.loc, mix.scale)]
        for n in numpy_n:
            xs = x_all[:n].cpu().numpy()
            times["numpy loop"][n] = best_time(lambda: numpy_loop(*np_parts, np.asarray(IDX), xs), repeat=1)
        np_random = [t.detach().cpu().numpy() for t in (random_mix.weights, random_mix.df, random_mix.loc, random_mix.scale)]
        numpy_random_rate = numpy_n[0] / best_time(
            lambda: numpy_loop(*np_random, np.asarray(IDX), x_random[:numpy_n[0]].cpu().numpy()), repeat=1)
        # accuracy on the references' queries
        n_cmp = max(numpy_n)
        with torch.no_grad():
            fast_vals = bound(x_all[:max(naive_n)]).cpu()
            naive_vals = naive_torch(mix, x_all[:max(naive_n)]).cpu()
        numpy_vals = numpy_loop(*np_parts, np.asarray(IDX), x_all[:n_cmp].cpu().numpy())
        err_numpy = float(np.abs(fast_vals[:n_cmp].numpy() - numpy_vals).max())
        with torch.no_grad():
            random_ref = naive_torch(random_mix, x_random[:naive_n[0]])
            err_random = float(((random_bound(x_random[:naive_n[0]]) - random_ref) / random_ref).abs().max())
            plain = random_plain(x_random)
            err_compressed = float(((random_bound(x_random) - plain) / plain).abs().max())
            lowrank_ref = naive_torch(lowrank_mix, x_lowrank[:naive_n[0]])
            err_lowrank = float(((lowrank_bound(x_lowrank[:naive_n[0]]) - lowrank_ref) / lowrank_ref).abs().max())
        err_naive = float((fast_vals - naive_vals).abs().max())
        grad_fast = with_grad(bound, x_all[:naive_n[0]])
        grad_naive = with_grad(lambda z: naive_torch(mix, z), x_all[:naive_n[0]])
        err_grad = float((grad_fast - grad_naive).abs().max() / grad_naive.abs().max())

    rate = {m: {n: n / t for n, t in ts.items()} for m, ts in times.items()}
    ref_rate = {m: max(r.values()) for m, r in rate.items() if r}
    ref_n = 10_000 if 10_000 in rate["fast"] else max(rate["fast"])
    fast_rate, fast_grad_rate = rate["fast"][ref_n], rate["fast + grad"][ref_n]
    random_rate, random_grad_rate = rate["fast, random SPD"][ref_n], rate["fast + grad, random SPD"][ref_n]
    general = [n for n in fast_n if n >= 1000]
    general_rates = {name: min(rate[name][n] for n in general) if general else float("nan")
                     for name in ("fast, random SPD", "fast, low-rank + ridge")}
    speedup = [rate["fast, random SPD"][n] / rate["fast, random SPD, uncompressed"][n] for n in fast_n]
    rows = [[m, n, t * 1e3, n / t, fast_rate / (n / t) if not m.startswith("fast") else ""]
            for m, ts in times.items() for n, t in ts.items()]
    table = markdown_table(["method", "queries", "time (ms)", "queries/s", f"fast rate at {ref_n} / this rate"], rows)
    ratio_numpy, ratio_naive = fast_rate / ref_rate["numpy loop"], fast_rate / ref_rate["naive torch"]
    met_rate, met_ratio = fast_rate >= 1e5, ratio_numpy >= 50
    body = [
        f"K = {K}, d = {D}, conditioning on {len(IDX)} input dims (d_o = {D - len(IDX)}), α = {ALPHA}, "
        f"device {args.device}, {args.threads} thread(s); best of 3 runs (slow references: 1 run); "
        f"1-minute load average {load_start:.1f} at the start and {os.getloadavg()[0]:.1f} at the end "
        f"(the machine is shared: rates scale with the free CPU). "
        f"Fast path set-up (once per model): {setup * 1e3:.1f} ms.",
        "", table, "",
        f"At {ref_n} queries the fast path runs {fast_rate:.3g} queries/s ({fast_grad_rate:.3g} with gradients), "
        f"{ratio_numpy:.0f}× the numpy loop's best rate ({ref_rate['numpy loop']:.3g}/s) and "
        f"{ratio_naive:.0f}× naive torch ({ref_rate['naive torch']:.3g}/s).",
        f"The BGMM-like model's Schur complements share their prior part, so most generalised "
        f"eigenvalues of a pair coincide and are merged ({bound.pairs.n_values} distinct values "
        f"of {D - len(IDX)}). Without that structure (random SPD scales) the fast path runs "
        f"{random_rate:.3g} queries/s ({random_grad_rate:.3g} with gradients), "
        f"{random_rate / numpy_random_rate:.0f}× the numpy loop on that model ({numpy_random_rate:.3g}/s "
        f"over {numpy_n[0]} queries). There each pair's two sums over the d_o eigenvalues, functions "
        f"of one scalar per query (the scale ratio), are compressed once per model to "
        f"{random_bound.pairs.n_values} poles (validated to {random_bound.pairs.rational_error:.1g} "
        f"relative to the sums of absolute terms; set-up {random_setup * 1e3:.0f} ms): "
        f"{min(speedup):.2g}–{max(speedup):.2g}× the uncompressed sums in the same run. "
        f"The low-rank-plus-ridge model merges to {lowrank_bound.pairs.n_values} values per pair "
        f"(the directions both ridges share). Block size, chosen from the problem size: "
        f"{bound.block_size} (BGMM-like), {random_bound.block_size} (random SPD), "
        f"{random_plain.block_size} (uncompressed).",
        "",
        f"General models (random SPD, low-rank + ridge), slowest rate over {general[0] if general else '-'}–"
        f"{general[-1] if general else '-'} queries: "
        + ", ".join(f"{name[6:]} {r:.3g}/s" for name, r in general_rates.items())
        + f" — target ≥ 1e5 at every size: {'met' if min(general_rates.values()) >= 1e5 else 'NOT met'}.",
        "",
        f"Targets: ≥ 1e5 queries/s at 10,000 queries — {'met' if met_rate else 'NOT met'} "
        f"(random SPD: {'met' if random_rate >= 1e5 else 'NOT met'}); "
        f"≥ 50× the numpy loop — {'met' if met_ratio else 'NOT met'}.",
        "",
        f"Agreement: max |fast − numpy loop| = {err_numpy:.2g} over {n_cmp} queries, "
        f"max |fast − naive torch| = {err_naive:.2g} over {max(naive_n)} queries "
        f"(random SPD, compressed: {err_random:.2g} relative over {naive_n[0]}, {err_compressed:.2g} "
        f"relative to the uncompressed sums over {len(x_random)}; low-rank + ridge: {err_lowrank:.2g} "
        f"relative over {naive_n[0]}); gradients in x: "
        f"max relative difference to naive torch autograd {err_grad:.2g}.",
        "", "Time vs number of queries (log-log): `results/conditioning_entropy.png`. "
        f"Benchmark wall time {time.perf_counter() - start:.0f} s.",
    ]
    plot(times)
    write_result("conditioning_entropy", "Conditioning + epistemic entropy bound (benchmark 3)", "\n".join(body))


def plot(times: dict[str, dict[int, float]]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for (method, ts), marker in zip(times.items(), "os<>D^vxP*"):
        if ts:
            ax.loglog(list(ts), [t for t in ts.values()], marker=marker, label=method)
    ax.set_xlabel("number of queries")
    ax.set_ylabel("wall time (s)")
    ax.set_title(f"Epistemic entropy bound, K = {K}, d = {D}, 2-D input")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", fontsize=7, ncol=2)
    ax.set_ylim(top=100)
    fig.tight_layout()
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    fig.savefig(RESULTS_DIR / "conditioning_entropy.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
