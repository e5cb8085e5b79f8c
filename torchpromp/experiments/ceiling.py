"""Does choosing the goals pay? The ceiling of goal selection, measured on held-out goals.

Paired repetitions of the imitation strategies — random goals, the space-filling designs
(scrambled Sobol, maximin; :class:`~torchpromp.active.DesignModality`), Alg 1 and the greedy
:class:`~torchpromp.active.OracleModality` — from the same initial demonstrations per repetition,
measured on held-out goals: Sobol points of the box that are not the oracle's candidates. The gap
``oracle - random`` is the most a one-step choice of goals can win on the task.

The cheap task is :func:`arm_task`, a planar two-link arm whose joint-space movement to a goal
(inverse kinematics) is a non-linear function of the goal; the simulated ones are
:func:`xarm_heldout_task` and :func:`panda_heldout_task`; any :class:`~torchpromp.Task` with a
demonstrator and a cost of held-out goals (``task_cost``) can be given instead. The model is the
library's default :class:`~torchpromp.BayesianProMP` (what :meth:`~torchpromp.Task.make_model`
builds: priors taken from the data, components chosen by BIC), or the paper's
(:data:`torchpromp.promp.PAPER_MODEL`) with ``paper_model=True`` / ``--paper-model``.

Examples
--------
``python -m torchpromp.experiments.ceiling --seed 0 --reps 20 --iterations 10 --out DIR``
(one core: ``OMP_NUM_THREADS=1``); ``--task xarm`` / ``--task panda`` for the simulated tasks,
``--paper-model`` for the paper's model; the runs behind docs/reproduction.md are listed there.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from .._validation import DEFAULT_DTYPE, check_int
from ..task import Task
from .figures import write_csv
from .stats import paired_difference, read_rows
from .task_runs import initial_demonstrations

__all__ = [
    "CEILING_STRATEGIES",
    "arm_task",
    "ceiling_figure",
    "ceiling_modality",
    "ceiling_table",
    "detectable_effect",
    "model_floor",
    "panda_heldout_task",
    "run_ceiling",
    "xarm_heldout_task",
]

#: Strategies of the ceiling experiment (the first is the baseline of the paired differences).
CEILING_STRATEGIES = ("random", "sobol", "maximin", "energy", "il_active", "oracle")

_LINKS = (1.0, 0.8)
_HOME = (0.3, 1.2)


def _forward(q: torch.Tensor) -> torch.Tensor:
    """End-effector position ``(..., 2)`` of joint angles ``q (..., 2)`` of the two-link arm."""
    l1, l2 = _LINKS
    a, b = q[..., 0], q[..., 0] + q[..., 1]
    return torch.stack([l1 * a.cos() + l2 * b.cos(), l1 * a.sin() + l2 * b.sin()], -1)


def _inverse(goal: torch.Tensor) -> torch.Tensor:
    """Elbow-up joint angles ``(2,)`` that put the end effector on ``goal (2,)``."""
    l1, l2 = _LINKS
    c2 = ((goal.square().sum() - l1**2 - l2**2) / (2 * l1 * l2)).clamp(-1.0, 1.0)
    q2 = torch.arccos(c2)
    q1 = torch.atan2(goal[1], goal[0]) - torch.atan2(l2 * q2.sin(), l1 + l2 * q2.cos())
    return torch.stack([q1, q2])


def arm_task(n_steps: int = 30, n_heldout: int = 64, heldout_seed: int = 7) -> Task:
    """A planar two-link arm (links 1.0 and 0.8) reaching goals of the box ``[0.4, 1.4] × [0, 1]``.

    Blocks ``joints`` (2 angles, the robot) and ``hand`` (the end effector's x, y); the goal is
    the hand at the last step. The demonstrator moves the joints from a fixed home posture to the
    elbow-up inverse kinematics of the goal along a smooth ramp, so the goal -> joint-movement map
    is non-linear (strongly so near full reach, 1.72 of 1.8). ``task_cost`` is the mean distance
    between where the model's MAP movement for a goal puts the hand (forward kinematics of its
    last joint angles) and the goal, over ``n_heldout`` scrambled Sobol goals of the box (seed
    ``heldout_seed``).
    """
    from ..active import sobol_goals

    n_steps = check_int(n_steps, "n_steps", 2)
    s = torch.linspace(0.0, 1.0, n_steps, dtype=DEFAULT_DTYPE)[:, None]
    ramp = s**2 * (3 - 2 * s)
    home = torch.tensor(_HOME, dtype=DEFAULT_DTYPE)
    box = torch.tensor([[0.4, 0.0], [1.4, 1.0]], dtype=DEFAULT_DTYPE)
    heldout = sobol_goals(
        box, check_int(n_heldout, "n_heldout", 1), check_int(heldout_seed, "heldout_seed")
    )

    def demonstrate(goal):
        joints = home + ramp * (_inverse(goal) - home)
        return torch.cat([joints, _forward(joints)], -1)

    def execute(joints):
        return torch.cat([joints, _forward(joints)], -1)

    task = Task(
        blocks={"joints": 2, "hand": 2},
        robot="joints",
        goal=("hand", (0, 1)),
        goal_bounds=box,
        n_steps=n_steps,
        demonstrate=demonstrate,
        execute=execute,
        name="two-link-arm",
    )

    def cost(model):
        movement = model.goal_policy(heldout, task)
        reached = _forward(movement[:, task.goal_time])
        return {"task_cost": float((reached - heldout).norm(dim=-1).mean())}

    return task.replace(cost=cost)


def ceiling_modality(task: Task, strategy: str, n_candidates: int = 25, candidate_seed: int = 1):
    """The ``"imitation"`` modality of ``strategy`` (a name of :data:`CEILING_STRATEGIES`) for ``task``.

    The oracle's candidates are ``n_candidates`` scrambled Sobol points (seed ``candidate_seed``)
    and its cost the task's ``task_cost``.
    """
    from ..active import DesignModality, OracleModality, make_modality

    if strategy == "random":
        return make_modality("imitation", task, "random")
    if strategy == "il_active":
        return make_modality("imitation", task, "active")
    if strategy in ("sobol", "maximin", "energy"):
        return DesignModality(task, strategy)
    if strategy == "oracle":
        return OracleModality(task, "task_cost", candidates=n_candidates, seed=candidate_seed)
    raise ValueError(
        f"strategy must be one of {', '.join(map(repr, CEILING_STRATEGIES))}; got {strategy!r}"
    )


def _model_options(paper_model: bool) -> dict:
    """Keywords of :class:`~torchpromp.BayesianProMP` beyond its defaults: the paper's, or none."""
    from ..promp import PAPER_MODEL

    return dict(PAPER_MODEL) if paper_model else {}


