"""Command line: ``torchpromp reproduce figN``, ``torchpromp run --task NAME|module:function``, ``torchpromp demo``,
``torchpromp teach FOLDER``.

Examples
--------
``torchpromp reproduce fig4 --quick --out results --jobs 2``
``torchpromp run --task xarm-reach --strategies il_active,il_random --reps 5 --out results``
``torchpromp demo --out demo``
``torchpromp teach my_session --once``
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Optional

import typer
from typer.core import TyperCommand, TyperGroup

from ._version import __version__

# Static copies, so that `--help` and argument errors need neither torch nor scikit-learn;
# tests/test_cli.py checks them against the optimiser registry, the experiments' figure names and
# the runner's backends.
FIGURE_NAMES = ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8")
OPTIMIZERS = ("gradient", "newton", "botorch", "tpe", "gp-bo", "random")
BACKENDS = ("joblib", "ray")

_EXTRAS = {
    "pybullet": "sim",
    "pytorch_kinematics": "sim",
    "botorch": "bo",
    "gpytorch": "bo",
    "hyperopt": "bo",
    "ray": "ray",
}
_USER_ERRORS = (ValueError, TypeError, OSError, ImportError)
CM = 100.0  # printed lengths are in cm, as in the plots and the docs (the results store metres)


def _one_line(exc: BaseException) -> str:
    """A user mistake as one line: a missing optional dependency names the extra to install."""
    if isinstance(exc, ImportError):
        root = (exc.name or "").split(".")[0]
        if root in _EXTRAS:
            return (
                f"this needs the optional dependency {root}: "
                f"pip install 'torchpromp[{_EXTRAS[root]}]'"
            )
    if isinstance(exc, typer.TyperException):
        return exc.format_message().replace("\n", " ")
    if isinstance(exc, OSError) and exc.filename is not None:
        return f"{exc.strerror or exc}: {exc.filename}"
    return " ".join(str(exc).split()) or type(exc).__name__


class _OneLineErrors(TyperGroup):
    """User mistakes print one line on stderr and exit 2 instead of a usage box or a traceback
    (``TORCHPROMP_TRACEBACK=1`` shows the traceback)."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except typer.Abort:
            typer.echo("torchpromp: aborted", err=True)
            sys.exit(130)
        except (typer.TyperException, *_USER_ERRORS) as exc:
            if type(exc).__name__ == "NoArgsIsHelpError":
                exc.show()  # the overview of the commands
                sys.exit(2)
            if os.environ.get("TORCHPROMP_TRACEBACK") and not isinstance(exc, typer.TyperException):
                raise
            typer.echo(f"torchpromp: error: {_one_line(exc)}", err=True)
            sys.exit(2)
        if standalone_mode:
            sys.exit(code if isinstance(code, int) else 0)
        return code


# rich_markup_mode=None: click's plain help, wrapped at word boundaries (rich's boxes cut long words
# and show a type label such as <bool> for every flag)
app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    cls=_OneLineErrors,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    help="Bayesian ProMPs with active learning: reproduce the paper's figures or run a demo.",
)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"torchpromp {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False,
        "--version",
        callback=_print_version,
        is_eager=True,
        help="print the version and exit",
    ),
) -> None:
    """Bayesian ProMPs with active learning: reproduce the paper's figures or run a demo."""


def _loading(what: str):
    """A ticking bar while the heavy imports of a command load (seconds on a busy machine)."""
    from ._progress import Progress

    typer.echo(f"loading {what} …", err=True)
    return Progress(None, desc="loading", unit="s", leave=False)


def _output_folder(out: Path) -> Path:
    """``--out`` as an existing or new writable folder, or a one-line error naming it."""
    if out.exists() and not out.is_dir():
        raise typer.BadParameter(f"{out} is an existing file; name a folder", param_hint="'--out'")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".torchpromp-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise typer.BadParameter(
            f"cannot create or write the folder {out} ({exc.strerror or exc})", param_hint="'--out'"
        ) from None
    return out


def _interrupted(out: Path, pattern: str, what: str):
    """Ctrl-C during a run: say which finished work is kept and how to resume, exit 130."""
    runs = out / "runs"
    kept = len(list(runs.glob(pattern))) if runs.is_dir() else 0
    typer.echo(
        f"torchpromp: interrupted; {kept} finished {what}{'' if kept == 1 else 's'} kept in "
        f"{runs} (checkpoints); run the same command again to resume: finished work is "
        "reused, not recomputed",
        err=True,
    )
    raise typer.Exit(130) from None


def _check(value: str, valid, what: str) -> str:
    if value not in valid:
        raise typer.BadParameter(f"unknown {what} {value!r}; valid: {', '.join(valid)}")
    return value


def _names(text: Optional[str]) -> Optional[tuple[str, ...]]:
    """``"a, b,c"`` -> ``("a", "b", "c")``; None stays None."""
    return None if text is None else tuple(x.strip() for x in text.split(",") if x.strip())


