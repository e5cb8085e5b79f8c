"""One runner per paper figure: repetitions -> ``figN.csv`` + ``figN.json`` + ``figN.png``.

``reproduce("fig4", out="results", quick=True)`` runs (or resumes) the repetitions in parallel,
writes one CSV row per (strategy, n_init, repetition, iteration), a JSON file with every setting
and the mean ± standard error per iteration, and the figure with mean ± standard-error bands.
"""

from __future__ import annotations

import csv
import math
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from .._io import atomic_write, save_figure
from .._plotting import CM, integer_ticks, legend
from .runner import Job, run_tasks, write_json
from .settings import FIGURE_NAMES, Settings, settings_for
from .world import run_repetition

__all__ = ["reproduce", "summarise", "result_rows", "write_csv", "plot_bands", "LABELS"]

LABELS = {
    "il_active": "IL active (Alg 1)",
    "il_random": "IL random goal",
    "il_min_likelihood": "IL min. likelihood",
    "il_sobol": "IL Sobol goals",
    "il_maximin": "IL maximin goals",
    "il_energy": "IL support points (energy)",
    "im_active": "IM active (Alg 2)",
    "im_random": "IM random",
    "choice": "active choice (Alg 3)",
    "choice_feedback": "active choice + goal feedback",
    "random_choice": "random choice p(IM)=0.36",
    "il_equal_demos": "IL, same #demos as choice",
    "random_demos": "random demos",
    "il_lookahead": "IL look-ahead (EER)",
    "il_gp_variance": "GP, max variance",
    "il_gp_nipv": "GP, integrated variance (qNIPV)",
}
#: task-cost metrics: the paper's 5 × 5 grid, its interior grid, the held-out random goals
COST_METRICS = {
    "task_cost": "",
    "task_cost_interior": " (interior grid)",
    "task_cost_heldout": " (held-out random goals)",
}
_SCALARS = (
    "iteration",
    "n_demos",
    "n_trials",
    "modality",
    "value",
    *COST_METRICS,
    "margin",
    "expected_entropy",
)


def result_rows(results: list[dict]) -> list[dict]:
    """Flatten repetition results (``strategy``, ``n_init``, ``rep``, ``seed``, ``records``) into
    CSV rows of scalars, one per record; queries and outcomes as ``query_j`` / ``outcome_j``."""
    rows = []
    for res in results:
        for rec in res["records"]:
            row = {
                "strategy": res["strategy"],
                "n_init": res["n_init"],
                "rep": res["rep"],
                "seed": res["seed"],
            }
            row.update({k: rec.get(k) for k in _SCALARS})
            row.update({k: v for k, v in rec.items() if k.startswith("eer_")})
            for name in ("query", "outcome"):
                for j, v in enumerate(rec.get(name) or []):
                    row[f"{name}_{j}"] = v
            rows.append(row)
    return rows


def _equal_demo_rows(rows: list[dict]) -> list[dict]:
    """Fig 8's fair baseline: IL-only's cost at the number of demonstrations the choice had used.

    With ``eval_every > 1`` IL-only is measured at every ``eval_every``-th demo count only; a count
    in between takes the linear interpolation of the same repetition's neighbouring measurements
    (``interpolated`` is then True), so that every measured iteration of the choice gets a value
    and the mean does not drop the repetitions whose count has the wrong parity.
    """
    il: dict = defaultdict(dict)
    for r in rows:
        if r["strategy"] == "il_active":
            il[(r["rep"], r["n_init"])][r["n_demos"]] = r
    out = []
    for r in rows:
        if r["strategy"] != "choice" or r.get("task_cost") is None:
            continue
        by_demos = il.get((r["rep"], r["n_init"]), {})
        src = by_demos.get(r["n_demos"])
        if src is not None and src.get("task_cost") is not None:
            out.append(
                {
                    **src,
                    "strategy": "il_equal_demos",
                    "iteration": r["iteration"],
                    "interpolated": False,
                }
            )
            continue
        row = _interpolated(by_demos, r["n_demos"])
        if row is not None:
            out.append(
                {
                    **row,
                    "strategy": "il_equal_demos",
                    "iteration": r["iteration"],
                    "interpolated": True,
                }
            )
    return out


