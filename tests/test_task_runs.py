"""``run_task`` / ``torchpromp run`` on a user-defined point-mass task (no simulator): files,
the paired difference against an independent t interval, resumption and bad names."""

import json

import numpy as np
import pytest
import torch
from scipy import stats
from typer.testing import CliRunner

import torchpromp as tp
from torchpromp.cli import app
from torchpromp.experiments import task_runs

N_STEPS = 20


def point_task(cost_grid: int = 2) -> tp.Task:
    """A 2-D point mass: the robot block is its position, the object block follows it exactly."""
    ramp = torch.linspace(0.0, 1.0, N_STEPS, dtype=torch.float64)[:, None]

    def demonstrate(goal):
        path = ramp * goal + 0.05 * torch.sin(3.1416 * ramp) * torch.tensor([1.0, -1.0], dtype=torch.float64)
        return torch.cat([path, path], dim=-1)

    def execute(robot):
        return torch.cat([robot, robot], dim=-1)

    def cost(model):
        goals = task.grid(cost_grid)
        final = model.goal_policy(goals, **task.via_point())[:, -1]
        return {"task_cost": float((final - goals).norm(dim=-1).mean())}

    task = tp.Task(blocks={"robot": 2, "object": 2}, robot="robot", goal=("object", (0, 1)),
                   goal_bounds=torch.tensor([[0.2, 0.2], [1.0, 1.0]]), n_steps=N_STEPS,
                   demonstrate=demonstrate, execute=execute, cost=cost, name="point")
    return task


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(task_runs.TASKS, "point", point_task)


def test_run_writes_csv_json_png_and_resumes(tmp_path, registered):
    args = ["run", "--task", "point", "--strategies", "il_active,il_random", "--reps", "3",
            "--iterations", "2", "--cost-grid", "3", "--out", str(tmp_path)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "il_active - il_random" in result.output
    payload = json.loads((tmp_path / "point.json").read_text())
    final = payload["final"]["task_cost"]
    rows = [r.split(",") for r in (tmp_path / "point.csv").read_text().splitlines()]
    header, body = rows[0], rows[1:]
    assert len(body) == 2 * 3 * 3   # strategies x reps x iterations 0..2
    col = {k: header.index(k) for k in ("strategy", "rep", "iteration", "task_cost")}
    last = {(r[col["strategy"]], int(r[col["rep"]])): float(r[col["task_cost"]]) for r in body
            if int(r[col["iteration"]]) == 2}
    a = np.array([last[("il_active", rep)] for rep in range(3)])
    b = np.array([last[("il_random", rep)] for rep in range(3)])
    assert final["il_active"]["mean"] == pytest.approx(a.mean())
    assert final["il_active"]["se"] == pytest.approx(stats.sem(a))
    low, high = stats.t.interval(0.95, 2, loc=(a - b).mean(), scale=stats.sem(a - b))
    assert final["paired_difference"]["low"] == pytest.approx(low)
    assert final["paired_difference"]["high"] == pytest.approx(high)
    assert (tmp_path / "point.png").stat().st_size > 1000
    assert len(list((tmp_path / "runs").glob("point_*.json"))) == 6
    again = CliRunner().invoke(app, args)   # every unit is checkpointed: read back, not rerun
    assert again.exit_code == 0
    assert json.loads((tmp_path / "point.json").read_text())["final"] == payload["final"]


@pytest.mark.parametrize("args, word", [(["--task", "nope"], "task"), (["--strategies", "magic"], "strategy")])
def test_run_rejects_bad_names(tmp_path, args, word):
    result = CliRunner().invoke(app, ["run", *args, "--out", str(tmp_path)])
    assert result.exit_code == 2 and word in result.output.lower()


def test_run_task_rejects_bad_arguments(tmp_path, registered):
    with pytest.raises(ValueError, match="strategies must be keys"):
        task_runs.run_task("point", ["il_magic"], out=tmp_path)
    with pytest.raises(ValueError, match="task must be one of"):
        task_runs.make_task("nope")
    with pytest.raises(ValueError, match="n_init"):
        task_runs.run_task("point", ["il_random"], n_init=1, out=tmp_path)
