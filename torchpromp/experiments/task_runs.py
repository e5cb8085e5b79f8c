"""Active vs baseline strategies on any :class:`~torchpromp.Task`: repetitions ->
``TASK.csv`` + ``TASK.json`` + ``TASK.png`` (what ``torchpromp run`` writes).

The task is a registered name or ``"module:function"`` of a factory (:mod:`torchpromp.tasks`).

Each repetition draws its initial goals uniformly over the task's goal box (seeded by the base
seed and the repetition), asks the task's demonstrator for them, and runs every strategy from
those same demonstrations with the same seed through :func:`torchpromp.active.learn`, so the
strategies are compared in pairs. A finished (repetition, strategy) is checkpointed in
``OUT/runs`` and reused when the run is resumed with the same settings.

Examples
--------
``run_task("xarm-reach", strategies=("il_active", "il_random"), reps=5, n_iterations=8)``
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .._io import save_figure
from .._progress import Progress
from .._validation import check_int
from ..tasks import make_task, run_name
from .figures import LABELS, plot_bands, result_rows, summarise, write_csv
from .runner import write_json
from .stats import paired_difference

__all__ = ["TASK_STRATEGIES", "initial_demonstrations", "run_task"]

TASK_STRATEGIES: dict[str, tuple[str, str | None, str | None]] = {
    "il_active": ("imitation", "imitation", "active"),
    "il_random": ("imitation", "imitation", "random"),
    "il_min_likelihood": ("imitation", "imitation", "min_likelihood"),
    "il_sobol": ("imitation", "imitation", "sobol"),
    "il_maximin": ("imitation", "imitation", "maximin"),
    "il_energy": ("imitation", "imitation", "energy"),
    "im_active": ("intrinsic", "intrinsic", "active"),
    "im_random": ("intrinsic", "intrinsic", "random"),
    "choice": ("active", None, None),
    "random_choice": ("random", None, None),
}
"""Strategy name (as in the figures) -> (``learn`` strategy, its one modality, that modality's
selection); ``None``: the modalities the task supports, chosen by Alg 3 or at random."""

_METRICS = ("task_cost", "task_cost_interior", "task_cost_sobol")


def initial_demonstrations(task, n_init: int, seed: int, rep: int) -> torch.Tensor:
    """The ``n_init`` demonstrations ``(n_init, T, D)`` a repetition starts from: goals drawn
    uniformly over the task's box by ``numpy.random.default_rng([seed, rep])``, demonstrated."""
    rng = np.random.default_rng([seed, rep])
    box = task.goal_bounds.numpy()
    goals = rng.uniform(box[0], box[1], size=(n_init, task.goal_size))
    return torch.stack([task.run_demonstrate(torch.from_numpy(g)) for g in goals])


def _learn(
    task,
    strategy: str,
    demos: torch.Tensor,
    n_iterations: int,
    seed: int,
    evaluate_every: int,
    callback: Callable[[dict], None],
) -> list[dict]:
    from ..active import DESIGNS, DesignModality, learn, make_modality

    learn_strategy, modality, selection = TASK_STRATEGIES[strategy]
    if selection in DESIGNS:
        modalities = {modality: DesignModality(task, selection)}
    else:
        modalities = (
            None if modality is None else {modality: make_modality(modality, task, selection)}
        )
    result = learn(
        task,
        demos,
        strategy=learn_strategy,
        n_iterations=n_iterations,
        seed=seed,
        modalities=modalities,
        evaluate_every=evaluate_every,
        callback=callback,
    )
    return result.records


def _final(rows: list[dict], strategies: Sequence[str], metric: str) -> dict | None:
    last = (
        max(r["iteration"] for r in rows if r.get(metric) is not None)
        if any(r.get(metric) is not None for r in rows)
        else None
    )
    if last is None:
        return None
    per = {
        s: {
            r["rep"]: float(r[metric])
            for r in rows
            if r["strategy"] == s and r["iteration"] == last and r.get(metric) is not None
        }
        for s in strategies
    }
    out: dict[str, Any] = {"iteration": last}
    for s, values in per.items():
        v = np.array(list(values.values()))
        out[s] = {
            "mean": float(v.mean()),
            "se": float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0,
            "n": int(v.size),
        }
    if len(strategies) >= 2:
        a, b = strategies[0], strategies[1]
        reps = sorted(set(per[a]) & set(per[b]))
        if len(reps) >= 2:
            interval = paired_difference([per[a][r] for r in reps], [per[b][r] for r in reps])
            out["paired_difference"] = {
                "of": f"{a} - {b}",
                "mean": interval.estimate,
                "low": interval.low,
                "high": interval.high,
                "n": interval.n,
                "level": interval.level,
            }
    return out