def _interpolated(by_demos: dict, n_demos: int) -> dict | None:
    """Linear interpolation of the measured metrics of ``{n_demos: row}`` at ``n_demos`` (None outside)."""
    measured = sorted(n for n, row in by_demos.items() if row.get("task_cost") is not None)
    below, above = [n for n in measured if n < n_demos], [n for n in measured if n > n_demos]
    if not below or not above:
        return None
    lo, hi = by_demos[below[-1]], by_demos[above[0]]
    t = (n_demos - below[-1]) / (above[0] - below[-1])
    row = {k: v for k, v in lo.items() if k in ("rep", "seed", "n_init")}
    row["n_demos"] = n_demos
    for metric in COST_METRICS:
        if lo.get(metric) is not None and hi.get(metric) is not None:
            row[metric] = (1.0 - t) * float(lo[metric]) + t * float(hi[metric])
    return row


def summarise(rows: list[dict], metric: str = "task_cost") -> list[dict]:
    """Mean, standard error and count of ``metric`` per (strategy, n_init, iteration)."""
    groups: dict = defaultdict(list)
    for r in rows:
        if r.get(metric) is not None:
            groups[(r["strategy"], r["n_init"], r["iteration"])].append(float(r[metric]))
    out = []
    for (strategy, n_init, it), values in sorted(groups.items()):
        v = np.asarray(values)
        se = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else 0.0
        out.append(
            {
                "strategy": strategy,
                "n_init": n_init,
                "iteration": it,
                "metric": metric,
                "mean": float(v.mean()),
                "se": se,
                "n": len(v),
            }
        )
    return out


def _modality_share(rows: list[dict]) -> list[dict]:
    """Fig 7: fraction of repetitions choosing IM at each iteration of the active choice."""
    groups: dict = defaultdict(list)
    for r in rows:
        if r["strategy"] == "choice" and r["modality"] is not None:
            groups[r["iteration"]].append(r["modality"] != "imitation")
    return [
        {"iteration": it, "p_intrinsic": float(np.mean(v)), "n": len(v)}
        for it, v in sorted(groups.items())
    ]