def _iterations(text: Optional[str]) -> Optional[tuple[int, ...]]:
    """``"4, 10,12"`` -> ``(4, 10, 12)``; None stays None; a non-integer is a ``BadParameter``."""
    names = _names(text)
    if names is None:
        return None
    try:
        return tuple(int(x) for x in names)
    except ValueError:
        raise typer.BadParameter(
            f"--eval-at must be comma-separated iteration numbers, e.g. 4,10,12,20; got {text!r}"
        ) from None


@app.command()
def reproduce(
    figure: str = typer.Argument(..., metavar="FIGURE", help=f"one of {', '.join(FIGURE_NAMES)}"),
    quick: bool = typer.Option(
        False, "--quick", help="tiny sizes (small database, 2 repetitions) for CI"
    ),
    out: Path = typer.Option(
        Path("results"), "--out", metavar="OUT", help="output folder (checkpoints in OUT/runs)"
    ),
    reps: Optional[int] = typer.Option(
        None, "--reps", min=1, metavar="N", help="repetitions (paper: 20)"
    ),
    jobs: int = typer.Option(1, "--jobs", min=1, metavar="N", help="parallel worker processes"),
    optimizer: str = typer.Option(
        "gradient", "--optimizer", metavar="NAME", help=f"one of {', '.join(OPTIMIZERS)}"
    ),
    backend: str = typer.Option(
        "joblib", "--backend", metavar="NAME", help="joblib (local) or ray (cluster)"
    ),
    eval_every: Optional[int] = typer.Option(
        None,
        "--eval-every",
        min=1,
        metavar="N",
        help="measure the task cost every N iterations (default 1)",
    ),
    seed: Optional[int] = typer.Option(
        None,
        "--seed",
        min=0,
        metavar="N",
        help="base seed of the repetitions (default 0); a new seed is a new sample",
    ),
    strategies: Optional[str] = typer.Option(
        None,
        "--strategies",
        metavar="A,B,...",
        help="comma-separated strategies instead of the figure's, "
        "e.g. il_active,il_lookahead,il_gp_variance,il_gp_nipv (see the experiments docs)",
    ),
    eval_at: Optional[str] = typer.Option(
        None,
        "--eval-at",
        metavar="I,J,...",
        help="comma-separated iterations at which to measure the "
        "task cost instead of --eval-every, e.g. 4,10,12,20 (iteration 0 is always measured)",
    ),
    heldout: Optional[int] = typer.Option(
        None,
        "--heldout",
        min=0,
        metavar="N",
        help="also measure the cost on N held-out random goals",
    ),
) -> None:
    """Run (or resume) one experiment of the paper: OUT/figN.csv, OUT/figN.json, OUT/figN.png."""
    _check(figure, FIGURE_NAMES, "figure")
    _check(optimizer, OPTIMIZERS, "optimizer")
    _check(backend, BACKENDS, "backend")
    from .experiments import reproduce as run

    _output_folder(out)
    try:
        result = run(
            figure,
            out=out,
            quick=quick,
            reps=reps,
            jobs=jobs,
            optimizer=optimizer,
            backend=backend,
            eval_every=eval_every,
            seed=seed,
            strategies=_names(strategies),
            eval_at=_iterations(eval_at),
            heldout_goals=heldout,
        )
    except KeyboardInterrupt:
        _interrupted(out, "*/rep_*.json", "repetition")
    for key in ("csv", "json", "png"):
        if key in result:
            typer.echo(f"wrote {result[key]}")
    for claim, ratio in result.get("claims", {}).items():
        typer.echo(f"  {claim}: {ratio:.3f}")


def _task_help() -> str:
    """``--task``'s help, naming the tasks registered under the ``torchpromp.tasks`` entry points."""
    from .tasks import registered_tasks

    names = ", ".join(registered_tasks()) or "none installed"
    return (
        f"a registered task ({names}) or module:function of a function that returns a "
        "torchpromp.Task (the working directory is importable)"
    )


class _RunCommand(TyperCommand):
    """``run``, whose ``--task`` help lists the registered tasks when the help is shown."""

    def get_help(self, ctx):
        for param in self.params:
            if param.name == "task":
                param.help = _task_help()
        return super().get_help(ctx)