def _plot(rows: list[dict], metrics: list[str], title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 3.8), squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        plot_bands(ax, summarise(rows, metric))
        ax.set_title(metric.replace("_", " "))
        ax.set_xlabel("iteration")
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def run_task(
    task: str,
    strategies: Sequence[str] = ("il_active", "il_random"),
    reps: int = 5,
    n_iterations: int = 8,
    n_init: int = 2,
    seed: int = 0,
    out: str | Path = "results",
    evaluate_every: int = 1,
    progress: bool = True,
    task_options: dict | None = None,
) -> dict:
    """Run ``reps`` paired repetitions of each strategy on a task and write the results.

    Parameters
    ----------
    task:
        A registered task name (e.g. ``"xarm-reach"``, :func:`torchpromp.tasks.registered_tasks`)
        or ``"module:function"`` of a function returning a :class:`~torchpromp.Task` (the working
        directory importable); the output files are named after it (``module.function``).
    strategies:
        Keys of :data:`TASK_STRATEGIES`; the JSON reports the paired difference of the first two.
    reps, n_iterations, n_init, seed:
        Repetitions, learning iterations each, initial demonstrations each, base seed
        (repetition ``r`` learns with seed ``seed + r``).
    out:
        Folder of ``TASK.csv`` (one row per strategy, repetition and iteration), ``TASK.json``
        (settings, mean ± standard error per iteration, the final costs and their paired
        difference with a 95 % Student-t interval) and ``TASK.png``; checkpoints in ``out/runs``.
    evaluate_every:
        Measure the task cost every that many iterations (and at the last).
    progress:
        Show a progress bar over all iterations (plain lines when stderr is not a terminal).
    task_options:
        Keyword arguments of the task's factory.

    Returns
    -------
    dict with the paths (``csv``, ``json``, ``png``) and ``final`` (the final-cost summary).
    """
    for s in strategies:
        if s not in TASK_STRATEGIES:
            raise ValueError(f"strategies must be keys of {', '.join(TASK_STRATEGIES)}; got {s!r}")
    if not strategies:
        raise ValueError("strategies must name at least one strategy")
    reps, n_iterations = check_int(reps, "reps", 1), check_int(n_iterations, "n_iterations", 1)
    n_init, seed = check_int(n_init, "n_init", 2), check_int(seed, "seed")
    the_task = make_task(task, **dict(task_options or {}))
    name = run_name(task)
    out = Path(out)
    settings = {
        "task": task,
        "strategies": list(strategies),
        "reps": reps,
        "n_iterations": n_iterations,
        "n_init": n_init,
        "seed": seed,
        "evaluate_every": evaluate_every,
        "task_options": dict(task_options or {}),
    }
    started = time.perf_counter()
    with Progress(
        reps * len(strategies) * n_iterations,
        desc=f"{name} iterations",
        unit="iteration",
        disable=not progress,
    ) as bar:
        results = _run_units(the_task, name, settings, out, bar)
    return _report(results, settings, name, out, started)


def _run_units(the_task: Any, name: str, settings: dict, out: Path, bar: Progress) -> list[dict]:
    """The results of every (repetition, strategy) unit of :func:`run_task`'s ``settings``: read
    from its checkpoint in ``out/runs`` where that holds the same unit, else learnt and saved
    there; ``bar`` advances by one per iteration."""
    strategies, n_iterations, n_init = (
        settings["strategies"],
        settings["n_iterations"],
        settings["n_init"],
    )
    seed = settings["seed"]
    results = []
    for rep in range(settings["reps"]):
        demos = None
        for strategy in strategies:
            path = out / "runs" / f"{name}_{strategy}_rep{rep:03d}.json"
            unit = {
                **{k: v for k, v in settings.items() if k != "reps"},
                "strategy": strategy,
                "rep": rep,
            }  # more repetitions reuse the ones already run
            if path.exists():
                stored = json.loads(path.read_text())
                if stored.get("unit") == unit:
                    results.append(stored["result"])
                    bar.advance(n_iterations)
                    continue
            if demos is None:
                demos = initial_demonstrations(the_task, n_init, seed, rep)
            records = _learn(
                the_task,
                strategy,
                demos,
                n_iterations,
                seed + rep,
                settings["evaluate_every"],
                lambda record: bar.advance() if record["iteration"] > 0 else None,
            )
            result = {
                "strategy": strategy,
                "n_init": n_init,
                "rep": rep,
                "seed": seed + rep,
                "records": records,
            }
            write_json(path, {"unit": unit, "result": result})
            results.append(result)
    return results


def _report(results: list[dict], settings: dict, name: str, out: Path, started: float) -> dict:
    """Write :func:`run_task`'s ``out/NAME.csv``, ``.json`` (with the seconds since ``started``)
    and ``.png`` from its ``results``; returns their paths and the final-cost summary."""
    strategies = settings["strategies"]
    rows = result_rows(results)
    records = [
        rec for res in results for rec in res["records"]
    ]  # result_rows keeps the figures' scalars
    for row, rec in zip(rows, records):
        row.update({metric: rec.get(metric) for metric in _METRICS})
    metrics = [m for m in _METRICS if any(r.get(m) is not None for r in rows)]
    final = {m: _final(rows, list(strategies), m) for m in metrics}
    summary = [s for m in metrics for s in summarise(rows, m)]
    csv_path, json_path, png_path = out / f"{name}.csv", out / f"{name}.json", out / f"{name}.png"
    write_csv(csv_path, rows)
    write_json(
        json_path,
        {
            "settings": settings,
            "labels": {s: LABELS.get(s, s) for s in strategies},
            "summary": summary,
            "final": final,
            "seconds": time.perf_counter() - started,
        },
    )
    _plot(
        rows,
        metrics or ["task_cost"],
        f"{name}: {', '.join(strategies)} ({settings['reps']} repetitions)",
        png_path,
    )
    return {"csv": csv_path, "json": json_path, "png": png_path, "final": final}