def _model_name(paper_model: bool) -> str:
    return "paper (PAPER_MODEL)" if paper_model else "library defaults"


def _differences(rows: list[dict], strategies: Sequence[str], iteration: int) -> dict:
    """Mean cost per strategy at ``iteration`` and each one's paired difference with the first."""
    cost = {
        s: [r["task_cost"] for r in rows if r["strategy"] == s and r["iteration"] == iteration]
        for s in strategies
    }
    base = strategies[0]
    base_mean = float(np.mean(cost[base]))
    out = {base: {"mean": base_mean}}
    for s in strategies[1:]:
        d = paired_difference(cost[s], cost[base])
        out[s] = {
            "mean": float(np.mean(cost[s])),
            "of": f"{s} - {base}",
            "estimate": d.estimate,
            "low": d.low,
            "high": d.high,
            "n": d.n,
            "relative": d.estimate / base_mean,
            "sd": float(np.std(np.subtract(cost[s], cost[base]), ddof=1)),
        }
    return out


def run_ceiling(
    task: Task | None = None,
    strategies: Sequence[str] = CEILING_STRATEGIES,
    reps: int = 10,
    n_iterations: int = 6,
    n_init: int = 3,
    seed: int = 0,
    n_basis: int = 10,
    n_candidates: int = 25,
    out: str | Path | None = None,
    evaluate_all: bool = True,
    paper_model: bool = False,
) -> dict:
    """Paired repetitions of ``strategies`` on ``task``; per-repetition costs and paired differences.

    Parameters
    ----------
    task:
        A :class:`~torchpromp.Task` with a demonstrator and a cost whose ``task_cost`` is measured
        on held-out goals (default :func:`arm_task`).
    strategies:
        Names of :data:`CEILING_STRATEGIES`; the first is the baseline of the differences.
    reps, n_iterations, n_init, seed:
        Repetitions; demonstrations added per repetition; initial (uniform random) demonstrations,
        the same for every strategy of a repetition; repetition ``r`` uses seed ``seed + r``.
    n_basis:
        RBFs per dimension of the model.
    n_candidates:
        The oracle's Sobol candidates.
    out:
        Folder of ``TASK_seedS.csv`` (``TASK`` the task's name; one row per repetition, strategy
        and iteration; rewritten after every repetition) and ``TASK_seedS.json`` (settings, the
        model included; per reported iteration — half-way and the last — each strategy's mean
        cost and its paired difference with the baseline; seconds); None: write nothing.
    evaluate_all:
        Measure the cost at every iteration; False: at iteration 0, half-way and the last only
        (for a task whose cost runs a simulator).
    paper_model:
        Fit the paper's model (:data:`torchpromp.promp.PAPER_MODEL`: its component rule and
        priors in squared data units) instead of the library's defaults (priors from the data,
        components by BIC; what :meth:`~torchpromp.Task.make_model` builds).

    Returns
    -------
    dict with ``rows``, ``differences`` (iteration -> strategy -> ``mean``, and for all but the
    baseline the paired ``estimate``, ``low``, ``high``, ``n``, ``sd`` and ``relative`` = estimate
    / baseline mean) and the paths written.
    """
    from ..active import learn

    task = arm_task() if task is None else task
    for s in strategies:
        if s not in CEILING_STRATEGIES:
            raise ValueError(
                f"strategies must be names of {', '.join(CEILING_STRATEGIES)}; got {s!r}"
            )
    reps, n_iterations = check_int(reps, "reps", 2), check_int(n_iterations, "n_iterations", 1)
    n_init, seed = check_int(n_init, "n_init", 2), check_int(seed, "seed")
    report_at = sorted({max(1, n_iterations // 2), n_iterations})
    started = time.perf_counter()
    paths = {}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        stem = f"{task.name}_seed{seed}"
        paths = {"csv": out / f"{stem}.csv", "json": out / f"{stem}.json"}
    rows = []
    for rep in range(reps):
        demos = initial_demonstrations(task, n_init, seed, rep)
        for strategy in strategies:
            modality = ceiling_modality(task, strategy, n_candidates)
            tic = time.perf_counter()
            result = learn(
                task,
                demos,
                "imitation",
                n_iterations,
                seed + rep,
                modalities={"imitation": modality},
                n_basis=n_basis,
                model_options=_model_options(paper_model),
                evaluate_at=None if evaluate_all else report_at,
            )
            seconds = time.perf_counter() - tic
            for rec in result.records:
                if "task_cost" not in rec:
                    continue
                query = rec.get("query") or [math.nan] * task.goal_size
                rows.append(
                    {
                        "seed": seed,
                        "rep": rep,
                        "strategy": strategy,
                        "iteration": rec["iteration"],
                        "n_demos": rec["n_demos"],
                        **{f"goal_{'xyz'[j] if j < 3 else j}": query[j] for j in range(len(query))},
                        "task_cost": rec["task_cost"],
                        "seconds": seconds,
                    }
                )
        if paths:  # the repetitions so far, so that a run stopped early keeps them
            write_csv(paths["csv"], rows)
    base = strategies[0]
    differences = {it: _differences(rows, strategies, it) for it in report_at}
    summary = {
        "settings": {
            "task": task.name,
            "strategies": list(strategies),
            "reps": reps,
            "n_iterations": n_iterations,
            "n_init": n_init,
            "seed": seed,
            "n_basis": n_basis,
            "model": _model_name(paper_model),
            "n_candidates": n_candidates,
        },
        "baseline_mean": {it: d[base]["mean"] for it, d in differences.items()},
        "differences": differences,
        "seconds": time.perf_counter() - started,
    }
    if paths:
        paths["json"].write_text(json.dumps(summary, indent=1) + "\n")
    return {"rows": rows, **summary, **paths}


def xarm_heldout_task(n_heldout: int = 16) -> Task:
    """The xArm reach (:func:`torchpromp.sim.xarm_reach_task`) with ``task_cost`` on held-out goals only.

    ``task_cost``: the mean final tool-to-goal distance (m) over ``n_heldout`` scrambled Sobol
    goals of the box (``torchpromp.sim.reach_cost(..., "sobol")``, torch's Sobol engine, seed 0:
    none of them is a candidate of the oracle, which draws scipy's Sobol points with seed 1).
    """
    from ..sim import reach_cost, xarm_reach_task
    from ..sim.xarm.task import shared_xarm_env

    task = xarm_reach_task(cost_grid=None)
    n_heldout = check_int(n_heldout, "n_heldout", 1)

    def cost(model):
        policy = lambda goals: model.goal_policy(goals, task)  # noqa: E731
        return {
            "task_cost": float(reach_cost(policy, "sobol", n_heldout, env=shared_xarm_env()).mean)
        }

    return task.replace(cost=cost)


def panda_heldout_task(n_heldout: int = 16, heldout_seed: int = 7) -> Task:
    """The Panda throw (:func:`torchpromp.sim.panda_throw_task`) with ``task_cost`` on held-out goals only.

    ``task_cost``: the mean distance (m) between where the can lands and the goal
    (:func:`torchpromp.sim.panda.cost.task_cost`), over ``n_heldout`` scrambled Sobol goals of
    the box (seed ``heldout_seed``; the oracle's candidates of :func:`ceiling_modality` are
    another seed's points), thrown serially in this process's environment. Demonstrations come
    from the small database (its nearest demonstration to the goal asked for).
    """
    from ..active import sobol_goals
    from ..sim import panda_throw_task
    from ..sim.panda.cost import task_cost
    from ..sim.parallel import shared_env

    task = panda_throw_task(cost_grid=None)
    heldout = sobol_goals(
        task.goal_bounds,
        check_int(n_heldout, "n_heldout", 1),
        check_int(heldout_seed, "heldout_seed"),
    )

    def cost(model):
        return {"task_cost": task_cost(model, goals=heldout, env=shared_env()).mean}

    return task.replace(cost=cost)


def model_floor(
    task: Task | None = None,
    n_demos: Sequence[int] = (8, 13, 30, 60),
    n_basis: Sequence[int] = (10, 20),
    n_components: Sequence[int | str | None] = (None, 1, 2, 8),
    reps: int = 5,
    seed: int = 0,
    paper_model: bool = False,
) -> list[dict]:
    """Held-out cost of models fitted to ``n`` uniform random demonstrations, per model size.

    What the model itself can reach: if the cost at the experiment's number of demonstrations is
    close to the cost with many more, no choice of goals can lower it much; if more basis
    functions or components lower it, the model's bias is what limits it. One row per
    (``n``, ``n_basis``, ``n_components``) with the mean ``task_cost`` over ``reps`` draws.
    ``n_components``: numbers of components or rules (``"bic"``, ``"paper"``); None is the
    model's own rule (``"paper"`` with ``paper_model``, else ``"bic"``). ``paper_model``: the
    paper's priors (:data:`torchpromp.promp.PAPER_MODEL`) instead of the library's defaults.
    """

    task = arm_task() if task is None else task
    rows = []
    for n in n_demos:
        for m in n_basis:
            for k in n_components:
                rule = ("paper" if paper_model else "bic") if k is None else k
                costs = []
                for rep in range(reps):
                    demos = initial_demonstrations(task, n, seed + 1000, rep)
                    options = {**_model_options(paper_model), "n_components": rule}
                    model = task.make_model(m, seed + rep, **options).fit(demos)
                    costs.append(task.run_cost(model)["task_cost"])
                rows.append(
                    {
                        "n_demos": n,
                        "n_basis": m,
                        "n_components": rule,
                        "model": _model_name(paper_model),
                        "task_cost": float(np.mean(costs)),
                        "reps": reps,
                    }
                )
    return rows


def detectable_effect(sd: float, n: int, level: float = 0.95, power: float = 0.8) -> float:
    """Smallest mean paired difference that ``n`` repetitions of paired SD ``sd`` detect with ``power``.

    ``(t_{n-1, (1+level)/2} + t_{n-1, power}) · sd / sqrt(n)`` (the two-sided paired t-test's
    normal-shift approximation).
    """
    from scipy.stats import t as student_t

    n = check_int(n, "n", 2)
    return float(
        (student_t.ppf(0.5 + level / 2, n - 1) + student_t.ppf(power, n - 1)) * sd / math.sqrt(n)
    )


_PAIRS = (
    ("oracle", "random"),
    ("maximin", "random"),
    ("sobol", "random"),
    ("il_active", "random"),
    ("maximin", "il_active"),
    ("sobol", "il_active"),
    ("oracle", "maximin"),
)


def _verdict(intervals: Sequence) -> str:
    below = [i.high < 0 for i in intervals]
    above = [i.low > 0 for i in intervals]
    every = (
        ""
        if len(intervals) == 1
        else (" in both samples" if len(intervals) == 2 else " in every sample")
    )
    if all(below):
        return "lower" + every
    if all(above):
        return "higher" + every
    if any(below) or any(above):
        return f"partly ({sum(below) + sum(above)} of {len(intervals)} samples)"
    return "no difference resolved"


def _per_rep(rows: Sequence[dict], strategy: str, iteration: int) -> dict:
    """Repetition -> held-out cost of ``strategy`` at ``iteration``."""
    return {
        r["rep"]: r["task_cost"]
        for r in rows
        if r["strategy"] == strategy and r["iteration"] == iteration
    }


def _paired_at(rows: Sequence[dict], a: str, b: str, iteration: int):
    """``(paired difference a - b, b's mean)`` over the repetitions both ran at ``iteration``;
    None where they share fewer than 2."""
    x, y = _per_rep(rows, a, iteration), _per_rep(rows, b, iteration)
    reps = sorted(set(x) & set(y))
    if len(reps) < 2:
        return None
    d = paired_difference([x[r] for r in reps], [y[r] for r in reps])
    return d, float(np.mean([y[r] for r in reps]))


def _sample_rows(path: str | Path) -> list[dict]:
    """Rows of one sample: a CSV of :func:`run_ceiling`, or several joined with ``","`` (runs of
    other strategies on the same seeds and repetitions; a row that two files share must agree to
    1e-9 relative, and the first file's is kept)."""
    rows, seen = [], {}
    for part in str(path).split(","):
        for r in read_rows(part):
            key = (r.get("seed"), r["rep"], r["strategy"], r["iteration"])
            if key in seen:
                if not math.isclose(seen[key], r["task_cost"], rel_tol=1e-9, abs_tol=1e-12):
                    raise ValueError(
                        f"paths of one sample must agree where they overlap; {part} has task_cost "
                        f"{r['task_cost']!r} for (seed, rep, strategy, iteration) = {key}, "
                        f"another file {seen[key]!r}"
                    )
                continue
            seen[key] = r["task_cost"]
            rows.append(r)
    return rows


def ceiling_table(
    paths: Sequence[str | Path], iteration: int, pairs: Sequence[tuple[str, str]] = _PAIRS
) -> str:
    """Markdown table of the paired differences ``a - b`` at ``iteration``, one column per sample CSV.

    Each cell: the mean paired difference with its 95 % interval, in the task's cost units and
    as a share of ``b``'s mean, over the repetitions both strategies ran; the verdict says whether
    the interval lies below (or above) 0 in every sample. A last row per sample gives the
    smallest effect its repetitions detect (:func:`detectable_effect`, 80 % power) from the
    paired SD of ``maximin - random``. A path may join several CSVs of one sample with ``","``
    (say, a later run of another strategy with the same seed): their rows are pooled, and rows
    they share must agree (to 1e-9 relative: rounding of another version of the code).
    """
    samples = [_sample_rows(p) for p in paths]
    head = (
        "| difference | "
        + " | ".join(f"sample {Path(str(p).split(',')[0]).stem}" for p in paths)
        + " | verdict |"
    )
    lines = [head, "|" + "---|" * (len(paths) + 2)]

    for a, b in pairs:
        cells, intervals = [], []
        for rows in samples:
            paired = _paired_at(rows, a, b, iteration)
            if paired is None:
                raise ValueError(
                    f"paths: every sample must hold at least 2 repetitions of both {a!r} and "
                    f"{b!r} at iteration {iteration}"
                )
            d, base = paired
            cells.append(
                f"{d.estimate:+.4f} [{d.low:+.4f}, {d.high:+.4f}] ({d.estimate / base:+.0%}, n={d.n})"
            )
            intervals.append(d)
        lines.append(f"| {a} − {b} | " + " | ".join(cells) + f" | {_verdict(intervals)} |")
    means = []
    for rows in samples:
        parts = [
            f"{s} {np.mean(list(_per_rep(rows, s, iteration).values())):.4f}"
            for s in CEILING_STRATEGIES
            if _per_rep(rows, s, iteration)
        ]
        means.append(", ".join(parts))
    lines.append("| mean cost | " + " | ".join(means) + " | |")
    effects = []
    for rows in samples:
        x, y = _per_rep(rows, "maximin", iteration), _per_rep(rows, "random", iteration)
        reps = sorted(set(x) & set(y))
        sd = float(np.std([x[r] - y[r] for r in reps], ddof=1))
        effects.append(f"{detectable_effect(sd, len(reps)):.4f} (paired SD {sd:.4f})")
    lines.append("| detectable at 80 % power | " + " | ".join(effects) + " | |")
    return "\n".join(lines)


def ceiling_figure(
    panels: dict[str, tuple[Sequence[str | Path], int]],
    path: str | Path,
    strategies: Sequence[str] = ("sobol", "maximin", "energy", "il_active", "oracle"),
) -> Path:
    """One panel per task: each strategy's paired difference with random goals, as a share of
    random's mean cost, with its 95 % interval, one marker per sample.

    ``panels``: title -> (the sample paths, as :func:`ceiling_table` reads them; the iteration).
    Writes ``path`` (PNG) and returns it.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._plotting import legend

    fig, axes = plt.subplots(
        1, len(panels), figsize=(3.6 * len(panels), 3.6), sharey=True, squeeze=False
    )
    markers = ("o", "s", "^", "D")
    for ax, (title, (paths, iteration)) in zip(axes[0], panels.items()):
        for k, sample_path in enumerate(paths):
            rows = _sample_rows(sample_path)
            for x, strategy in enumerate(strategies):
                paired = _paired_at(rows, strategy, "random", iteration)
                if paired is None:
                    continue
                d, base = paired
                centre = 100 * d.estimate / base
                ax.errorbar(
                    x + 0.18 * (k - (len(paths) - 1) / 2),
                    centre,
                    yerr=[[centre - 100 * d.low / base], [100 * d.high / base - centre]],
                    fmt=markers[k % len(markers)],
                    color=f"C{k}",
                    capsize=2,
                    label=f"sample {k + 1}",
                )
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_xticks(range(len(strategies)))
        ax.set_xticklabels(
            [{"il_active": "Alg 1", "energy": "support\npoints"}.get(s, s) for s in strategies],
            fontsize=8,
        )
        ax.set_title(title, fontsize=9)
    axes[0][0].set_ylabel("held-out cost − random's (% of random's)")
    legend(axes[0][-1], loc="upper right")
    fig.suptitle("Does choosing the goals pay? Paired differences with 95 % intervals", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> None:
    """Command line: ``python -m torchpromp.experiments.ceiling --seed S --reps R --out DIR``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reps", type=int, default=10)
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--n-init", type=int, default=3)
    parser.add_argument("--n-basis", type=int, default=10)
    parser.add_argument(
        "--strategies",
        nargs="+",
        choices=CEILING_STRATEGIES,
        default=list(CEILING_STRATEGIES),
        help="strategies to run (the first is the baseline of the paired differences)",
    )
    parser.add_argument("--candidates", type=int, default=25)
    parser.add_argument(
        "--task",
        choices=("arm", "xarm", "panda"),
        default="arm",
        help="the two-link arm; the xArm reach or the Panda throw with 16 held-out Sobol goals",
    )
    parser.add_argument(
        "--paper-model",
        action="store_true",
        help="fit the paper's model (PAPER_MODEL) instead of the library's defaults",
    )
    parser.add_argument(
        "--floor", action="store_true", help="also write the model floor (TASK_floor.json)"
    )
    parser.add_argument("--out", default="results/ceiling")
    parser.add_argument(
        "--table",
        nargs="+",
        metavar="CSV[,CSV...]",
        help="print the paired-difference table of these sample CSVs at --iterations (a sample's "
        "runs of other strategies joined with ','); run nothing",
    )
    args = parser.parse_args(argv)
    if args.table:
        print(ceiling_table(args.table, args.iterations))
        return
    torch.set_num_threads(1)
    task = {"arm": arm_task, "xarm": xarm_heldout_task, "panda": panda_heldout_task}[args.task]()
    result = run_ceiling(
        task,
        strategies=args.strategies,
        reps=args.reps,
        n_iterations=args.iterations,
        n_init=args.n_init,
        seed=args.seed,
        n_basis=args.n_basis,
        n_candidates=args.candidates,
        out=args.out,
        evaluate_all=args.task == "arm",
        paper_model=args.paper_model,
    )
    print(json.dumps({k: result[k] for k in ("baseline_mean", "differences", "seconds")}, indent=1))
    if args.floor:
        floor = model_floor(task, seed=args.seed, paper_model=args.paper_model)
        Path(args.out, f"{task.name}_floor.json").write_text(json.dumps(floor, indent=1) + "\n")
        print(json.dumps(floor, indent=1))


if __name__ == "__main__":
    main()
