"""Benchmark 3: the epistemic entropy bound as users call it, set-up included (issues 2, 6 and 29).

A K = 5, d = 300 Student-t mixture conditioned on 2 input dims; the Kolchinsky–Tracey
(Bhattacharyya) lower bound of its moment-matched epistemic part at a batch of queries. Models:
``general`` (random SPD scales, no structure: the components are far apart in Chernoff
divergence, so the certified pair screen drops every pair term), ``BGMM-like`` (prior 0.01·I plus
the scatter of 8 smooth demonstrations per component: some pairs matter, their eigenvalues merge
to a few per pair) and ``overlapping`` (scales around one shared matrix, close means: every pair
matters and keeps 298 distinct generalised eigenvalues, compressed to a few poles once enough
queries have been asked). Timed as users call it, on a new mixture object each time (so the
per-model set-up, cached with the mixture, is included once):

- ``tp.entropy.epistemic_lower_bound(mix, idx, x)``: one call of n queries; five calls of 2,000
  (as an optimiser makes them); then 10 queries per call on the prepared (cached) model;
- an Alg 1 choice on the general model: prepare + ``tp.optim.maximize`` (default method) of the
  bound over the box of the goal inputs, no refit;
- whole acquisitions on a fitted ``BayesianProMP`` (the data of benchmark 4, 300-D weights):
  the fit, Alg 1's choice (``ImitationObjective`` + maximise), Alg 2's (``IntrinsicObjective`` +
  maximise) and Alg 3's (``choose_modality``: both proposals and their expected entropy
  reductions, refits included), one new fit per repetition;
- the prepared kernel's parts on the overlapping model (set-up, exact pair terms, pole
  compression, per-query cost with and without it) give the break-even query count of the
  compression;
- two threads against one with another process holding one core (a busy loop started by this
  script), with the bound's single-thread regions and without them (the previous behaviour).

Reference: one query at a time in numpy as gmr / pbdlib do it (``numpy loop``). Targets (issue
29, one thread): five calls of 2,000 and one call of 10,000 queries ≥ 1e5 queries/s set-up
included; the Alg 1 choice on the general model ≤ 50 ms; two threads with a core busy ≤ 1.5× one.
Writes ``benchmarks/results/conditioning_entropy.md``.

Run: ``python benchmarks/conditioning_entropy.py [--threads 1] [--quick]`` (``--threads 0``: all cores).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import subprocess
import sys
import time

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from _common import best_time, markdown_table, write_result
import torchpromp as tp
from torchpromp.distributions import StudentTMixture
from torchpromp.entropy import (
    EpistemicLowerBound,
    epistemic_lower_bound,
    naive_epistemic_lower_bound,
)

K, D, IDX, ALPHA = 5, 300, [298, 299], 0.5


def realistic_mixture(seed: int = 0, device: str = "cpu", n_demos: int = 8) -> StudentTMixture:
    """BGMM-predictive-like mixture: per component, 8 smooth 300-D demonstrations (20 shared smooth
    factors plus noise), scale ``(0.01 I + scatter) / n``, df ``n + 1``."""
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    t = torch.linspace(0, 1, D, dtype=f64)
    factors = torch.exp(
        -0.5 * ((t[:, None] - torch.linspace(0, 1, 20, dtype=f64)) / 0.05) ** 2
    )  # (D, 20)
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
    mix = StudentTMixture(
        weights / weights.sum(),
        torch.full((K,), n_demos + 1.0, dtype=f64),
        torch.stack(locs),
        torch.linalg.cholesky(torch.stack(scales)),
    )
    return (
        mix
        if device == "cpu"
        else StudentTMixture(
            mix.weights.to(device), mix.df.to(device), mix.loc.to(device), mix.scale_tril.to(device)
        )
    )


def random_spd_mixture(seed: int = 0, device: str = "cpu") -> StudentTMixture:
    """No shared structure: scales ``A Aᵀ / d + 0.1 I`` with Gaussian ``A``, df 9 (no generalised
    eigenvalues coincide, so the fast path does the full O(K² d_o) work per query)."""
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    a = torch.randn(K, D, D, generator=g, dtype=f64) / math.sqrt(D)
    scale = a @ a.mT + 0.1 * torch.eye(D, dtype=f64)
    weights = torch.rand(K, generator=g, dtype=f64) + 0.5
    return StudentTMixture(
        (weights / weights.sum()).to(device),
        torch.full((K,), 9.0, dtype=f64, device=device),
        torch.randn(K, D, generator=g, dtype=f64).to(device),
        torch.linalg.cholesky(scale).to(device),
    )


def lowrank_mixture(seed: int = 0, device: str = "cpu", rank: int = 40) -> StudentTMixture:
    """Different low-rank-plus-ridge scales ``A Aᵀ / rank + 0.01 I`` per component, df 9: a pair's
    generalised eigenvalues coincide only on the directions both ridges share."""
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    a = torch.randn(K, D, rank, generator=g, dtype=f64) / math.sqrt(rank)
    scale = a @ a.mT + 0.01 * torch.eye(D, dtype=f64)
    weights = torch.rand(K, generator=g, dtype=f64) + 0.5
    return StudentTMixture(
        (weights / weights.sum()).to(device),
        torch.full((K,), 9.0, dtype=f64, device=device),
        torch.randn(K, D, generator=g, dtype=f64).to(device),
        torch.linalg.cholesky(scale).to(device),
    )


def overlapping_mixture(seed: int = 0, device: str = "cpu") -> StudentTMixture:
    """Components that overlap: scales ``f_k B + 0.05 A_k A_kᵀ / d`` around one random SPD ``B``
    (``f_k`` in [0.8, 1.2]), means 0.2 ``B``-std apart, df 9. Every pair's Chernoff terms matter
    (none is screened out) and keep 298 distinct generalised eigenvalues (compressed to poles)."""
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    a = torch.randn(D, D, generator=g, dtype=f64) / math.sqrt(D)
    base = a @ a.T + 0.1 * torch.eye(D, dtype=f64)
    p = torch.randn(K, D, D, generator=g, dtype=f64) / math.sqrt(D)
    scale = (0.8 + 0.4 * torch.rand(K, 1, 1, generator=g, dtype=f64)) * base + 0.05 * (p @ p.mT)
    weights = torch.rand(K, generator=g, dtype=f64) + 0.5
    loc = 0.2 * torch.randn(K, D, generator=g, dtype=f64) @ torch.linalg.cholesky(base).T
    return StudentTMixture(
        (weights / weights.sum()).to(device),
        torch.full((K,), 9.0, dtype=f64, device=device),
        loc.to(device),
        torch.linalg.cholesky(scale).to(device),
    )


def queries(mix: StudentTMixture, n: int, seed: int = 1) -> torch.Tensor:
    """Uniform queries over the box spanned by the components' input means ± 3 input std."""
    g = torch.Generator().manual_seed(seed)
    centre, std = (
        mix.loc[:, IDX].cpu(),
        mix.scale[:, IDX, IDX].diagonal(dim1=-2, dim2=-1).sqrt().cpu(),
    )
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
            covs.append(
                max(delta, eps) / (df[k] + d_i - 2) * (scale[k][np.ix_(o, o)] - gain @ s_oi.T)
            )
            log_pi[k] = (
                np.log(weights[k])
                + math.lgamma((df[k] + d_i) / 2)
                - math.lgamma(df[k] / 2)
                - d_i / 2 * np.log(df[k] * np.pi)
                - 0.5 * np.linalg.slogdet(s_ii)[1]
                - (df[k] + d_i) / 2 * np.log1p(delta / df[k])
            )
        pi = np.exp(log_pi - np.logaddexp.reduce(log_pi))
        logdets = np.array([np.linalg.slogdet(c)[1] for c in covs])
        div = np.zeros((K, K))
        for i in range(K):
            for j in range(K):
                if i != j:
                    c_a = (1 - alpha) * covs[i] + alpha * covs[j]
                    diff = mus[i] - mus[j]
                    div[i, j] = 0.5 * alpha * (1 - alpha) * diff @ np.linalg.solve(
                        c_a, diff
                    ) + 0.5 * (
                        np.linalg.slogdet(c_a)[1] - (1 - alpha) * logdets[i] - alpha * logdets[j]
                    )
        entropy = 0.5 * (d_o * np.log(2 * np.pi * np.e) + logdets)
        out[q] = np.sum(pi * (entropy - np.log((pi[None, :] * np.exp(-div)).sum(1))))
    return out


