"""The paper's Fig 1 (can trajectories of demonstrations) and Fig 2 (final can positions).

Command line: ``python -m torchpromp.sim.panda.figures [fig1|fig2|both] [--database small|full|PATH]
[--out DIR]`` writes ``DIR/fig1.png`` / ``DIR/fig2.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from ..._io import save_figure
from ..._plotting import CM, legend
from .constants import GOAL_SPACE
from .database import Database, load_database

__all__ = ["main", "plot_fig1", "plot_fig2", "figure_fig1", "figure_fig2"]

_COLOURS = {"place": "tab:blue", "throw": "tab:orange"}


def figure_fig1(db: Database, n_each: int = 3, seed: int = 0) -> plt.Figure:
    """3-D can trajectories (cm) of ``n_each`` random place and throw demonstrations."""
    rng = np.random.default_rng(seed)
    fig = plt.figure(figsize=(7.5, 6))
    ax = fig.add_subplot(projection="3d")
    for kind, colour in _COLOURS.items():
        index = np.flatnonzero(db.kinds == kind)
        for i in rng.choice(index, size=min(n_each, index.size), replace=False):
            can = db.trajectories[i, :, 7:].numpy() * CM
            ax.plot(can[:, 0], can[:, 1], can[:, 2], color=colour, label=f"{kind}: can trajectory")
            ax.scatter(*can[-1], color=colour, s=15, label=f"{kind}: final can position")
    (x_lo, x_hi), (y_lo, y_hi) = np.asarray(GOAL_SPACE) * CM
    ax.plot(
        [x_lo, x_hi, x_hi, x_lo, x_lo],
        [y_lo, y_lo, y_hi, y_hi, y_lo],
        0,
        color="grey",
        lw=0.8,
        label="goal space (floor)",
    )
    ax.scatter([0], [0], [0], marker="s", color="k", label="robot base")
    ax.set(
        xlabel="x (cm)",
        ylabel="y (cm)",
        zlabel="z (cm)",
        title="Can trajectories of demonstrations",
    )
    legend(ax, loc="upper left")
    return fig


def figure_fig2(db: Database) -> plt.Figure:
    """Final can positions (cm) of every demonstration over the goal-space rectangle."""
    fig, ax = plt.subplots(figsize=(8.2, 4.5), layout="constrained")
    (x_lo, x_hi), (y_lo, y_hi) = np.asarray(GOAL_SPACE) * CM
    ax.add_patch(
        Rectangle((x_lo, y_lo), x_hi - x_lo, y_hi - y_lo, fill=False, ec="grey", label="goal space")
    )
    goals = db.goals.numpy() * CM
    for kind, colour in _COLOURS.items():
        mask = db.kinds == kind
        ax.scatter(
            goals[mask, 0], goals[mask, 1], s=10, color=colour, label=f"{kind} ({int(mask.sum())})"
        )
    ax.set(
        xlabel="x (cm)",
        ylabel="y (cm)",
        title="Final can positions of the demonstrations",
        aspect="equal",
    )
    legend(ax, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return fig


def plot_fig1(db: Database, path: str | Path, n_each: int = 3, seed: int = 0) -> Path:
    """:func:`figure_fig1` saved as PNG at ``path``."""
    return _save(figure_fig1(db, n_each, seed), path)


def plot_fig2(db: Database, path: str | Path) -> Path:
    """:func:`figure_fig2` saved as PNG at ``path``."""
    return _save(figure_fig2(db), path)


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    save_figure(fig, path, dpi=120, bbox_inches="tight", pad_inches=0.15)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("figure", choices=["fig1", "fig2", "both"], nargs="?", default="both")
    parser.add_argument(
        "--database", default="full", help='"small", "full" or the path of a .npz file'
    )
    parser.add_argument("--out", default=".", help="output folder")
    args = parser.parse_args(argv)
    db = load_database(args.database)
    if args.figure in ("fig1", "both"):
        print(plot_fig1(db, Path(args.out) / "fig1.png"))
    if args.figure in ("fig2", "both"):
        print(plot_fig2(db, Path(args.out) / "fig2.png"))


if __name__ == "__main__":
    main()
