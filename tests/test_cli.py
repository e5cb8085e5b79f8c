"""Tests of the ``torchpromp`` command line."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from torchpromp.cli import app

runner = CliRunner()


def test_help_lists_commands():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "reproduce" in result.output and "demo" in result.output


@pytest.mark.parametrize(
    "args, word",
    [
        (["reproduce", "fig9"], "figure"),
        (["reproduce", "fig4", "--optimizer", "adam"], "optimizer"),
        (["reproduce", "fig4", "--backend", "dask"], "backend"),
        (["reproduce", "fig4", "--reps", "0"], "reps"),
    ],
)
def test_reproduce_rejects_bad_names(tmp_path, args, word):
    result = runner.invoke(app, args + ["--out", str(tmp_path)])
    assert result.exit_code == 2
    assert word in result.output.lower()
    assert not (tmp_path / "fig4.csv").exists()


def test_version():
    import torchpromp

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"torchpromp {torchpromp.__version__}"


def test_static_option_lists_match_the_registries():
    """The CLI lists names statically (fast --help); they must equal what the library accepts."""
    from torchpromp import cli
    from torchpromp.experiments import BACKENDS
    from torchpromp.experiments.settings import FIGURE_NAMES, OPTIMIZERS
    from torchpromp.optim import available_methods

    assert set(cli.OPTIMIZERS) == set(available_methods()) == set(OPTIMIZERS)
    assert tuple(cli.FIGURE_NAMES) == tuple(FIGURE_NAMES)
    assert tuple(cli.BACKENDS) == tuple(BACKENDS)


def test_entry_point_declared():
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "torchpromp"]
    assert ep.value == "torchpromp.cli:main"


def test_demo_synthetic_writes_figure(tmp_path):
    pytest.importorskip("torchpromp.promp")
    result = runner.invoke(
        app, ["demo", "--synthetic", "--iterations", "2", "--out", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "demo.png").stat().st_size > 1000
    assert "mean bound (nats)" in result.output and "None" not in result.output


@pytest.mark.parametrize("figure", ["fig1", "fig2"])
def test_reproduce_database_figures(tmp_path, figure):
    pytest.importorskip("pybullet")
    result = runner.invoke(app, ["reproduce", figure, "--quick", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert (tmp_path / f"{figure}.png").stat().st_size > 1000


@pytest.mark.slow
def test_demo_on_simulator(tmp_path):
    pytest.importorskip("pybullet")
    pytest.importorskip("torchpromp.promp")
    result = runner.invoke(app, ["demo", "--iterations", "2", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "task cost (cm)" in result.output and (tmp_path / "demo.png").exists()
    assert "None" not in result.output and "argv[0]" not in result.output


def test_reproduce_passes_seed_and_it_changes_the_sample(tmp_path, monkeypatch):
    """--seed reaches the settings (a new sample of initial demonstrations and repetition seeds)."""
    import torchpromp.experiments as ex
    from torchpromp.experiments.world import initial_indices

    seen = {}
    monkeypatch.setattr(ex, "reproduce", lambda figure, **kw: seen.update(kw) or {})
    result = runner.invoke(
        app, ["reproduce", "fig4", "--quick", "--seed", "7", "--out", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    assert seen["seed"] == 7
    assert ex.settings_for("fig4", quick=True, seed=seen["seed"]).seed == 7
    assert not (initial_indices(460, 2, 0, 0) == initial_indices(460, 2, 7, 0)).all()
    assert (
        runner.invoke(app, ["reproduce", "fig4", "--seed", "-1", "--out", str(tmp_path)]).exit_code
        == 2
    )


def test_reproduce_passes_strategies(tmp_path, monkeypatch):
    import torchpromp.experiments as ex

    seen = {}
    monkeypatch.setattr(ex, "reproduce", lambda figure, **kw: seen.update(kw) or {})
    args = [
        "reproduce",
        "fig4",
        "--strategies",
        "il_active, il_lookahead,il_gp_nipv",
        "--out",
        str(tmp_path),
    ]
    assert runner.invoke(app, args).exit_code == 0
    assert seen["strategies"] == ("il_active", "il_lookahead", "il_gp_nipv")
    assert ex.settings_for("fig4", strategies=seen["strategies"]).strategies == seen["strategies"]


COMMANDS = ["reproduce", "run", "demo", "teach"]


@pytest.mark.parametrize("command", [[], *[[c] for c in COMMANDS]])
def test_help_is_plain_text_that_fits_80_columns(command):
    """No type label on flags, no RST markup, nothing cut: every line within 80 columns and every
    strategy name of an example in full."""
    result = runner.invoke(app, [*command, "--help"], terminal_width=80)
    assert result.exit_code == 0, result.output
    text = result.output
    assert "<bool>" not in text and "``" not in text and "…" not in text, text
    assert "\x1b" not in text and "╭" not in text  # no rich boxes or colours
    assert max(len(line) for line in text.splitlines()) <= 80, text
    if command == ["reproduce"]:
        assert "il_active,il_lookahead,il_gp_variance,il_gp_nipv" in text
    if command == ["run"]:
        assert "--strategies A,B,..." in text and "--strategy " not in text


def _capture_run_task(monkeypatch, final=None):
    import torchpromp.experiments.task_runs as task_runs

    seen = {}

    def fake(task, strategies, **kw):
        seen.update(task=task, strategies=strategies, **kw)
        return {"csv": "t.csv", "json": "t.json", "png": "t.png", "final": final or {}}

    monkeypatch.setattr(task_runs, "run_task", fake)
    return seen


def test_run_takes_a_comma_list_of_strategies_like_reproduce(tmp_path, monkeypatch):
    seen = _capture_run_task(monkeypatch)
    args = ["run", "--strategies", "il_active, im_random,choice", "--out", str(tmp_path)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert seen["strategies"] == ("il_active", "im_random", "choice")
    assert runner.invoke(app, ["run", "--out", str(tmp_path)]).exit_code == 0
    assert seen["strategies"] == ("il_active", "il_random")  # the default
    bad = runner.invoke(app, ["run", "--strategies", "il_active,il_nope", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "il_nope" in bad.output and "il_random" in bad.output
    assert runner.invoke(app, ["run", "--strategies", " , ", "--out", str(tmp_path)]).exit_code == 2
    old = runner.invoke(app, ["run", "--strategy", "il_active", "--out", str(tmp_path)])
    assert old.exit_code == 2 and "--strategies" in old.output  # "Did you mean"


def test_run_prints_the_final_difference_in_cm(tmp_path, monkeypatch):
    """The results store metres; the printed table says cm like the plot (and converts)."""
    final = {
        "task_cost": {
            "paired_difference": {
                "of": "il_active - il_random",
                "mean": -0.0123,
                "low": -0.02,
                "high": -0.0046,
            }
        }
    }
    _capture_run_task(monkeypatch, final)
    result = runner.invoke(app, ["run", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "task_cost il_active - il_random: -1.23 cm, 95% CI [-2.00, -0.46] cm" in result.output
    assert " m," not in result.output


TOY_TASK = """
import torch
import torchpromp as tp