def fresh(mix: StudentTMixture) -> StudentTMixture:
    """The same mixture as a new object (new tensors): its bound is prepared again."""
    return StudentTMixture(
        mix.weights.clone(), mix.df.clone(), mix.loc.clone(), mix.scale_tril.clone()
    )


def goal_box(mix: StudentTMixture) -> torch.Tensor:
    """``(2, 2)`` box of the input means ± 3 input std (where :func:`queries` draws)."""
    centre, std = mix.loc[:, IDX], mix.scale[:, IDX, IDX].diagonal(dim1=-2, dim2=-1).sqrt()
    return torch.stack([(centre - 3 * std).amin(0), (centre + 3 * std).amax(0)])


def once(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def best_fresh(fn, mix, repeat: int) -> float:
    """Best wall time of ``fn(m)`` over ``repeat`` new copies ``m`` of ``mix`` (set-up included)."""
    return min(once(lambda: fn(copy)) for copy in [fresh(mix) for _ in range(repeat)])


def current_call(m, x):
    """The functional call users make."""
    return epistemic_lower_bound(m, IDX, x, ALPHA)


def previous_call(m, x):
    """The functional call before the cache: a new bound per call, compressing its pair sums."""
    return EpistemicLowerBound(m, IDX, ALPHA, compress=True)(x)


def user_calls(mix, x, repeat: int) -> dict[str, tuple[float, float]]:
    """Wall times (s) of the functional bound as users call it, set-up included: now and as the
    previous functional call (prepared and compressed on every call), in the same run."""
    out = {}
    with torch.no_grad():
        for n in (10, 1_000, 10_000):
            out[f"one call of {n:,}"] = tuple(
                best_fresh(lambda m, n=n, f=f: f(m, x[:n]), mix, repeat)
                for f in (current_call, previous_call)
            )
        out["five calls of 2,000"] = tuple(
            best_fresh(lambda m, f=f: [f(m, xb) for xb in x[:10_000].split(2_000)], mix, repeat)
            for f in (current_call, previous_call)
        )
        prepared = fresh(mix)
        current_call(prepared, x[:10])
        out["10 queries, prepared (cached)"] = (
            best_time(lambda: current_call(prepared, x[:10]), repeat=3, number="auto"),
            best_time(lambda: previous_call(prepared, x[:10]), repeat=repeat),
        )
    return out


def kernel_parts(mix, x, repeat: int) -> dict[str, float]:
    """Set-up, pair preparation, compression and per-query times of the prepared kernel (s)."""
    with torch.no_grad():
        plain = EpistemicLowerBound(mix, IDX, compress=False)
        plain.pairs  # every pair's exact terms built now  # noqa: B018
        parts = {
            "set-up (components + pair screen)": best_time(
                lambda: EpistemicLowerBound(mix, IDX, compress=False), repeat=repeat
            ),
            "set-up + all pairs' exact terms": best_time(
                lambda: EpistemicLowerBound(mix, IDX, compress=False).pairs, repeat=repeat
            ),
            "set-up + all pairs' terms compressed": best_time(
                lambda: EpistemicLowerBound(mix, IDX, compress=True).pairs, repeat=repeat
            ),
        }
        compressed = EpistemicLowerBound(mix, IDX, compress=True)
        compressed.pairs  # noqa: B018
        parts["10,000 queries, exact sums"] = best_time(lambda: plain(x[:10_000]), repeat=repeat)
        parts["10,000 queries, compressed"] = best_time(
            lambda: compressed(x[:10_000]), repeat=repeat
        )
    return parts, compressed.pairs


def alg1_choice(mix) -> tuple[float, int]:
    """Prepare + maximise the bound over the goal box (default method); wall time, evaluations."""
    box, count = goal_box(mix), [0]

    def f(g):
        count[0] += g.shape[0]
        return epistemic_lower_bound(mix, IDX, g)

    return once(lambda: tp.optim.maximize(f, box)), count[0]


def acquisitions(repeat: int) -> tuple[dict[str, float], str]:
    """Best wall times (s) of a fit and of Alg 1 / 2 / 3 choices on it, one new fit per repetition."""
    from alg3_iteration import _NullExecutor, load_trajectories
    from torchpromp import active
    from torchpromp.basis import RBFBasis
    from torchpromp.promp import BayesianProMP

    trajs, source = load_trajectories(20, 0)
    basis = RBFBasis(n_basis=30, n_steps=trajs.shape[1])
    times: dict[str, list[float]] = {
        k: []
        for k in (
            "BGMM fit",
            "Alg 1 choice (prepare + maximise)",
            "Alg 2 choice (prepare + maximise)",
            "Alg 3 choice (proposals + EERs, refits included)",
        )
    }
    task = tp.sim.panda_throw_task(None, None, None).replace(n_steps=trajs.shape[1])
    for rep in range(repeat):
        start = time.perf_counter()
        model = BayesianProMP(basis, blocks=task.blocks, random_state=rep).fit(trajs)
        times["BGMM fit"].append(time.perf_counter() - start)
        for name, make in (
            ("Alg 1 choice (prepare + maximise)", lambda m: active.ImitationObjective(m, task)),
            (
                "Alg 2 choice (prepare + maximise)",
                lambda m: active.IntrinsicObjective(m, task=task),
            ),
        ):
            start = time.perf_counter()
            obj = make(model)
            tp.optim.maximize(obj, obj.bounds)
            times[name].append(time.perf_counter() - start)
        model = BayesianProMP(basis, blocks=task.blocks, random_state=rep).fit(
            trajs
        )  # a new fit: nothing prepared
        modalities = [
            active.ImitationModality(_NullExecutor(), task=task),
            active.IntrinsicModality(_NullExecutor(), task=task),
        ]
        start = time.perf_counter()
        active.choose_modality(
            modalities, model, torch.Generator().manual_seed(rep)
        )  # the task's 10 × 10 EE grid
        times["Alg 3 choice (proposals + EERs, refits included)"].append(
            time.perf_counter() - start
        )
    return {k: min(v) for k, v in times.items()}, source


def busy_core_ratios(mix, x, repeat: int) -> dict[tuple[str, str], tuple[float, float]]:
    """Best times (s) of a one-shot call of 2,000 queries and of an Alg 1 choice (gradients),
    set-up included, with 1 and 2 threads while a busy-loop process holds a core, with the
    bound's single-thread regions and without them."""
    from torchpromp.entropy import _pairs, epistemic

    regions = epistemic.one_thread
    work = {
        "one call of 2,000": lambda m: epistemic_lower_bound(m, IDX, x[:2_000]).detach(),
        "Alg 1 choice": alg1_choice,
    }
    out = {}
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    saved = torch.get_num_threads()
    try:
        time.sleep(0.5)
        for label, ctx in (
            ("single-thread regions", regions),
            ("without them (before)", contextlib.nullcontext),
        ):
            epistemic.one_thread = _pairs.one_thread = ctx
            for name, fn in work.items():
                best = {1: math.inf, 2: math.inf}
                for _ in range(repeat):
                    for n in (1, 2):
                        torch.set_num_threads(n)
                        best[n] = min(best[n], best_fresh(fn, mix, 1))
                out[label, name] = (best[1], best[2])
    finally:
        epistemic.one_thread = _pairs.one_thread = regions
        torch.set_num_threads(saved)
        busy.kill()
        busy.wait()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch threads (0: all cores)")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (smoke run)")
    parser.add_argument(
        "--no-acquisitions", action="store_true", help="skip the fitted-model acquisitions"
    )
    args = parser.parse_args()
    threads = args.threads or os.cpu_count()
    repeat = 1 if args.quick else 3
    start, load_start = time.perf_counter(), os.getloadavg()[0]
    torch.set_num_threads(threads)
    models = {
        "general": random_spd_mixture(),
        "BGMM-like": realistic_mixture(),
        "overlapping": overlapping_mixture(),
    }
    xs = {name: queries(mix, 10_000) for name, mix in models.items()}
    sections = []
    with threadpool_limits(threads):
        calls = {name: user_calls(mix, xs[name], repeat) for name, mix in models.items()}
        parts, pairs = kernel_parts(models["overlapping"], xs["overlapping"], repeat)
        alg1 = [alg1_choice(fresh(models["general"])) for _ in range(repeat)]
        acq, source = (None, "") if args.no_acquisitions else acquisitions(max(1, repeat - 1))
        gen = models["general"]
        np_parts = [t.detach().numpy() for t in (gen.weights, gen.df, gen.loc, gen.scale)]
        t_numpy = best_time(
            lambda: numpy_loop(*np_parts, np.asarray(IDX), xs["general"][:10].numpy()), repeat=1
        )
        with torch.no_grad():
            err_naive = float(
                (
                    (
                        epistemic_lower_bound(fresh(gen), IDX, xs["general"][:10])
                        - naive_epistemic_lower_bound(gen, IDX, xs["general"][:10])
                    ).abs()
                ).max()
            )
            ovl = models["overlapping"]
            err_overlapping = float(
                (
                    (
                        epistemic_lower_bound(fresh(ovl), IDX, xs["overlapping"][:10])
                        - naive_epistemic_lower_bound(ovl, IDX, xs["overlapping"][:10])
                    ).abs()
                ).max()
            )
            exact = EpistemicLowerBound(ovl, IDX, compress=False)(xs["overlapping"])
            compressed = EpistemicLowerBound(ovl, IDX, compress=True)(xs["overlapping"])
            err_compressed = float(((compressed - exact) / exact).abs().max())
            evaluated = {}
            for name, mix in models.items():
                bound = EpistemicLowerBound(mix, IDX)
                bound(xs[name])
                evaluated[name] = len(bound._terms[0])
    ratios = (
        busy_core_ratios(models["general"], xs["general"], repeat) if os.cpu_count() >= 2 else {}
    )

    sizes = {
        "one call of 10": 10,
        "one call of 1,000": 1_000,
        "one call of 10,000": 10_000,
        "five calls of 2,000": 10_000,
        "10 queries, prepared (cached)": 10,
    }
    rows = [
        [name, call, t * 1e3, sizes[call] / t, before * 1e3, before / t]
        + ([t_numpy / 10 * sizes[call] / t] if name == "general" else [""])
        for name, c in calls.items()
        for call, (t, before) in c.items()
    ]
    numpy_rate = 10 / t_numpy
    sections.append(
        markdown_table(
            [
                "model",
                "call (set-up included)",
                "wall time (ms)",
                "queries/s",
                "previous pattern: new bound + compression per call (ms)",
                "speed-up",
                "× numpy loop",
            ],
            rows,
        )
    )
    saving = (parts["10,000 queries, exact sums"] - parts["10,000 queries, compressed"]) / 10_000
    compress_cost = (
        parts["set-up + all pairs' terms compressed"] - parts["set-up + all pairs' exact terms"]
    )
    break_even = compress_cost / saving if saving > 0 else math.inf
    sections.append(
        markdown_table(
            ["prepared kernel, overlapping model", "wall time (ms)"],
            [[k, v * 1e3] for k, v in parts.items()],
        )
    )
    alg1_t, alg1_n = min(alg1)
    g = calls["general"]
    five, ten = 10_000 / g["five calls of 2,000"][0], 10_000 / g["one call of 10,000"][0]
    met = lambda ok: "met" if ok else "NOT met"  # noqa: E731
    text = [
        f"K = {K}, d = {D}, {len(IDX)} input dims (d_o = {D - len(IDX)}), α = {ALPHA}, cpu, {threads} thread(s); "
        f"best of {repeat} (each on a new mixture object, so its set-up is timed); 1-minute load average "
        f"{load_start:.1f} at the start and {os.getloadavg()[0]:.1f} at the end (the machine is shared with "
        "other jobs: absolute times are inflated and noisy, ratios within a run compare).",
        "",
        sections[0],
        "",
        "Previous pattern: what `epistemic_lower_bound` did before the cache, a new `EpistemicLowerBound` "
        "per call compressed at construction (run with today's kernels and threads, in the same process); "
        "the per-call set-up is what the cache removes from repeated calls.",
        "",
        "Pair screen: a pair's Chernoff terms are evaluated exactly (one generalised "
        "eigendecomposition per pair, on first need) only where a certified lower bound (one Cholesky "
        "factor per pair) cannot show that they move the bound by less than 2⁻⁵² in all "
        "(`torchpromp.entropy._screen`). Pairs evaluated over the 10,000 queries: "
        + ", ".join(f"{name} {n} of {K * (K - 1) // 2}" for name, n in evaluated.items())
        + f". Largest difference to the naive per-query path over 10 queries: general "
        f"{err_naive:.1g}, overlapping {err_overlapping:.1g} (absolute).",
        "",
        f"The overlapping model's pair sums are compressed to {pairs.n_values} poles (validated to "
        f"{pairs.rational_error:.1g} relative; over 10,000 queries the compressed and exact sums agree to "
        f"{err_compressed:.1g} relative). The functional call compresses once the mixture's bound has "
        f"been asked for `COMPRESS_AFTER` = {tp.entropy.epistemic.COMPRESS_AFTER:,} queries in all; "
        f"measured here, compressing every pair costs {compress_cost * 1e3:.0f} ms and saves "
        f"{saving * 1e6:.2g} µs per query: break-even {break_even:,.0f} queries.",
        "",
        sections[1],
        "",
        f"Alg 1 choice on the general model (prepare + `tp.optim.maximize` over the goal box, no refit): "
        f"{alg1_t * 1e3:.0f} ms, {alg1_n:,} bound evaluations.",
        "",
        f"Targets (issue 29, on one thread): five calls of 2,000 ≥ 1e5 queries/s: {five:.3g}/s — {met(five >= 1e5)}; "
        f"one call of 10,000 ≥ 1e5/s: {ten:.3g}/s — {met(ten >= 1e5)}; Alg 1 choice ≤ 50 ms: "
        f"{alg1_t * 1e3:.0f} ms — {met(alg1_t <= 0.05)}."
        + ("" if threads == 1 else " (This run is not on one thread.)"),
    ]
    if acq:
        text += [
            "",
            f"Acquisitions on a fitted `BayesianProMP` ({source}, 300-D weights, M = 30; EE over a "
            "10 × 10 goal grid; best of "
            f"{max(1, repeat - 1)}, a new fit each):",
            "",
            markdown_table(["step", "wall time (ms)"], [[k, v * 1e3] for k, v in acq.items()]),
        ]
    if ratios:
        rows = [
            [label, name, t1 * 1e3, t2 * 1e3, t2 / t1] for (label, name), (t1, t2) in ratios.items()
        ]
        worst = max(
            t2 / t1 for (label, _), (t1, t2) in ratios.items() if label == "single-thread regions"
        )
        text += [
            "",
            "On a new general mixture (set-up included), one thread against two while a busy-loop "
            "process started by this script holds one core, best of "
            f"{repeat} (the other jobs on the machine load it too); the Alg 1 choice differentiates the bound:",
            "",
            markdown_table(["bound", "call", "1 thread (ms)", "2 threads (ms)", "2 / 1"], rows),
            "",
            f"Target two threads ≤ 1.5× one with a core busy: {met(worst <= 1.5)} (worst {worst:.2f}×).",
        ]
    text += [
        "",
        f"numpy loop (per query, gmr / pbdlib style) on the general model: {numpy_rate:.3g} queries/s. "
        f"Benchmark wall time {time.perf_counter() - start:.0f} s.",
    ]
    name = "conditioning_entropy" if threads == 1 else f"conditioning_entropy_threads{threads}"
    write_result(
        name,
        f"Epistemic entropy bound as users call it (benchmark 3, {threads} thread(s))",
        "\n".join(text),
        command=f"python benchmarks/conditioning_entropy.py --threads {args.threads}",
    )


if __name__ == "__main__":
    main()
