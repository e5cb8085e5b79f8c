"""Benchmark 1: acquisition optimisers — objective value reached and wall time (issue 6).

For each of ``--seeds`` problems, every method maximises the same objective over the same box:
batched multi-start projected Newton ascent (the default), batched multi-start projected gradient
ascent, BoTorch ``optimize_acqf``, hyperopt TPE with 100 evaluations (the paper's reference),
BoTorch GP-based Bayesian optimisation and random search with 1000 points. The
best-known maximum of a problem is the larger of a dense-grid maximum and every method's value.
Reported per method: median gap to it, fraction within 1e-3, median wall time and the median
per-problem ratio of wall time to TPE's. A value-vs-evaluations plot goes to
``benchmarks/results/acquisition.png``.

Objectives come from a factory ``seed -> Problem`` chosen by ``--objective``: ``standin`` mimics the
paper's epistemic-entropy objectives in closed form (docs/design_choices.md, "Boundary maxima"); ``alg1`` and ``alg2`` are the real
Alg 1 / Alg 2 objectives of BayesianProMP models fitted on 2–10 random demonstrations of the
simulator's small database (one model per seed); ``alg1_xarm`` is Alg 1 over the 3-D goal box of
the xArm reaching task (models fitted on 2–10 random demonstrations of its small database).

Run: ``python benchmarks/acquisition.py [--objective standin|alg1|alg2|alg1_xarm] [--seeds 20]
[--device cpu]``.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from typing import Callable, NamedTuple

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from _common import RESULTS_DIR, best_time, markdown_table, write_result
from torchpromp import optim

WITHIN = 1e-3


class Problem(NamedTuple):
    """An objective ``f: (n, q) -> (n,)`` (differentiable) and its box ``bounds (2, q)``."""

    f: Callable[[torch.Tensor], torch.Tensor]
    bounds: torch.Tensor


def standin_problem(
    seed: int, device: str = "cpu", n_components: int = 5, scale: float = 1.0, eps: float = 1e-6
) -> Problem:
    r"""A closed-form stand-in for the epistemic entropy lower bound over a 2-D goal box.

    With ``K`` Student-t components (centres ``m_k``, scales ``S_k``, dfs ``ν_k``, weights ``π_k``)
    and Mahalanobis distances ``δ_k(g)``, the conditional responsibilities are
    ``w_k(g) ∝ π_k t(g | m_k, S_k, ν_k)`` and, when the components barely overlap (docs/concepts.md, "Moment matching and entropy bounds"),
    ``H_lower ≈ Σ_k w_k(g) (c log(δ_k(g) + ε) + h_k) + H(w(g))`` — epistemic entropy grows away
    from the data (boundary maxima) and the responsibilities create several local maxima.
    ``c = scale`` (½ × output dimension), ``h_k`` random per-component offsets.
    """
    g = torch.Generator().manual_seed(seed)
    dtype = torch.float64

    def uniform(*shape: int) -> torch.Tensor:
        return torch.rand(*shape, generator=g, dtype=dtype)

    k = n_components
    lower = torch.tensor([0.35, -0.3], dtype=dtype)  # the benchmark's goal space (sim.GOAL_SPACE)
    upper = torch.tensor([1.5, 0.3], dtype=dtype)
    width = upper - lower
    loc = lower + (0.1 + 0.8 * uniform(k, 2)) * width
    std = (0.05 + 0.25 * uniform(k, 2)) * width
    angle = math.pi * uniform(k)
    cos, sin = angle.cos(), angle.sin()
    rotation = torch.stack([torch.stack([cos, -sin], -1), torch.stack([sin, cos], -1)], -2)
    scale_tril = torch.linalg.cholesky(rotation @ torch.diag_embed(std**2) @ rotation.mT)
    log_pi = torch.log(uniform(k) + 0.2)
    log_pi = log_pi - log_pi.logsumexp(0)
    df = 3 + 27 * uniform(k)
    offset = torch.randn(k, generator=g, dtype=dtype)
    log_norm = (
        torch.lgamma((df + 2) / 2)
        - torch.lgamma(df / 2)
        - torch.log(df * math.pi)
        - scale_tril.diagonal(dim1=-2, dim2=-1).log().sum(-1)
    )
    loc, scale_tril, log_pi, df, offset, log_norm = (
        t.to(device) for t in (loc, scale_tril, log_pi, df, offset, log_norm)
    )

    def f(x: torch.Tensor) -> torch.Tensor:
        z = torch.linalg.solve_triangular(
            scale_tril, (x[:, None, :] - loc).unsqueeze(-1), upper=False
        ).squeeze(-1)
        delta = (z * z).sum(-1)
        log_w = torch.log_softmax(log_pi + log_norm - (df + 2) / 2 * torch.log1p(delta / df), -1)
        w = log_w.exp()
        return (w * (scale * torch.log(delta + eps) + offset)).sum(-1) - (w * log_w).sum(-1)

    return Problem(f, torch.stack([lower, upper]).to(device))


def _fitted_model(seed: int, device: str):
    """A BayesianProMP fitted on 2–10 random demonstrations of the shipped small database — the
    models the paper's learning loops see in their first iterations."""
    from torchpromp import BayesianProMP, RBFBasis, sim
    from torchpromp.promp import PAPER_MODEL

    db = sim.load_database("small")
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 11))
    idx = rng.choice(len(db.goals), size=n, replace=False)
    trajs = torch.as_tensor(np.asarray(db.trajectories)[idx], dtype=torch.float64, device=device)
    return BayesianProMP(
        RBFBasis(30, sim.N_STEPS, device=device),
        blocks=sim.PANDA_BLOCKS,
        random_state=seed,
        **PAPER_MODEL,
    ).fit(trajs)


