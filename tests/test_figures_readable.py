"""Every figure the package writes passes :func:`figure_checks.assert_readable`.

The figures are built from small hand-made inputs (no experiment runs), so a change that drops a
title, a unit, a legend entry or integer iteration ticks fails here.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from figure_checks import assert_readable  # noqa: E402
from torchpromp.experiments import figures, settings_for  # noqa: E402
from torchpromp.experiments import demo as demo_module  # noqa: E402


def _summary(strategies, n_inits=(2,), iterations=(0, 1, 2, 3)):
    return [
        {
            "strategy": s,
            "n_init": n,
            "iteration": i,
            "mean": 0.3 / (1 + i),
            "se": 0.02,
            "metric": "task_cost",
        }
        for s in strategies
        for n in n_inits
        for i in iterations
    ]


def _fig3_inputs(settings):
    states, rows = {}, []
    for it in settings.panels:
        states[it] = {
            "goal_marginal": {
                "weights": [0.6, 0.4],
                "loc": [[0.6, 0.0], [1.2, 0.1]],
                "scale": [[[0.01, 0.002], [0.002, 0.004]], [[0.02, 0.0], [0.0, 0.01]]],
            },
            "demo_goals": [[0.5, 0.1], [0.9, -0.2], [1.3, 0.2]],
        }
        rows.append({"iteration": it, "query_0": 1.3, "query_1": 0.2})
    return rows, {"states": states}


@pytest.mark.parametrize("name", ["fig3", "fig4", "fig5", "fig6", "fig7", "fig8"])
def test_experiment_figures_are_readable(name):
    settings = settings_for(name, quick=True)
    rows, extra = [], {}
    if name == "fig3":
        rows, extra = _fig3_inputs(settings)
        summary = []
    elif name == "fig5":
        summary = _summary(["im_active"], settings.n_init) + _summary(
            ["random_demos"], settings.n_init, (0,)
        )
    elif name == "fig7":
        extra = {
            "modality_share": [{"iteration": i, "p_intrinsic": 0.3} for i in range(1, 4)],
            "p_intrinsic_overall": 0.3,
        }
        summary = _summary(settings.strategies, settings.n_init)
    else:
        summary = _summary(settings.strategies, settings.n_init)
    fig = figures._figure(settings, rows, summary, extra)
    try:
        assert_readable(fig, name)
    finally:
        plt.close(fig)


@pytest.mark.parametrize("modalities", [["imitation", "intrinsic", "imitation"], ["imitation"] * 2])
def test_demo_figure_is_readable(modalities):
    records = [{"iteration": 0, "modality": None, "task_cost": 0.4}]
    records += [
        {
            "iteration": i + 1,
            "modality": m,
            "task_cost": 0.3 / (i + 1),
            "outcome": [0.5 + 0.3 * i, 0.1 * i, 0.0],
        }
        for i, m in enumerate(modalities)
    ]
    fig = demo_module._figure(
        records,
        np.array([[0.6, 0.1], [1.0, -0.2]]),
        "task cost (cm)",
        "task_cost",
        100.0,
        "Task cost on the 5 × 5 goal grid",
    )
    try:
        assert_readable(fig, "demo")
    finally:
        plt.close(fig)


@pytest.mark.parametrize("name", ["fig1", "fig2"])
def test_database_figures_are_readable(name):
    pytest.importorskip("pybullet")
    from torchpromp.sim.panda import figures as sim_figures
    from torchpromp.sim import load_database

    fig = getattr(sim_figures, f"figure_{name}")(load_database("small", progress=False))
    try:
        assert_readable(fig, name)
    finally:
        plt.close(fig)


def test_checker_catches_an_unreadable_figure():
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    ax.fill_between([0, 1], [0, 0], [1, 1], alpha=0.2)
    with pytest.raises(AssertionError, match="no title"):
        assert_readable(fig)
    ax.set(title="t", xlabel="x (cm)", ylabel="task cost (m)")
    with pytest.raises(AssertionError, match="metres"):
        assert_readable(fig)
    ax.set(xlabel="iteration", ylabel="task cost (cm)")
    with pytest.raises(AssertionError, match="fractional iteration ticks"):
        assert_readable(fig)
    ax.set_xticks([0, 1])
    with pytest.raises(AssertionError, match="no legend"):
        assert_readable(fig)
    ax.legend(["a line"])
    with pytest.raises(AssertionError, match="unlabelled"):
        assert_readable(fig)
    plt.close(fig)
