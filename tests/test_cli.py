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


@pytest.mark.parametrize("args, word", [(["reproduce", "fig9"], "figure"),
                                        (["reproduce", "fig4", "--optimizer", "adam"], "optimizer"),
                                        (["reproduce", "fig4", "--backend", "dask"], "backend"),
                                        (["reproduce", "fig4", "--reps", "0"], "reps")])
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
    result = runner.invoke(app, ["demo", "--synthetic", "--iterations", "2", "--out", str(tmp_path)])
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
    result = runner.invoke(app, ["reproduce", "fig4", "--quick", "--seed", "7", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert seen["seed"] == 7
    assert ex.settings_for("fig4", quick=True, seed=seen["seed"]).seed == 7
    assert not (initial_indices(460, 2, 0, 0) == initial_indices(460, 2, 7, 0)).all()
    assert runner.invoke(app, ["reproduce", "fig4", "--seed", "-1", "--out", str(tmp_path)]).exit_code == 2


def test_reproduce_passes_strategies(tmp_path, monkeypatch):
    import torchpromp.experiments as ex

    seen = {}
    monkeypatch.setattr(ex, "reproduce", lambda figure, **kw: seen.update(kw) or {})
    args = ["reproduce", "fig4", "--strategies", "il_active, il_lookahead,il_gp_nipv", "--out", str(tmp_path)]
    assert runner.invoke(app, args).exit_code == 0
    assert seen["strategies"] == ("il_active", "il_lookahead", "il_gp_nipv")
    assert ex.settings_for("fig4", strategies=seen["strategies"]).strategies == seen["strategies"]


def test_run_help_lists_the_tasks_registered_as_entry_points(monkeypatch):
    """``run --help`` names the ``torchpromp.tasks`` entry points of the installed packages."""
    from importlib.metadata import EntryPoint

    from torchpromp import tasks

    def entry_points(*, group):
        return [EntryPoint("someones-task", "their_package.tasks:make", group)] if group == tasks.ENTRY_POINT_GROUP else []

    monkeypatch.setattr(tasks, "entry_points", entry_points)
    result = runner.invoke(app, ["run", "--help"])
    assert result.exit_code == 0
    text = " ".join(result.output.replace("│", " ").split())  # the help table's wrapped cells
    assert "a registered task (someones-task) or module:function" in text