def alg1_problem(seed: int, device: str = "cpu") -> Problem:
    """Alg 1: epistemic entropy lower bound of p(w_robot | final can xy = g) over the goal box."""
    from torchpromp.active import ImitationObjective

    from torchpromp import sim

    objective = ImitationObjective(
        _fitted_model(seed, device), sim.panda_throw_task(None, None, None)
    )
    return Problem(objective, objective.bounds)


def alg2_problem(seed: int, device: str = "cpu") -> Problem:
    """Alg 2: H_lower(p_ep(w_obj | w_robot(z))) + β·c·log p(z) over the robot-weight PCA box."""
    from torchpromp.active import IntrinsicObjective

    from torchpromp import sim

    objective = IntrinsicObjective(
        _fitted_model(seed, device), task=sim.panda_throw_task(None, None, None)
    )
    return Problem(objective, objective.bounds)


def alg1_xarm_problem(seed: int, device: str = "cpu") -> Problem:
    """Alg 1 on the xArm reach: epistemic entropy lower bound of p(w_joints | final tool xyz = g)
    over the task's 3-D goal box, for a model fitted on 2–10 random demonstrations of its small
    database."""
    from torchpromp import sim
    from torchpromp.active import ImitationObjective
    from torchpromp.promp import PAPER_MODEL

    task = sim.xarm_reach_task(demonstrator=None, env=None, cost_grid=None)
    db = sim.load_xarm_database("small")
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(db), size=int(rng.integers(2, 11)), replace=False)
    trajs = torch.as_tensor(np.asarray(db.trajectories)[idx], dtype=torch.float64, device=device)
    model = task.make_model(
        random_state=seed, **PAPER_MODEL
    )  # the model benchmark 1 was measured on
    objective = ImitationObjective(model.fit(trajs), task)
    return Problem(objective, objective.bounds)


#: ``--objective`` name -> factory ``(seed, device) -> Problem``.
OBJECTIVES: dict[str, Callable[..., Problem]] = {
    "standin": standin_problem,
    "alg1": alg1_problem,
    "alg2": alg2_problem,
    "alg1_xarm": alg1_xarm_problem,
}

#: label -> (method, options)
METHODS: dict[str, tuple[str, dict]] = {
    "newton": ("newton", {}),
    "gradient": ("gradient", {}),
    "gradient, no pruning": ("gradient", {"prune": False}),
    "botorch": ("botorch", {}),
    "tpe-100": ("tpe", {"max_evals": 100}),
    "gp-bo": ("gp-bo", {}),
    "random-1000": ("random", {"n_samples": 1000, "batch_size": 100}),  # 10 calls: a curve
}
REFERENCE = "tpe-100"
#: the default method of ``optim.maximize``, whose target is ≤ 1/10 of the reference's time
DEFAULT = "newton"
#: methods too slow to time on every problem (a GP step costs ~0.2 s): run once, on the first
#: ``--gp-bo-problems`` problems only
SPARSE = ("gp-bo",)