def write_csv(path: Path, rows: list[dict]) -> None:
    """Write ``rows`` atomically as CSV, the columns in order of first appearance."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with atomic_write(path, newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)


# ----------------------------------------------------------------------------------------- plots

_TITLES = {
    "fig4": "Imitation: active goal choice (Alg 1) vs baselines",
    "fig5": "More demonstrations vs intrinsically-motivated trials",
    "fig8": "Active choice of modality (Alg 3) vs baselines",
}
_BAND = "shaded: mean ± 1 standard error"


def plot_bands(ax, summary: list[dict], log: bool = False) -> None:
    """Plot each (strategy, n_init) curve of ``summary`` (:func:`summarise`) on ``ax``: the mean
    task cost in cm with a band of ± 1 standard error; ``log`` for a log-scale y axis."""
    curves: dict = defaultdict(list)
    for s in summary:
        curves[(s["strategy"], s["n_init"])].append(s)
    for (strategy, _n_init), pts in curves.items():
        it = np.array([p["iteration"] for p in pts])
        mean = np.array([p["mean"] for p in pts]) * CM
        se = np.array([p["se"] for p in pts]) * CM
        (line,) = ax.plot(it, mean, marker="o", ms=3, label=f"{LABELS.get(strategy, strategy)}")
        ax.fill_between(it, mean - se, mean + se, color=line.get_color(), alpha=0.2, label=_BAND)
    ax.set_xlabel("iteration")
    ax.set_ylabel("task cost (cm)")
    integer_ticks(ax.xaxis)
    if log:
        from matplotlib.ticker import FuncFormatter

        ax.set_yscale("log")
        plain = FuncFormatter(lambda v, _: f"{v:g}")
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain)
    ax.grid(alpha=0.3)
    from matplotlib.patches import Patch

    legend(ax, extra=[Patch(color="0.5", alpha=0.3, label=_BAND)])


def _figure(settings: Settings, rows: list[dict], summary: list[dict], extra: dict):
    """The matplotlib figure of one experiment (lengths in cm; ``summary`` in metres)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = settings.figure
    if fig == "fig5":
        f, ax = plt.subplots(figsize=(6, 4.2), layout="constrained")
        last = max(s["iteration"] for s in summary)
        bars = [
            (
                f"{settings.n_init[0]} demos",
                [s for s in summary if s["strategy"] == "im_active" and s["iteration"] == 0],
            ),
            (
                f"{settings.n_init[0]} demos\n+ {settings.n_iterations} IM trials",
                [s for s in summary if s["strategy"] == "im_active" and s["iteration"] == last],
            ),
            (
                f"{settings.n_init[0] + settings.n_extra_demos} demos",
                [s for s in summary if s["strategy"] == "random_demos"],
            ),
        ]
        names = [b[0] for b in bars]
        means = [b[1][0]["mean"] * CM for b in bars]
        ses = [b[1][0]["se"] * CM for b in bars]
        ax.bar(names, means, color=["tab:grey", "tab:orange", "tab:blue"], label="mean task cost")
        ax.errorbar(
            names, means, yerr=ses, fmt="none", ecolor="k", capsize=4, label="± 1 standard error"
        )
        ax.set_xlabel("training data")
        ax.set_ylabel("task cost (cm)")
        ax.set_title(_TITLES[fig])
        legend(ax)
    elif fig == "fig6":
        f, axes = plt.subplots(
            1,
            len(settings.n_init),
            figsize=(5.5 * len(settings.n_init), 4.2),
            squeeze=False,
            layout="constrained",
        )
        for ax, n in zip(axes[0], settings.n_init):
            # linear axis: the curves span less than a decade, where a log axis has 1–2 labels
            plot_bands(ax, [s for s in summary if s["n_init"] == n])
            ax.set_title(f"Intrinsic motivation from {n} demonstrations")
    elif fig == "fig7":
        f, ax = plt.subplots(figsize=(6.5, 4), layout="constrained")
        share = extra["modality_share"]
        it = [s["iteration"] for s in share]
        im = [100 * s["p_intrinsic"] for s in share]
        ax.bar(it, im, color="tab:orange", label="intrinsic motivation (IM)")
        ax.bar(it, [100 - v for v in im], bottom=im, color="tab:blue", label="imitation (IL)")
        ax.set_xlabel("iteration")
        ax.set_ylabel("share of repetitions (%)")
        integer_ticks(ax.xaxis)
        ax.set_title(
            f"Modality chosen by Alg 3 (IM {extra['p_intrinsic_overall']:.0%} of the time)"
        )
        legend(ax, loc="lower right")
    elif fig == "fig3":
        panels = [r for r in rows if r["iteration"] in settings.panels]
        f, axes = plt.subplots(
            1, len(panels), figsize=(3.4 * len(panels), 3.6), squeeze=False, layout="constrained"
        )
        for ax, row in zip(axes[0], panels):
            _goal_panel(ax, extra["states"][row["iteration"]], row, settings)
        handles, labels = [], []
        for ax in axes[0]:
            for h, lab in zip(*ax.get_legend_handles_labels()):
                if lab not in labels:
                    handles.append(h)
                    labels.append(lab)
        f.legend(
            handles,
            labels,
            loc="outside lower center",
            ncols=2 if len(panels) < 4 else 4,
            fontsize=8,
        )
    else:
        f, ax = plt.subplots(figsize=(6.5, 4.5), layout="constrained")
        plot_bands(ax, summary)
        ax.set_title(_TITLES.get(fig, fig))
    f.suptitle(f"{fig}" + (" (quick sizes)" if settings.quick else ""))
    return f


