"""``run_task`` / ``torchpromp run`` on a user-defined point-mass task (no simulator): files,
the paired difference against an independent t interval, resumption and bad names; tasks found
through the ``torchpromp.tasks`` entry points (monkeypatched) or as ``module:function`` of a
user's own file."""

import json
import sys
import textwrap
from importlib.metadata import EntryPoint
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats
from typer.testing import CliRunner

import torchpromp as tp
from torchpromp.cli import app
from torchpromp import tasks
from torchpromp.experiments import task_runs

N_STEPS = 20


def point_task(cost_grid: int = 2) -> tp.Task:
    """A 2-D point mass: the robot block is its position, the object block follows it exactly."""
    ramp = torch.linspace(0.0, 1.0, N_STEPS, dtype=torch.float64)[:, None]

    def demonstrate(goal):
        path = ramp * goal + 0.05 * torch.sin(3.1416 * ramp) * torch.tensor(
            [1.0, -1.0], dtype=torch.float64
        )
        return torch.cat([path, path], dim=-1)

    def execute(robot):
        return torch.cat([robot, robot], dim=-1)

    def cost(model):
        goals = task.grid(cost_grid)
        final = model.goal_policy(goals, task)[:, -1]
        return {"task_cost": float((final - goals).norm(dim=-1).mean())}

    task = tp.Task(
        blocks={"robot": 2, "object": 2},
        robot="robot",
        goal=("object", (0, 1)),
        goal_bounds=torch.tensor([[0.2, 0.2], [1.0, 1.0]]),
        n_steps=N_STEPS,
        demonstrate=demonstrate,
        execute=execute,
        cost=cost,
        name="point",
    )
    return task


def fake_entry_points(*points: tuple[str, str]):
    """An ``importlib.metadata.entry_points`` that knows only ``points`` (name, value) of the
    ``torchpromp.tasks`` group."""

    def entry_points(*, group):
        return [
            EntryPoint(name, value, group)
            for name, value in points
            if group == tasks.ENTRY_POINT_GROUP
        ]

    return entry_points


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setattr(
        tasks, "entry_points", fake_entry_points(("point", "test_task_runs:point_task"))
    )