def grid_maximum(problem: Problem, n: int, chunk: int = 65536) -> float:
    """Maximum of ``f`` on an ``n × … × n`` grid over the box (2-D or 3-D boxes)."""
    q = problem.bounds.shape[1]
    axes = [torch.linspace(0, 1, n, dtype=torch.float64, device=problem.bounds.device)] * q
    unit = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, q)
    with torch.no_grad():
        return max(
            float(problem.f(torch.lerp(problem.bounds[0], problem.bounds[1], part)).max())
            for part in unit.split(chunk)
        )


def run(
    objective: str, n_seeds: int, grid: int, repeat: int, device: str, n_sparse: int = 3
) -> dict:
    factory = OBJECTIVES[objective]
    records = {label: [] for label in METHODS}
    best_known = []
    for seed in range(n_seeds):
        problem = factory(seed, device=device)
        best = grid_maximum(problem, grid)
        for label, (method, options) in METHODS.items():
            if label in SPARSE and seed >= n_sparse:
                continue
            start = time.perf_counter()
            result = optim.maximize(problem.f, problem.bounds, method=method, seed=seed, **options)
            seconds = time.perf_counter() - start
            if label not in SPARSE:
                seconds = min(
                    seconds,
                    best_time(
                        lambda: optim.maximize(
                            problem.f, problem.bounds, method=method, seed=seed, **options
                        ),
                        repeat=repeat - 1,
                    ),
                )
            records[label].append((result, seconds))
            best = max(best, result.value)
        best_known.append(best)
    # a sparse method given no problems (--gp-bo-problems 0) has no row and no curve
    return {
        "records": {label: recs for label, recs in records.items() if recs},
        "best": np.array(best_known),
    }


def summarise(data: dict) -> tuple[str, dict]:
    records, best = data["records"], data["best"]
    ref_values = np.array([r.value for r, _ in records[REFERENCE]])
    ref_times = np.array([t for _, t in records[REFERENCE]])
    rows, stats = [], {}
    for label, recs in records.items():
        values = np.array([r.value for r, _ in recs])
        times = np.array([t for _, t in recs])
        n = len(recs)  # a sparse method ran on the first n problems only
        gaps = best[:n] - values
        stats[label] = {"times": times, "values": values}
        rows.append(
            [
                label,
                float(np.median(gaps)),
                float(gaps.max()),
                f"{int((gaps <= WITHIN).sum())}/{n}",
                f"{int((values >= ref_values[:n]).sum())}/{n}",
                float(np.median([r.n_evaluations for r, _ in recs])),
                float(np.median(times)) * 1e3,
                float(np.median(times / ref_times[:n])),
            ]
        )
    header = [
        "method",
        "median gap",
        "max gap",
        f"within {WITHIN:g}",
        f"≥ {REFERENCE} value",
        "median evaluations",
        "median time (ms)",
        f"time / {REFERENCE} (median)",
    ]
    return markdown_table(header, rows), stats


def time_to_reach_reference(data: dict, label: str = DEFAULT) -> np.ndarray:
    """Per problem: seconds until ``label`` first matched TPE's final value, over TPE's time."""
    out = []
    for (result, _), (ref, ref_time) in zip(data["records"][label], data["records"][REFERENCE]):
        hist = result.history
        reached = (hist.values >= ref.value).nonzero()
        out.append(float(hist.seconds[reached[0, 0]]) / ref_time if len(reached) else math.inf)
    return np.array(out)