def _plot(
    settings: Settings, rows: list[dict], summary: list[dict], extra: dict, path: Path
) -> None:
    import matplotlib.pyplot as plt

    f = _figure(settings, rows, summary, extra)
    save_figure(f, path, dpi=120)
    plt.close(f)


def _goal_panel(ax, state: dict, row: dict, settings: Settings) -> None:
    from matplotlib.patches import Ellipse, Rectangle

    from ..sim import GOAL_BOUNDS

    (x0, y0), (x1, y1) = (np.asarray(GOAL_BOUNDS) * CM).tolist()
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.9", zorder=0, label="goal space"))
    marg = state["goal_marginal"]
    for w, loc, scale in zip(marg["weights"], marg["loc"], marg["scale"]):
        vals, vecs = np.linalg.eigh(np.asarray(scale))
        angle = math.degrees(math.atan2(vecs[1, 1], vecs[0, 1]))
        width, height = 4 * np.sqrt(np.maximum(vals[::-1], 0)) * CM
        ax.add_patch(
            Ellipse(
                np.asarray(loc) * CM,
                width,
                height,
                angle=angle,
                alpha=0.15 + 0.5 * w,
                color="tab:blue",
                label="goal mixture: 2σ ellipses (opacity = weight)",
            )
        )
    goals = np.asarray(state["demo_goals"]) * CM
    ax.scatter(
        goals[:-1, 0], goals[:-1, 1], marker="*", color="0.4", s=40, label="demonstrated goals"
    )
    if row.get("query_0") is not None:
        ax.scatter(
            [row["query_0"] * CM],
            [row["query_1"] * CM],
            marker="*",
            color="tab:orange",
            s=120,
            label="goal chosen at this iteration",
        )
    ax.set_xlim(x0 - 20, x1 + 20)
    ax.set_ylim(y0 - 40, y1 + 40)
    ax.set_aspect("equal")
    ax.set_title(f"iteration {row['iteration']}")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")


# ----------------------------------------------------------------------------------------- driver


def _tasks(settings: Settings, out: Path) -> list[Job]:
    return [
        Job(
            run_repetition,
            dict(settings=settings.repetition_settings(s), strategy=s, n_init=n, rep=r),
            out / "runs" / settings.run_key(s, n) / f"rep_{r:03d}.json",
        )
        for s in settings.strategies
        for n in settings.n_init
        for r in range(settings.n_reps)
    ]


def _claims(settings: Settings, summary: list[dict]) -> dict:
    """Ratios of mean task cost that the paper states (docs/reproduction.md), at the iterations it
    quotes."""
    mean = {(s["strategy"], s["n_init"], s["iteration"], s["metric"]): s["mean"] for s in summary}
    pairs = {
        "fig4": [
            ("il_active", "il_random"),
            ("il_active", "il_min_likelihood"),
            ("il_lookahead", "il_active"),
            ("il_lookahead", "il_random"),
            ("il_gp_variance", "il_active"),
            ("il_gp_nipv", "il_active"),
        ],
        "fig6": [("im_active", "im_random")],
        "fig8": [
            ("choice", "random_choice"),
            ("choice", "il_active"),
            ("choice", "il_equal_demos"),
            ("choice", "im_active"),
        ],
    }.get(settings.figure, [])
    out = {}
    for metric, suffix in COST_METRICS.items():
        for a, b in pairs:
            for n in settings.n_init:
                for it in sorted({k[2] for k in mean}):
                    num, den = mean.get((a, n, it, metric)), mean.get((b, n, it, metric))
                    if num is not None and den:
                        out[f"{a}/{b} n_init={n} iteration={it}{suffix}"] = num / den
    return out


