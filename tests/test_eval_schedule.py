"""The task cost is measured on the evaluation schedule only (it dominates an iteration's time)."""

import csv

import pytest

from torchpromp.experiments import reproduce, settings_for


@pytest.mark.sim
@pytest.mark.slow  # > 25 s on 2 busy cores; CI runs the slow tests
def test_eval_every_measures_first_multiples_and_last(tmp_path):
    result = reproduce("fig4", out=tmp_path, quick=True, reps=1, eval_every=2, progress=False)
    with open(result["csv"]) as fh:
        rows = [r for r in csv.DictReader(fh) if r["strategy"] == "il_active"]
    measured = sorted(int(r["iteration"]) for r in rows if r["task_cost"] not in ("", "nan"))
    n_iter = settings_for("fig4", quick=True).n_iterations
    assert measured == sorted({0, n_iter, *range(0, n_iter + 1, 2)})


def test_eval_every_must_be_positive():
    with pytest.raises(ValueError, match="eval_every"):
        settings_for("fig4", eval_every=0)


@pytest.mark.sim
def test_eval_at_measures_iteration_zero_and_the_named_iterations_on_three_goal_sets(tmp_path):
    result = reproduce(
        "fig4",
        out=tmp_path,
        quick=True,
        reps=1,
        eval_at=(2,),
        heldout_goals=3,
        strategies=("il_active",),
        progress=False,
    )
    with open(result["csv"]) as fh:
        rows = list(csv.DictReader(fh))
    for metric in ("task_cost", "task_cost_interior", "task_cost_heldout"):
        measured = sorted(int(r["iteration"]) for r in rows if r[metric] not in ("", "nan"))
        assert measured == [0, 2], metric
    assert {s["metric"] for s in result["summary"]} == {
        "task_cost",
        "task_cost_interior",
        "task_cost_heldout",
    }