def plot_curves(data: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = np.unique(np.logspace(0, 3.7, 200).astype(int))
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, recs in data["records"].items():
        gaps = []
        for (result, _), best in zip(recs, data["best"]):
            hist = result.history
            pos = np.searchsorted(hist.evaluations.numpy(), counts, side="right") - 1
            value = np.where(pos >= 0, hist.values.numpy()[np.maximum(pos, 0)], np.nan)
            gaps.append(np.maximum(best - value, 1e-10))
        gaps = np.array(gaps)
        # a finished run keeps its final value, up to the longest run of the method
        keep = ~np.isnan(gaps).any(0) & (counts <= max(r.n_evaluations for r, _ in recs))
        med = np.median(gaps[:, keep], 0)
        lo, hi = np.quantile(gaps[:, keep], [0.25, 0.75], axis=0)
        ax.plot(counts[keep], med, label=label, marker="." if keep.sum() < 20 else None)
        ax.fill_between(counts[keep], lo, hi, alpha=0.2)
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="objective evaluations",
        ylabel="gap to best-known maximum\n(median and IQR, floored at 1e-10)",
        title="Acquisition: value vs evaluations",
    )
    ax.axhline(WITHIN, color="gray", lw=0.8, ls=":")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--objective", choices=sorted(OBJECTIVES), default="standin")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument(
        "--grid",
        type=int,
        default=None,
        help="dense-grid points per dimension (default 1001; 201 for alg2, whose 210-D "
        "conditioning costs ~30 µs a point; 61 for the 3-D alg1_xarm)",
    )
    parser.add_argument("--repeat", type=int, default=3, help="timing repetitions (best of)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--gp-bo-problems",
        type=int,
        default=3,
        help="problems on which gp-bo runs (once, not best of --repeat)",
    )
    args = parser.parse_args()
    if args.grid is None:
        args.grid = {"alg2": 201, "alg1_xarm": 61}.get(args.objective, 1001)
    torch.set_num_threads(1)
    start, load_start = time.perf_counter(), os.getloadavg()[0]
    with threadpool_limits(1):
        data = run(
            args.objective, args.seeds, args.grid, args.repeat, args.device, args.gp_bo_problems
        )
    table, stats = summarise(data)
    reach = time_to_reach_reference(data)
    ratio = stats[DEFAULT]["times"] / stats[REFERENCE]["times"]
    reached = stats[DEFAULT]["values"] >= stats[REFERENCE]["values"]
    met = bool(reached.all() and np.median(ratio) <= 0.1)
    gradient_ratio = stats["gradient"]["times"] / stats[REFERENCE]["times"]
    # the same maximum as the first-order method (the previous default) on how many problems
    agree = np.abs(stats[DEFAULT]["values"] - stats["gradient"]["values"])
    pairs = list(zip(data["records"]["gradient"], data["records"]["gradient, no pruning"]))
    same = sum(a.value == b.value for (a, _), (b, _) in pairs)
    moved = max(abs(a.value - b.value) for (a, _), (b, _) in pairs)
    name = "acquisition" if args.objective == "standin" else f"acquisition_{args.objective}"
    png = RESULTS_DIR / f"{name}.png"
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    plot_curves(data, png)
    body = (
        f"Objective `{args.objective}`, {args.seeds} problems, device {args.device}, "
        f"dense grid {args.grid} per dimension; times are the best of {args.repeat} runs "
        f"({', '.join(SPARSE)}: one run, on the first {args.gp_bo_problems} problems only — "
        f"a GP step costs ~0.2 s; its ratios are over those problems). "
        f"Gap = best-known maximum (grid and all methods) − value reached.\n\n{table}\n\n"
        f"Target (the default, {DEFAULT}, reaches {REFERENCE}'s value in ≤ 1/10 of its time): "
        f"{'met' if met else 'NOT met'} — {DEFAULT} ≥ {REFERENCE} on {int(reached.sum())}/"
        f"{len(reached)} problems, full-run time ratio median {np.median(ratio):.3g} "
        f"(max {ratio.max():.3g}; gradient: median {np.median(gradient_ratio):.3g}); time until "
        f"{DEFAULT} first matched {REFERENCE}'s final value, over {REFERENCE}'s time: median "
        f"{np.median(reach):.3g} (max {reach.max():.3g}). {DEFAULT} and gradient end within "
        f"1e-9 of each other on {int((agree <= 1e-9).sum())}/{len(agree)} problems (largest "
        f"difference {agree.max():.2g}). "
        f"Pruning trailing restarts (gradient's default) left its maximum bit-identical on "
        f"{same}/{len(reached)} problems"
        + (f" and moved it by at most {moved:.2g} on the others" if same < len(pairs) else "")
        + ".\n\n"
        f"Value vs evaluations: `results/{png.name}`. Benchmark wall time "
        f"{time.perf_counter() - start:.0f} s; 1-minute load average {load_start:.1f} at the "
        f"start and {os.getloadavg()[0]:.1f} at the end on {os.cpu_count()} cores (the machine "
        f"is shared: absolute times are noisy, ratios are measured in the same run)."
    )
    write_result(
        name,
        f"Acquisition optimisers (benchmark 1, objective {args.objective})",
        body,
        command=f"python benchmarks/acquisition.py --objective {args.objective}",
    )


if __name__ == "__main__":
    main()
