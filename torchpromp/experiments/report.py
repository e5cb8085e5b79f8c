"""The claims table of the reproduction report, recomputed from per-repetition CSVs.

Each sample of repetition seeds is a folder written by ``torchpromp reproduce figN --seed S --out
DIR`` (``DIR/figN.csv``, one row per strategy, repetition and iteration). :func:`claims_table`
judges every claim of :data:`~torchpromp.experiments.stats.PAPER_CLAIMS` on every sample with its
fixed criterion and writes one Markdown table: per sample the estimate and its 95 % interval
(task-cost differences in centimetres), whether the criterion holds, and the verdict over all samples.

Examples
--------
``python -m torchpromp.experiments.report docs/figures/seed0 docs/figures/seed1 --out tables.md``
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

from .stats import (
    BEYOND_CLAIMS,
    PAPER_CLAIMS,
    Claim,
    ClaimResult,
    MissingData,
    evaluate_claim,
    identical_queries,
    read_rows,
    verdict,
)

__all__ = ["claims_table", "forest_plot", "identical_requests_table", "main"]

_METRICS = {
    "task_cost": "5 × 5 grid",
    "task_cost_interior": "interior grid",
    "task_cost_heldout": "held-out random goals",
}
_SINGLE = ("im_share",)  # statistics that do not depend on the task-cost grid


def _format(result: ClaimResult) -> str:
    iv = result.interval
    scale = 100.0 if result.claim.statistic == "difference" else 1.0  # differences in cm
    unit = " cm" if scale == 100.0 else ""
    mark = "✓" if result.holds else "✗"
    return (
        f"{iv.estimate * scale:+.2f}{unit} [{iv.low * scale:+.2f}, {iv.high * scale:+.2f}] {mark}"
    )


def _criterion(claim: Claim) -> str:
    if claim.kind == "better":
        return "CI < 0"
    if claim.kind == "on_par":
        return "CI within ±10 % of baseline"
    if claim.kind == "below":
        return f"CI < {claim.paper_value:g}"
    return f"CI ∋ {claim.paper_value:g}"


class _Samples:
    """Sample folders with their ``figN.csv`` rows read once, and claims judged on each."""

    def __init__(self, folders: Sequence[Path]) -> None:
        self.folders = list(folders)
        self._rows: dict = {}

    def rows(self, folder: Path, figure: str) -> list[dict] | None:
        """The rows of ``folder/figure.csv``, or None where the sample has no such file."""
        key = (folder, figure)
        if key not in self._rows:
            path = folder / f"{figure}.csv"
            self._rows[key] = read_rows(path) if path.is_file() else None
        return self._rows[key]

    def judge(self, claim: Claim, metric: str) -> list[ClaimResult | None]:
        """``claim`` on ``metric`` per folder; None where the sample did not measure it."""
        out: list[ClaimResult | None] = []
        for folder in self.folders:
            data = self.rows(folder, claim.figure)
            try:
                out.append(None if data is None else evaluate_claim(claim, data, metric))
            except MissingData:
                out.append(None)
        return out


def claims_table(samples: Sequence[str | Path], claims: Sequence[Claim] = PAPER_CLAIMS) -> str:
    """Markdown table of every claim judged on every sample folder (``figN.csv`` inside each).

    Claims whose figure has no CSV in a sample, or whose strategies, iteration or metric that
    sample did not measure, are left out of it (shown as "—") and do not count towards the
    verdict; an extra goal set (interior, held-out) that no sample measured gets no row.
    """
    folders = [Path(s) for s in samples]
    if not folders:
        raise ValueError("samples must name at least one folder of figN.csv files")
    missing = [str(f) for f in folders if not f.is_dir()]
    if missing:
        raise ValueError(
            f"samples must be folders written by `torchpromp reproduce --out`; not found: {missing}"
        )
    judged = _Samples(folders)
    header = ["claim", "grid", "criterion", *[f.name for f in folders], "verdict"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for claim in claims:
        metrics = ["task_cost"] if claim.statistic in _SINGLE else list(_METRICS)
        for metric in metrics:
            per_sample = judged.judge(claim, metric)
            results = [r for r in per_sample if r is not None]
            cells = ["—" if r is None else _format(r) for r in per_sample]
            if not results and metric != "task_cost":
                continue  # an extra goal set no sample measured
            grid = "—" if claim.statistic in _SINGLE else _METRICS[metric]
            outcome = verdict(results) if results else "not run"
            lines.append(
                f"| {claim.figure}: {claim.text} | {grid} | {_criterion(claim)} | "
                + " | ".join(cells)
                + f" | {outcome} |"
            )
    return "\n".join(lines) + "\n"


def forest_plot(
    samples: Sequence[str | Path], claims: Sequence[Claim], path: str | Path, title: str = ""
) -> Path:
    """One row per (claim, goal set): each sample's estimate with its 95 % interval, and the line the
    criterion compares with (0 for a paired difference in cm, the threshold of a ratio).

    Claims are drawn in three panels by statistic: paired differences (cm), ratios of mean costs,
    and values with a paper value (a share or a ratio to the start: the line is the paper's value,
    which the interval must contain). Only claims that some sample measured are drawn. Returns the
    path of the PNG.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    folders = [Path(s) for s in samples]
    judged = _Samples(folders)
    entries = []  # (label, statistic, reference, [(sample index, interval, holds)])
    for claim in claims:
        kind = "value" if claim.kind == "value" else claim.statistic
        if kind not in ("difference", "ratio", "value"):
            continue
        metrics = list(_METRICS.items())[:1] if claim.statistic in _SINGLE else _METRICS.items()
        for metric, where in metrics:
            found = [
                (i, r.interval, r.holds)
                for i, r in enumerate(judged.judge(claim, metric))
                if r is not None
            ]
            if found:
                reference = 0.0 if kind == "difference" else claim.paper_value
                label = claim.text if claim.statistic in _SINGLE else f"{claim.text} — {where}"
                if claim.statistic == "difference" and claim.b is None:
                    label += " (start − end)"
                entries.append((label, kind, reference, found))
    if not entries:
        raise ValueError("none of the claims is measured in the samples: nothing to plot")
    panels = [k for k in ("difference", "ratio", "value") if any(e[1] == k for e in entries)]
    heights = [sum(e[1] == k for e in entries) for k in panels]
    fig, axes = plt.subplots(
        len(panels),
        1,
        figsize=(11, 1.2 + 0.42 * sum(heights)),
        gridspec_kw={"height_ratios": heights},
        squeeze=False,
    )
    colours = plt.get_cmap("tab10")
    for ax, kind in zip(axes[:, 0], panels):
        rows = [e for e in entries if e[1] == kind]
        scale = 100.0 if kind == "difference" else 1.0
        labelled: set[int] = set()
        for y, (_, _, reference, found) in enumerate(rows):
            for i, iv, holds in found:
                offset = (i - (len(folders) - 1) / 2) * 0.25
                ax.errorbar(
                    iv.estimate * scale,
                    y + offset,
                    xerr=[[(iv.estimate - iv.low) * scale], [(iv.high - iv.estimate) * scale]],
                    fmt="o" if holds else "x",
                    color=colours(i),
                    capsize=3,
                    label=None
                    if i in labelled
                    else f"{folders[i].name} (o: criterion holds, x: not)",
                )
                labelled.add(i)
            ax.plot([reference * scale] * 2, [y - 0.4, y + 0.4], color="k", lw=1.2)
        ax.set_yticks(range(len(rows)), [e[0] for e in rows], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel(
            {
                "difference": "paired difference of task cost (cm), 95 % t interval; bar: 0",
                "ratio": "ratio of mean task costs, 95 % paired bootstrap interval; bar: the threshold",
                "value": "share or ratio to the start, 95 % interval; criterion: interval contains "
                "the bar (the paper's value)",
            }[kind]
        )
        ax.grid(axis="x", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0, 0].set_title(title or "Claims judged per sample of repetition seeds")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def identical_requests_table(
    samples: Sequence[str | Path],
    a: str = "il_active",
    b: str = "il_min_likelihood",
    figure: str = "fig4",
) -> str:
    """Markdown table: per sample and iteration, the repetitions in which ``a`` and ``b`` asked for the
    same query, and those that had asked the same at every iteration so far
    (:func:`~torchpromp.experiments.stats.identical_queries`); empty if no sample ran both."""
    columns = []
    for folder in (Path(s) for s in samples):
        path = folder / f"{figure}.csv"
        if not path.is_file():
            continue
        try:
            columns.append(
                (folder.name, {t["iteration"]: t for t in identical_queries(read_rows(path), a, b)})
            )
        except MissingData:
            continue
    if not columns:
        return ""
    iterations = sorted({it for _, table in columns for it in table})
    lines = [
        "| iteration | " + " | ".join(f"{name}: same / so far / n" for name, _ in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for it in iterations:
        cells = [
            f"{t[it]['same']} / {t[it]['same_so_far']} / {t[it]['n']}" if it in t else "—"
            for _, t in columns
        ]
        lines.append(f"| {it} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m torchpromp.experiments.report SAMPLE_DIR... [--out FILE] [--figure PNG]``."""
    parser = argparse.ArgumentParser(
        description="Judge the paper's claims on samples of repetitions."
    )
    parser.add_argument(
        "samples", nargs="+", help="folders written by `torchpromp reproduce --out`"
    )
    parser.add_argument("--out", help="write the Markdown table here (default: print it)")
    parser.add_argument(
        "--figure", help="also draw the measured claims' intervals per sample (PNG)"
    )
    args = parser.parse_args(argv)
    if args.figure:
        forest_plot(args.samples, PAPER_CLAIMS + BEYOND_CLAIMS, args.figure)
    table = (
        claims_table(args.samples)
        + "\n**Beyond the paper** (look-ahead acquisition, GP baselines)\n\n"
        + claims_table(args.samples, BEYOND_CLAIMS)
    )
    same = identical_requests_table(args.samples)
    if same:
        table += (
            "\n**Identical requests of active IL and minimum likelihood** (Fig 4; repetitions with the "
            "same query at that iteration / with the same queries at every iteration so far / measured)"
            "\n\n" + same
        )
    if args.out:
        from .._io import atomic_write

        with atomic_write(Path(args.out)) as fh:
            fh.write(table)
    else:
        print(table, end="")


if __name__ == "__main__":  # pragma: no cover
    main()
