"""The task cost is measured on the evaluation schedule only (it dominates an iteration's time)."""

import csv

import pytest

from torchpromp.experiments import reproduce, settings_for


@pytest.mark.sim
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