@app.command(cls=_RunCommand)
def run(
    task: str = typer.Option(
        "xarm-reach", "--task", metavar="NAME", help="a registered task or module:function"
    ),
    strategies: str = typer.Option(
        "il_active,il_random",
        "--strategies",
        metavar="A,B,...",
        help="comma-separated strategies, as reproduce --strategies: il_active, il_random, "
        "il_min_likelihood, il_sobol, il_maximin, il_energy, im_active, im_random, choice, "
        "random_choice "
        "(the JSON reports the paired difference of the first two)",
    ),
    reps: int = typer.Option(5, "--reps", min=1, metavar="N", help="paired repetitions"),
    iterations: int = typer.Option(
        8, "--iterations", min=1, metavar="N", help="learning iterations per repetition"
    ),
    n_init: int = typer.Option(
        2, "--n-init", min=2, metavar="N", help="initial demonstrations per repetition"
    ),
    seed: int = typer.Option(
        0, "--seed", min=0, metavar="N", help="base seed (repetition r learns with seed + r)"
    ),
    eval_every: int = typer.Option(
        1, "--eval-every", min=1, metavar="N", help="measure the task cost every N iterations"
    ),
    cost_grid: Optional[int] = typer.Option(
        None,
        "--cost-grid",
        min=2,
        metavar="N",
        help="points per axis of the task-cost grids (task default)",
    ),
    out: Path = typer.Option(
        Path("results"), "--out", metavar="OUT", help="output folder (checkpoints in OUT/runs)"
    ),
) -> None:
    """Compare strategies on a task through tp.active.learn: OUT/TASK.csv, OUT/TASK.json, OUT/TASK.png.

    The final task costs are printed in cm, as in the plot.
    """
    _output_folder(out)  # before the slow imports: a bad folder is refused at once
    from .experiments.task_runs import TASK_STRATEGIES, run_task
    from .tasks import run_name

    names = _names(strategies)
    if not names:
        raise typer.BadParameter(
            "name at least one strategy, e.g. il_active,il_random", param_hint="'--strategies'"
        )
    for name in names:
        _check(name, list(TASK_STRATEGIES), "strategy")
    try:
        result = run_task(
            task,
            names,
            reps=reps,
            n_iterations=iterations,
            n_init=n_init,
            seed=seed,
            out=out,
            evaluate_every=eval_every,
            task_options=None if cost_grid is None else {"cost_grid": cost_grid},
        )
    except KeyboardInterrupt:
        _interrupted(out, f"{run_name(task)}_*_rep*.json", "(strategy, repetition) run")
    for key in ("csv", "json", "png"):
        typer.echo(f"wrote {result[key]}")
    for metric, final in result["final"].items():
        if final and "paired_difference" in final:
            d = {k: final["paired_difference"][k] * CM for k in ("mean", "low", "high")}
            typer.echo(
                f"  {metric} {final['paired_difference']['of']}: {d['mean']:+.2f} cm, "
                f"95% CI [{d['low']:+.2f}, {d['high']:+.2f}] cm"
            )


@app.command()
def demo(
    out: Path = typer.Option(Path("demo"), "--out", metavar="OUT", help="folder for demo.png"),
    iterations: int = typer.Option(
        6, "--iterations", min=1, metavar="N", help="active-learning iterations"
    ),
    seed: int = typer.Option(
        0, "--seed", metavar="N", help="seed of the demonstrations and the learner"
    ),
    synthetic: bool = typer.Option(
        False, "--synthetic", help="skip the simulator (synthetic data only)"
    ),
) -> None:
    """A short active-learning session on the Panda simulator (a few minutes on 2 cores)."""
    _output_folder(out)
    with _loading("torch and the demo"):
        from .experiments.demo import run_demo

    try:
        path = run_demo(out, iterations=iterations, seed=seed, synthetic=synthetic, echo=typer.echo)
    except KeyboardInterrupt:
        typer.echo(
            "torchpromp: interrupted; the demo keeps nothing until it ends (OUT/demo.png): "
            "run it again",
            err=True,
        )
        raise typer.Exit(130) from None
    typer.echo(f"wrote {path}")


@app.command()
def teach(
    folder: Path = typer.Argument(
        ..., help="session folder: task.toml (or task.json) + recorded CSV demos"
    ),
    once: bool = typer.Option(False, "--once", help="propose one step and exit (never executes)"),
    dry_run: bool = typer.Option(
        False, "--dry-run", help="show the proposal / movement, execute nothing"
    ),
    execute: bool = typer.Option(
        False,
        "--execute",
        help="run robot trials on the task's executor without asking (default: ask)",
    ),
    poll: float = typer.Option(
        0.5, "--poll", min=0.01, metavar="SECONDS", help="seconds between looks for a new CSV file"
    ),
) -> None:
    """Active imitation with a person: each step fits, proposes the next goal, and waits for the demo.

    A robot trial runs only with --execute or after a yes at the prompt; --once and --dry-run never
    execute. Stop any time (Ctrl-C); run again to continue from the files in FOLDER.
    """
    from .teach import teach_step

    def ask(question: str) -> bool:
        try:
            return typer.confirm(question, default=False)
        except typer.Abort:  # no answer (end of input): no consent
            return False

    try:
        while True:
            record = teach_step(
                folder,
                once=once,
                dry_run=dry_run,
                execute=execute,
                confirm=None if once or dry_run else ask,
                poll_s=poll,
                echo=typer.echo,
            )
            if once or dry_run or record.get("stop"):
                break
    except KeyboardInterrupt:
        typer.echo(f"stopped; nothing is lost: run `torchpromp teach {folder}` again to continue")
        raise typer.Exit(130) from None


def main() -> None:  # pragma: no cover - the console-script entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