def test_run_writes_csv_json_png_and_resumes(tmp_path, registered):
    args = [
        "run",
        "--task",
        "point",
        "--strategies",
        "il_active,il_random",
        "--reps",
        "3",
        "--iterations",
        "2",
        "--cost-grid",
        "3",
        "--out",
        str(tmp_path),
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "il_active - il_random" in result.output
    payload = json.loads((tmp_path / "point.json").read_text())
    final = payload["final"]["task_cost"]
    rows = [r.split(",") for r in (tmp_path / "point.csv").read_text().splitlines()]
    header, body = rows[0], rows[1:]
    assert len(body) == 2 * 3 * 3  # strategies x reps x iterations 0..2
    col = {k: header.index(k) for k in ("strategy", "rep", "iteration", "task_cost")}
    last = {
        (r[col["strategy"]], int(r[col["rep"]])): float(r[col["task_cost"]])
        for r in body
        if int(r[col["iteration"]]) == 2
    }
    a = np.array([last[("il_active", rep)] for rep in range(3)])
    b = np.array([last[("il_random", rep)] for rep in range(3)])
    assert final["il_active"]["mean"] == pytest.approx(a.mean())
    assert final["il_active"]["se"] == pytest.approx(stats.sem(a))
    low, high = stats.t.interval(0.95, 2, loc=(a - b).mean(), scale=stats.sem(a - b))
    assert final["paired_difference"]["low"] == pytest.approx(low)
    assert final["paired_difference"]["high"] == pytest.approx(high)
    assert (tmp_path / "point.png").stat().st_size > 1000
    assert len(list((tmp_path / "runs").glob("point_*.json"))) == 6
    again = CliRunner().invoke(app, args)  # every unit is checkpointed: read back, not rerun
    assert again.exit_code == 0
    assert json.loads((tmp_path / "point.json").read_text())["final"] == payload["final"]


@pytest.mark.parametrize(
    "args, word", [(["--task", "nope"], "task"), (["--strategies", "magic"], "strategy")]
)
def test_run_rejects_bad_names(tmp_path, args, word):
    result = CliRunner().invoke(app, ["run", *args, "--out", str(tmp_path)])
    assert result.exit_code == 2 and word in result.output.lower()


def test_run_task_rejects_bad_arguments(tmp_path, registered):
    with pytest.raises(ValueError, match="strategies must be keys"):
        task_runs.run_task("point", ["il_magic"], out=tmp_path)
    with pytest.raises(ValueError, match=r"registered task \(point\) or 'module:function'"):
        tasks.make_task("nope")
    with pytest.raises(ValueError, match="n_init"):
        task_runs.run_task("point", ["il_random"], n_init=1, out=tmp_path)


USER_FILE = """
import torch
import torchpromp as tp

T = 12


def make_task(goal_high=1.0):
    ramp = torch.linspace(0.0, 1.0, T, dtype=torch.float64)[:, None]

    def demonstrate(goal):
        path = ramp * goal + 0.05 * torch.sin(3.1416 * ramp)
        return torch.cat([path, path], dim=-1)

    def cost(model):
        goals = task.grid(2)
        final = model.goal_policy(goals, task)[:, -1]
        return {"task_cost": float((final - goals).norm(dim=-1).mean())}

    task = tp.Task(blocks={"arm": 1, "tip": 1}, robot="arm", goal=("tip", (0,)),
                   goal_bounds=torch.tensor([[0.2], [goal_high]]), n_steps=T,
                   demonstrate=demonstrate, cost=cost)
    return task


def not_a_task():
    return {"blocks": {"arm": 1}}


NOT_CALLABLE = 3
"""


@pytest.fixture
def user_file(tmp_path, monkeypatch):
    """``my_file.py`` in a fresh working directory, as a user would write it; sys.path and the
    imported module are restored afterwards."""
    (tmp_path / "my_file.py").write_text(textwrap.dedent(USER_FILE))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    yield tmp_path
    sys.modules.pop("my_file", None)


def test_a_task_in_the_users_own_file_runs_from_the_command_line(user_file):
    assert (
        "my_file" not in sys.modules and str(user_file) not in sys.path
    )  # found as python -m finds it
    args = [
        "run",
        "--task",
        "my_file:make_task",
        "--strategies",
        "il_random",
        "--reps",
        "2",
        "--iterations",
        "1",
        "--out",
        "results",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    payload = json.loads((user_file / "results" / "my_file.make_task.json").read_text())
    assert payload["settings"]["task"] == "my_file:make_task"
    assert payload["final"]["task_cost"]["il_random"]["n"] == 2
    assert Path(sys.modules["my_file"].__file__).resolve() == (user_file / "my_file.py").resolve()


def test_module_function_errors_name_what_is_wrong(user_file):
    assert (
        tasks.make_task("my_file:make_task", goal_high=2.0).goal_bounds[1, 0] == 2.0
    )  # options reach it
    with pytest.raises(ValueError, match=r"no module 'no_such_file' \(in .* or on sys.path\)"):
        tasks.make_task("no_such_file:make_task")
    with pytest.raises(ValueError, match="has no attribute 'make_tsk'"):
        tasks.make_task("my_file:make_tsk")
    with pytest.raises(
        TypeError, match="must return a torchpromp.Task; its factory returned a dict"
    ):
        tasks.make_task("my_file:not_a_task")
    with pytest.raises(TypeError, match="must name a function"):
        tasks.make_task("my_file:NOT_CALLABLE")
    with pytest.raises(ValueError, match="'module:function'"):
        tasks.make_task("my_file:make_task:extra")
    result = CliRunner().invoke(app, ["run", "--task", "my_file:make_tsk", "--out", "results"])
    assert result.exit_code == 2 and "make_tsk" in result.output


def test_an_import_error_inside_the_users_module_is_not_hidden(user_file):
    (user_file / "broken_file.py").write_text("import a_package_that_is_not_installed\n")
    try:
        with pytest.raises(ModuleNotFoundError, match="a_package_that_is_not_installed"):
            tasks.make_task("broken_file:make_task")
    finally:
        sys.modules.pop("broken_file", None)


def test_registered_tasks_come_from_the_entry_points(monkeypatch):
    monkeypatch.setattr(
        tasks, "entry_points", fake_entry_points(("b-task", "pkg.b:make"), ("a-task", "pkg.a:make"))
    )
    assert tasks.registered_tasks() == {"a-task": "pkg.a:make", "b-task": "pkg.b:make"}
    monkeypatch.setattr(
        tasks, "entry_points", fake_entry_points(("a-task", "pkg.a:make"), ("a-task", "pkg.a:make"))
    )
    assert tasks.registered_tasks() == {"a-task": "pkg.a:make"}  # one distribution seen twice
    monkeypatch.setattr(
        tasks, "entry_points", fake_entry_points(("a-task", "pkg.a:make"), ("a-task", "other:make"))
    )
    with pytest.raises(ValueError, match="registered twice.*'pkg.a:make' and 'other:make'"):
        tasks.registered_tasks()


def test_the_built_in_tasks_are_declared_as_entry_points():
    """pyproject.toml registers the Panda throw and the xArm reach; each names a task factory.
    (An installed wheel's metadata carries them: checked by building one, see the CHANGELOG.)"""
    tomllib = pytest.importorskip("tomllib")
    pytest.importorskip("pybullet")
    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]
    declared = project["entry-points"][tasks.ENTRY_POINT_GROUP]
    assert declared == {
        "panda-throw": "torchpromp.sim.panda.task:panda_throw_task",
        "xarm-reach": "torchpromp.sim.xarm.task:xarm_reach_task",
    }
    for value in declared.values():
        assert callable(EntryPoint("x", value, tasks.ENTRY_POINT_GROUP).load())