def make():
    def demonstrate(goal):
        t = torch.linspace(0, 1, 10, dtype=torch.float64)[:, None]
        return torch.cat([t * goal, t * goal], -1)

    return tp.Task(blocks={"robot": 1, "object": 1}, robot="robot", goal=("object", (0,)),
                   goal_bounds=torch.tensor([[0.0], [1.0]]), n_steps=10, demonstrate=demonstrate)
"""


def test_ctrl_c_in_run_says_what_was_kept_and_how_to_resume(tmp_path, monkeypatch):
    """A KeyboardInterrupt inside the loop: the finished (strategy, repetition) units are on disk,
    the message counts them and says to rerun; the rerun computes only the rest."""
    import torchpromp.experiments.task_runs as task_runs

    (tmp_path / "toy_task.py").write_text(TOY_TASK)  # a task in the user's own file
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    calls = []

    def learn(task, strategy, demos, n_iterations, seed, evaluate_every, callback, stop_at=None):
        if stop_at is not None and len(calls) == stop_at:
            raise KeyboardInterrupt
        calls.append((strategy, seed))
        records = [{"iteration": i, "task_cost": 0.1 / (i + 1)} for i in range(n_iterations + 1)]
        for record in records:
            callback(record)
        return records

    args = [
        "run",
        "--task",
        "toy_task:make",
        "--reps",
        "2",
        "--iterations",
        "1",
        "--out",
        str(tmp_path),
    ]
    monkeypatch.setattr(task_runs, "_learn", lambda *a: learn(*a, stop_at=3))
    result = runner.invoke(app, args)
    assert result.exit_code == 130, result.output
    runs = tmp_path / "runs"
    assert len(list(runs.glob("toy_task.make_*.json"))) == 3
    assert f"3 finished (strategy, repetition) runs kept in {runs}" in result.output
    assert "run the same command again to resume" in result.output
    assert not (tmp_path / "toy_task.make.csv").exists()

    calls.clear()
    monkeypatch.setattr(task_runs, "_learn", learn)
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert calls == [("il_random", 1)]  # only the unit that was interrupted
    assert (tmp_path / "toy_task.make.csv").exists() and "cm, 95% CI" in result.output


def test_ctrl_c_in_reproduce_says_what_was_kept(tmp_path, monkeypatch):
    import torchpromp.experiments as ex

    def interrupted(figure, out, **kw):
        (out / "runs" / "il_active-n2-abc").mkdir(parents=True)
        (out / "runs" / "il_active-n2-abc" / "rep_000.json").write_text("{}")
        raise KeyboardInterrupt  # as from inside the repetitions' loop

    monkeypatch.setattr(ex, "reproduce", interrupted)
    result = runner.invoke(app, ["reproduce", "fig4", "--quick", "--out", str(tmp_path)])
    assert result.exit_code == 130
    assert f"1 finished repetition kept in {tmp_path / 'runs'}" in result.output
    assert "run the same command again to resume" in result.output


def test_ctrl_c_in_demo_says_nothing_is_kept(tmp_path, monkeypatch):
    pytest.importorskip("torchpromp.promp")
    import torchpromp.experiments.demo as demo

    def interrupted(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(demo, "run_demo", interrupted)
    result = runner.invoke(app, ["demo", "--synthetic", "--out", str(tmp_path)])
    assert (
        result.exit_code == 130
        and "interrupted" in result.output
        and "run it again" in result.output
    )


def test_run_help_lists_the_tasks_registered_as_entry_points(monkeypatch):
    """``run --help`` names the ``torchpromp.tasks`` entry points of the installed packages."""
    from importlib.metadata import EntryPoint

    from torchpromp import tasks

    def entry_points(*, group):
        return (
            [EntryPoint("someones-task", "their_package.tasks:make", group)]
            if group == tasks.ENTRY_POINT_GROUP
            else []
        )

    monkeypatch.setattr(tasks, "entry_points", entry_points)
    result = runner.invoke(app, ["run", "--help"])
    assert result.exit_code == 0
    text = " ".join(result.output.replace("│", " ").split())  # the help table's wrapped cells
    assert "a registered task (someones-task) or module:function" in text