def _plot_database_figure(figure: str, out: Path, quick: bool) -> dict:
    from .. import sim
    from ..sim.panda import figures as sim_figures

    db = sim.load_database("small" if quick else "full")
    path = out / f"{figure}.png"
    getattr(sim_figures, f"plot_{figure}")(db, path)
    write_json(
        out / f"{figure}.json",
        {"figure": figure, "database": "small" if quick else "full", "quick": quick},
    )
    return {"png": str(path)}


def reproduce(
    figure: str,
    out: str | Path = "results",
    quick: bool = False,
    reps: int | None = None,
    jobs: int = 1,
    optimizer: str | None = None,
    backend: str = "joblib",
    stop_after: int | None = None,
    progress: bool = True,
    **overrides,
) -> dict:
    """Run (or resume) one figure's experiment and write ``figure``.csv/.json/.png under ``out``.

    Parameters
    ----------
    figure:
        ``"fig1"`` … ``"fig8"`` (fig1/fig2 only plot the database).
    out:
        Output folder (checkpoints go to ``out/runs``).
    quick:
        Tiny sizes (small database, 2 repetitions, 2–3 iterations) for CI and smoke tests.
    reps, optimizer, **overrides:
        Override the paper's settings (see ``Settings``).
    jobs, backend:
        Worker processes; ``"joblib"`` or ``"ray"``.
    stop_after:
        Stop after this many new repetitions (an interruption, for testing resumption).

    Returns
    -------
    dict with the output paths and the JSON summary.
    """
    if figure not in FIGURE_NAMES:
        raise ValueError(f"figure must be one of {', '.join(FIGURE_NAMES)}; got {figure!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if figure in ("fig1", "fig2"):
        return _plot_database_figure(figure, out, quick)
    settings = settings_for(figure, quick, n_reps=reps, optimizer=optimizer, **overrides)
    results = run_tasks(
        _tasks(settings, out),
        jobs=jobs,
        backend=backend,
        desc=figure,
        stop_after=stop_after,
        progress=progress,
    )
    rows = result_rows(results)
    if settings.figure == "fig8":
        rows += _equal_demo_rows(rows)
    summary = [s for metric in COST_METRICS for s in summarise(rows, metric)]
    extra: dict = {}
    if figure == "fig7":
        extra["modality_share"] = _modality_share(rows)
        chosen = [r for r in rows if r["strategy"] == "choice" and r["modality"] is not None]
        extra["p_intrinsic_overall"] = float(
            np.mean([r["modality"] != "imitation" for r in chosen])
        )
        extra["median_abs_margin"] = float(np.median([abs(r["margin"]) for r in chosen]))
    if figure == "fig3":
        extra["states"] = {
            rec["iteration"]: {
                "goal_marginal": rec["goal_marginal"],
                "demo_goals": rec["demo_goals"],
            }
            for rec in results[0]["records"]
        }
    versions = sorted({str(r.get("code_version")) for r in results})
    if len(versions) > 1:
        warnings.warn(
            f"{figure}: the checkpoints in {out / 'runs'} come from {len(versions)} code versions "
            f"({', '.join(versions)}); use a fresh --out folder for numbers from one version",
            RuntimeWarning,
            stacklevel=2,
        )
    payload = {
        "settings": settings.to_dict(),
        "code_versions": versions,
        "summary": summary,
        "claims": _claims(settings, summary),
        "seconds_per_repetition": float(np.mean([r["seconds"] for r in results])),
        "joint_limit_warnings": int(sum(r.get("joint_limit_warnings", 0) for r in results)),
        **extra,
    }
    write_csv(out / f"{figure}.csv", rows)
    write_json(out / f"{figure}.json", payload)
    _plot(
        settings,
        rows,
        [s for s in summary if s["metric"] == "task_cost"],
        extra,
        out / f"{figure}.png",
    )
    return {
        "csv": str(out / f"{figure}.csv"),
        "json": str(out / f"{figure}.json"),
        "png": str(out / f"{figure}.png"),
        **payload,
    }
