"""Teaching with a person in the loop: ``torchpromp teach FOLDER``, one step at a time.

A teaching session lives in one folder, so it can stop at any moment and continue later:

- ``task.toml`` (or ``task.json``): the task — blocks, robot block, goal block / dims / box,
  duration, the model's grid and basis, optional joint limits and an optional executor;
- ``*.csv``: the demonstrations recorded so far, one file per demonstration (the layout of
  :mod:`torchpromp.demos`: a ``time`` column in seconds, then one column per state dimension);
  robot trials run by the executor are saved beside them as ``trial_*.csv``;
- ``teach/``: what the driver writes — ``proposal.json`` (the current request), one picture per
  step ``step_NNN.png`` and ``log.jsonl`` (one line per step).

Each step rebuilds everything from the folder (deterministically: the same files give the same
proposal), fits the model, proposes the next goal by Alg 1 — or, when the task has an executor,
the modality by Alg 3 — prints it, draws the goal space with the data, the model's goal
marginal and the proposal, and then waits for the person's new CSV file (``--once``: exits
instead, for scripts and other programs). Nothing but the person's files holds data, so Ctrl-C or
a kill loses nothing, and a restart continues where the session stopped.

Nothing moves without consent: a robot trial proposed for the task's executor is shown (the
movement and its limit check) and executed only when the person asked for execution —
``execute=True`` (``--execute``) or a yes at the confirmation prompt (``confirm``). ``--once`` and
``--dry-run`` never execute. Movements are checked against the task's joint position and velocity
limits first, with the policy of :func:`torchpromp.active.learn`
(:func:`torchpromp.limits.check_motion`): a position outside the limits refuses the movement; a
velocity above its limit slows the whole movement down (time scaling, the path unchanged);
clipping happens only with ``limits.policy = "clip"`` in the task file. The log says which.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ._imports import import_object
from ._io import atomic_write
from .active import Learner, full_weights_given_robot, task_modalities
from ._validation import check_int
from .demos import Demonstrations, load_csv
from .limits import LIMIT_POLICIES, MotionCheck, check_motion
from .task import Task

__all__ = [
    "TeachingTask",
    "goal_space_figure",
    "load_teaching_task",
    "motion_figure",
    "resample",
    "teach_step",
]

TASK_FILES = ("task.toml", "task.json")
OUT_DIR = "teach"


class Pending(Exception):
    """Raised inside a step to stop it after the proposal was written (``--once`` /
    ``--dry-run``, a refused or unconfirmed robot trial)."""


@dataclass(frozen=True)
class TeachingTask:
    """A :class:`~torchpromp.Task` read from a folder's task file, plus the teaching settings.

    Attributes
    ----------
    task:
        The task (blocks, robot, goal, goal box, steps, ``dt = duration / (n_steps - 1)``, the
        joint position / velocity limits of the robot block and their ``limit_policy``).
    duration:
        Seconds of one movement on the model's grid.
    n_basis:
        RBFs per dimension.
    seed:
        Seed of the model and of the proposals.
    goal_units:
        Unit of the goal dims, for the picture (e.g. ``"m"``).
    executor:
        ``"module:function"`` of ``f(robot_trajectory (n, n_robot), dt) -> states (n, D)``, or None;
        the module is looked for in the session folder, then the working directory.
    path:
        The task file.
    columns:
        The CSV state columns ``block.index`` in order.
    strategy:
        ``"active"`` (Alg 3; the default with an executor), ``"imitation"`` (Alg 1; the default
        without) or ``"intrinsic"`` (robot trials only, Alg 2).
    """

    task: Task
    duration: float
    n_basis: int = 10
    seed: int = 0
    goal_units: str = ""
    executor: str | None = None
    path: Path | None = None
    columns: list[str] = field(default_factory=list)
    strategy: str = "imitation"

    def load_executor(self) -> Callable[[np.ndarray, float], Any] | None:
        """The executor function, its module looked for in the session folder, then the working
        directory, then the rest of ``sys.path``; ``None`` without an executor."""
        if self.executor is None:
            return None
        folders = [] if self.path is None else [self.path.parent]
        try:
            return import_object(self.executor, "executor", folders=[*folders, Path.cwd()])
        except ValueError as exc:
            raise ValueError(f"{self.path}: {exc}") from None


def _read_task_file(folder: Path) -> tuple[Path, dict]:
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise ValueError(
            f"the session folder {folder} {what}: create it and write {TASK_FILES[0]} there "
            f"(see docs: 'Bring your own data')"
        )
    for name in TASK_FILES:
        path = folder / name
        if path.exists():
            break
    else:
        raise ValueError(
            f"{folder} has no task file: write {TASK_FILES[0]} or {TASK_FILES[1]} "
            f"(see docs: 'Bring your own data')"
        )
    text = path.read_text()
    if path.suffix == ".json":
        try:
            return path, json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}, line {exc.lineno}: {exc.msg}") from None
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        raise ValueError(
            f"{path}: reading TOML needs Python >= 3.11; write task.json instead"
        ) from None
    try:
        return path, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: {exc}") from None


def load_teaching_task(folder: str | Path) -> TeachingTask:
    """Read and validate ``FOLDER/task.toml`` (or ``task.json``); errors name the file and the key.

    Keys: ``blocks`` (table ``name = width`` in column order), ``robot``, ``goal`` (``block``,
    ``dims``, ``low``, ``high``, optional ``units``), ``duration`` (s), optional ``n_steps``
    (default 100), ``n_basis`` (10), ``seed`` (0), ``name``, ``limits`` (``position_low``,
    ``position_high``, ``velocity``, ``policy`` = ``"refuse"`` (default) or ``"clip"``) and
    ``executor`` (``"module:function"``).
    """
    folder = Path(folder)
    path, raw = _read_task_file(folder)

    def need(table: dict, key: str, where: str = "") -> Any:
        if key not in table:
            raise ValueError(f"{path}: missing key {where + key!r}")
        return table[key]

    def integer(key: str, default: int, minimum: int) -> int:
        value = raw.get(key, default)
        if isinstance(value, float) and value.is_integer():
            value = int(value)  # JSON / TOML 100.0 is the count 100; 2.5 is not a count
        return check_int(value, f"{path}: {key!r}", minimum)

    def numbers(table: dict, key: str, where: str, size: int, what: str) -> np.ndarray:
        value = need(table, key, where)
        if (
            not isinstance(value, (list, tuple))
            or len(value) != size
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        ):
            raise ValueError(
                f"{path}: {where + key!r} must be a list of {size} numbers ({what}); got {value!r}"
            )
        out = np.asarray(value, dtype=np.float64)
        if not np.isfinite(out).all():
            raise ValueError(f"{path}: {where + key!r} must be finite; got {value!r}")
        return out

    try:
        blocks = need(raw, "blocks")
        if not isinstance(blocks, dict):
            raise ValueError(  # noqa: TRY004 - a malformed file is a bad value
                f"{path}: 'blocks' must be a table name = width, e.g. [blocks] arm = 2"
            )
        goal = need(raw, "goal")
        if not isinstance(goal, dict):
            msg = f"{path}: 'goal' must be a table with block, dims, low, high"
            raise ValueError(msg)  # noqa: TRY004 - a malformed file is a bad value
        duration = need(raw, "duration")
        if (
            isinstance(duration, bool)
            or not isinstance(duration, (int, float))
            or not (math.isfinite(duration) and duration > 0)
        ):
            raise ValueError(
                f"{path}: 'duration' must be a number of seconds > 0 (e.g. 2.0); got {duration!r}"
            )
        duration = float(duration)
        n_steps = integer("n_steps", 100, 2)
        n_basis = integer("n_basis", 10, 1)
        seed = integer("seed", 0, 0)
        dims = need(goal, "dims", "goal.")
        if not isinstance(dims, (list, tuple)):
            raise ValueError(  # noqa: TRY004 - a malformed file is a bad value
                f"{path}: 'goal.dims' must be a list of dims of the goal block; got {dims!r}"
            )
        corner = f"one per goal dim {list(dims)}"
        box = torch.tensor(
            np.stack(
                [
                    numbers(goal, "low", "goal.", len(dims), corner),
                    numbers(goal, "high", "goal.", len(dims), corner),
                ]
            )
        )
        limits = raw.get("limits", {}) or {}
        if not isinstance(limits, dict):
            raise ValueError(  # noqa: TRY004 - a malformed file is a bad value
                f"{path}: 'limits' must be a table with position_low, position_high, velocity, "
                f"policy"
            )
        robot = need(raw, "robot")
        n_robot = blocks.get(robot) if isinstance(robot, str) else None
        per_joint = f"one per joint of the robot block {robot!r}"
        jl = vl = None
        if "position_low" in limits or "position_high" in limits:
            if not isinstance(n_robot, int):
                raise ValueError(f"{path}: 'robot' must name one of the blocks {list(blocks)}")
            jl = np.stack(
                [
                    numbers(limits, "position_low", "limits.", n_robot, per_joint),
                    numbers(limits, "position_high", "limits.", n_robot, per_joint),
                ]
            )
            if not (jl[0] < jl[1]).all():
                raise ValueError(
                    f"{path}: limits.position_low must be below limits.position_high in every "
                    f"joint; got {jl[0].tolist()} and {jl[1].tolist()}"
                )
        if "velocity" in limits:
            if not isinstance(n_robot, int):
                raise ValueError(f"{path}: 'robot' must name one of the blocks {list(blocks)}")
            vl = numbers(limits, "velocity", "limits.", n_robot, per_joint + ", per second")
            if not (vl > 0).all():
                raise ValueError(
                    f"{path}: 'limits.velocity' must hold numbers > 0 (per second); got "
                    f"{vl.tolist()}"
                )
        policy = limits.get("policy", "refuse")
        if policy not in LIMIT_POLICIES:
            raise ValueError(
                f"{path}: 'limits.policy' must be one of {LIMIT_POLICIES} ('refuse': refuse "
                f"positions outside the limits and slow down movements that are too fast; "
                f"'clip': clip them); got {policy!r}"
            )
        task = Task(
            blocks={str(k): v for k, v in blocks.items()},
            robot=robot,
            goal=(need(goal, "block", "goal."), tuple(dims)),
            goal_bounds=box,
            n_steps=n_steps,
            dt=duration / (n_steps - 1),
            name=str(raw.get("name", folder.name)),
            joint_limits=None if jl is None else torch.from_numpy(jl),
            velocity_limits=None if vl is None else torch.from_numpy(vl),
            limit_policy=policy,
        )
        executor = raw.get("executor")
        if executor is not None and (not isinstance(executor, str) or ":" not in executor):
            raise ValueError(f"{path}: 'executor' must be 'module:function'; got {executor!r}")
        strategy = raw.get("strategy", "active" if executor is not None else "imitation")
        valid = ("active", "imitation", "intrinsic") if executor is not None else ("imitation",)
        if strategy not in valid:
            raise ValueError(
                f"{path}: 'strategy' must be one of {valid} (robot trials need an "
                f"executor); got {strategy!r}"
            )
    except (TypeError, ValueError) as exc:
        if str(path) in str(exc):
            raise
        raise ValueError(f"{path}: {exc}") from exc
    columns = [f"{name}.{i}" for name, width in task.blocks.items() for i in range(width)]
    return TeachingTask(
        task,
        duration,
        n_basis,
        seed,
        str(goal.get("units", "")),
        executor,
        path,
        columns,
        strategy,
    )


# ------------------------------------------------------------------------------------ data
def resample(times: np.ndarray, values: np.ndarray, n_steps: int) -> np.ndarray:
    """Linear interpolation of a recorded demo onto ``n_steps`` equally spaced phases ``(n_steps,
    D)``."""
    phase = (times - times[0]) / (times[-1] - times[0])
    grid = np.linspace(0.0, 1.0, n_steps)
    return np.stack([np.interp(grid, phase, values[:, j]) for j in range(values.shape[1])], -1)


def _load_checked(path: Path, tt: TeachingTask) -> tuple[np.ndarray, np.ndarray]:
    """One CSV demonstration ``(times (T,), values (T, D))``, its columns checked against the task
    (errors name the file)."""
    t, values, columns = load_csv(path)
    if columns != tt.columns:
        raise ValueError(
            f"{path}, line 1: columns {columns}; the task {tt.path.name} expects "
            f"{tt.columns} (after 'time')"
        )
    return t, values


def _recorded(
    folder: Path, tt: TeachingTask
) -> tuple[list[str], list[tuple[np.ndarray, np.ndarray]], torch.Tensor | None]:
    """File names, the demos as recorded ``[(times (T_i,), values (T_i, D))]`` and the same demos
    resampled onto the task's step grid ``(N, n_steps, D)`` (for goals and pictures), checked
    against the task: each file's columns against the task's (so that an error names the file at
    fault)."""
    files = sorted(folder.glob("*.csv"))
    if not files:
        return [], [], None
    times, trajs = [], []
    for path in files:
        t, values = _load_checked(path, tt)
        times.append(t)
        trajs.append(values)
    demos = Demonstrations(trajs, times, tt.columns, dict(tt.task.blocks), [p.name for p in files])
    recorded = list(zip(demos.times, demos.trajectories))
    grid = [resample(t, x, tt.task.n_steps) for t, x in recorded]
    return demos.names, recorded, torch.tensor(np.stack(grid))


# ------------------------------------------------------------------------------------ picture
def goal_space_figure(
    tt: TeachingTask, goals: np.ndarray, proposal: np.ndarray | None, model=None, title: str = ""
):
    """Matplotlib figure of the goal space: the box, the demos' goals, the goal marginal, the
    proposal.

    The goal marginal is the model's predictive density of the goal dims at the goal step (a
    Student-t mixture, pushed through the basis); with more than two goal dims the first two are
    drawn. Returns the figure (the caller saves it).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    task = tt.task
    box = task.goal_bounds.numpy()
    names = [
        f"{task.goal_block}.{d}" + (f" ({tt.goal_units})" if tt.goal_units else "")
        for d in task.goal_dims
    ]
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    two_d = box.shape[1] >= 2
    if two_d:
        pad = 0.1 * (box[1, :2] - box[0, :2])
        xs = np.linspace(box[0, 0] - pad[0], box[1, 0] + pad[0], 80)
        ys = np.linspace(box[0, 1] - pad[1], box[1, 1] + pad[1], 80)
        if model is not None:
            marginal = _goal_marginal(model, task)
            X, Y = np.meshgrid(xs, ys)
            pts = torch.tensor(np.stack([X.ravel(), Y.ravel()], -1))
            dens = marginal.log_prob(pts).exp().reshape(X.shape).detach().numpy()
            cs = ax.contourf(X, Y, dens, levels=12, cmap="Blues", alpha=0.8)
            fig.colorbar(cs, ax=ax, label="goal marginal density")
            ax.plot([], [], color=plt.get_cmap("Blues")(0.7), lw=6, label="model's goal marginal")
        ax.add_patch(
            Rectangle(
                box[0, :2],
                *(box[1, :2] - box[0, :2]),
                fill=False,
                ls="--",
                color="k",
                label="goal box",
            )
        )
        if len(goals):
            ax.scatter(
                goals[:, 0],
                goals[:, 1],
                c="tab:orange",
                edgecolor="k",
                zorder=3,
                label=f"goals reached by the {len(goals)} demonstrations",
            )
        if proposal is not None:
            ax.scatter(
                [proposal[0]],
                [proposal[1]],
                marker="*",
                s=300,
                c="tab:red",
                edgecolor="k",
                zorder=4,
                label="proposed next goal",
            )
        ax.set_xlim(xs[0], xs[-1])
        ax.set_ylim(ys[0], ys[-1])
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
    else:
        xs = np.linspace(box[0, 0], box[1, 0], 200)
        if model is not None:
            marginal = _goal_marginal(model, task)
            ax.plot(
                xs,
                marginal.log_prob(torch.tensor(xs[:, None])).exp().detach().numpy(),
                color="tab:blue",
                label="model's goal marginal",
            )
        ax.axvspan(box[0, 0], box[1, 0], color="grey", alpha=0.15, label="goal box")
        if len(goals):
            ax.plot(
                goals[:, 0],
                np.zeros(len(goals)),
                "o",
                color="tab:orange",
                label=f"goals reached by the {len(goals)} demonstrations",
            )
        if proposal is not None:
            ax.plot([proposal[0]], [0.0], "*", ms=18, color="tab:red", label="proposed next goal")
        ax.set_xlabel(names[0])
        ax.set_ylabel("goal marginal density")
    ax.set_title(title or f"{task.name}: goal space")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=8)
    fig.tight_layout()
    return fig


def _goal_marginal(model, task: Task):
    """Predictive t-mixture of the first (up to) two goal dims at the goal step."""
    A = model.via_point_map(dataclasses.replace(task.goal, dims=task.goal_dims[:2]))
    return model.predictive_.affine(A)


# ------------------------------------------------------------------------------------ one step
def _make_model(tt: TeachingTask, recorded: list[tuple[np.ndarray, np.ndarray]]):
    """The learner's model factory: a ``BayesianProMP`` fitted to the first ``N`` demos *as recorded*
    (their own time stamps and lengths, ``recorded`` in file order, which the step extends with the
    person's new file) — the learner's ``(N, n_steps, D)`` data only says how many there are."""
    from .basis import RBFBasis
    from .promp import BayesianProMP

    basis = RBFBasis(n_basis=tt.n_basis, n_steps=tt.task.n_steps)

    def make(data: torch.Tensor):
        demos = recorded[: data.shape[0]]
        return BayesianProMP(
            basis, blocks=dict(tt.task.blocks), n_components="bic", random_state=tt.seed
        ).fit([values for _, values in demos], times=[times for times, _ in demos])

    return make


def _write_json(path: Path, payload: dict) -> None:
    with atomic_write(path, "w") as handle:
        json.dump(payload, handle, indent=2)


def motion_figure(tt: TeachingTask, check: MotionCheck, proposed: np.ndarray, title: str = ""):
    """Figure of a robot movement: the proposed and the checked joint positions, with the limits."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    dt = tt.task.dt
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    colours = plt.get_cmap("tab10")
    for j in range(proposed.shape[1]):
        ax.plot(
            np.arange(proposed.shape[0]) * dt,
            proposed[:, j],
            color=colours(j),
            ls=":",
            label=f"{tt.task.robot}.{j} proposed",
        )
        ax.plot(
            np.arange(check.trajectory.shape[0]) * dt,
            check.trajectory[:, j].numpy(),
            color=colours(j),
            label=f"{tt.task.robot}.{j} to execute" if check.ok else None,
        )
        if tt.task.joint_limits is not None:
            ax.axhline(
                float(tt.task.joint_limits[0, j]),
                color=colours(j),
                lw=0.8,
                ls="--",
                label="joint limits" if j == 0 else None,
            )
            ax.axhline(float(tt.task.joint_limits[1, j]), color=colours(j), lw=0.8, ls="--")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint position")
    ax.set_title(title or f"{tt.task.name}: robot movement — {check.message[:60]}")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=3, fontsize=7)
    fig.tight_layout()
    return fig


class _Step:
    """The callbacks of one step: show the proposal, then wait for / stop before / execute it."""

    def __init__(
        self,
        folder: Path,
        tt: TeachingTask,
        data,
        names,
        recorded,
        once: bool,
        dry_run: bool,
        execute: bool,
        confirm: Callable[[str], bool] | None,
        poll_s: float,
        timeout_s: float | None,
        echo,
    ) -> None:
        self.folder, self.tt, self.data, self.names = folder, tt, data, names
        self.recorded = recorded  # (times, values) per file, as the model fits them
        self.once, self.dry_run, self.poll_s, self.timeout_s, self.echo = (
            once,
            dry_run,
            poll_s,
            timeout_s,
            echo,
        )
        self.consent, self.confirm = execute, confirm
        self.step = len(names)
        self.record: dict[str, Any] = {"step": self.step, "n_data": self.step, "files": list(names)}
        self.learner = None

    @property
    def current_model(self):
        return self.learner.model if self.learner is not None else None

    def _picture(self, marker: np.ndarray | None, what: str) -> Path:
        import matplotlib.pyplot as plt

        task = self.tt.task
        goals = (
            task.goal_of(self.data).numpy()
            if self.data is not None
            else np.zeros((0, task.goal_size))
        )
        title = f"{task.name}, step {self.step}: {self.step} recorded, next: {what}"
        fig = goal_space_figure(self.tt, goals, marker, self.current_model, title)
        picture = self.folder / OUT_DIR / f"step_{self.step:03d}.png"
        fig.savefig(picture, dpi=100)
        plt.close(fig)
        self.record["picture"] = str(picture)
        return picture

    def demonstrate(self, goal: torch.Tensor) -> torch.Tensor:
        tt, task = self.tt, self.tt.task
        self.record.update(modality="imitation", goal=[float(g) for g in goal])
        self.record.setdefault("rule", "Alg 1")
        picture = self._picture(goal.numpy(), "a demonstration")
        _write_json(self.folder / OUT_DIR / "proposal.json", self.record)
        self.echo(
            f"step {self.step}: please demonstrate goal {task.goal_block}{list(task.goal_dims)} = "
            f"{np.round(goal.numpy(), 4).tolist()} and save it as a CSV file in {self.folder} "
            f"(columns time,{','.join(tt.columns)}); picture: {picture}"
        )
        if self.once or self.dry_run:
            raise Pending
        new = _wait_for_new_file(
            self.folder, tt, set(self.names), self.poll_s, self.timeout_s, self.echo
        )
        self.record["new_file"] = new
        self.echo(f"step {self.step}: got {new}")
        t, values = _load_checked(self.folder / new, tt)
        self.recorded.append((t, values))
        return torch.tensor(resample(t, values, task.n_steps))

    def execute(self, robot_trajectory: torch.Tensor) -> torch.Tensor:
        import matplotlib.pyplot as plt

        tt, task = self.tt, self.tt.task
        proposed = robot_trajectory.detach().numpy()
        check = check_motion(
            proposed, task.dt, task.joint_limits, task.velocity_limits, task.limit_policy
        )
        self.record.update(
            modality="intrinsic", rule=self.record.get("rule", "Alg 3"), **check.record()
        )
        self.record["executed"] = False
        model = self.current_model
        expected = None
        if model is not None:
            # the outcome Alg 3 expects of the trial: the most probable other blocks given the
            # robot's weights, read at the goal (as the look-ahead rules read it)
            w_robot = model.basis.fit(torch.as_tensor(proposed))
            weights = full_weights_given_robot(model, w_robot, task)
            expected = (model.via_point_map(task) @ weights).detach().numpy()
            self.record["expected_goal"] = expected.tolist()
        picture = self._picture(expected, "a robot trial")
        fig = motion_figure(tt, check, proposed, f"{task.name}, step {self.step}: robot movement")
        motion_png = self.folder / OUT_DIR / f"step_{self.step:03d}_motion.png"
        fig.savefig(motion_png, dpi=100)
        plt.close(fig)
        self.record["motion_picture"] = str(motion_png)
        _write_json(self.folder / OUT_DIR / "proposal.json", self.record)
        self.echo(
            f"step {self.step}: robot trial ({check.message}); pictures: {picture}, {motion_png}"
        )
        if not check.ok:
            self.record["stop"] = True
            self.echo(
                f"step {self.step}: the movement was refused and nothing was executed; record a "
                f'demonstration or change the limits (or set policy = "clip" under [limits] to '
                f"clip movements into them), then run again"
            )
            raise Pending
        if self.once or self.dry_run:
            flag = "--dry-run" if self.dry_run else "--once"
            self.echo(
                f"step {self.step}: {flag}: not executed; run `torchpromp teach {self.folder} "
                f"--execute` to execute it"
            )
            raise Pending
        if not self.consent and not (
            self.confirm is not None
            and self.confirm(f"step {self.step}: execute this movement on the robot?")
        ):
            self.record["stop"] = True
            self.echo(
                f"step {self.step}: not executed (no consent); run `torchpromp teach "
                f"{self.folder} --execute`, answer yes at the prompt, or record a demonstration"
            )
            raise Pending
        self.record["executed"] = True
        states = np.asarray(
            tt.load_executor()(check.trajectory.numpy().copy(), task.dt), dtype=np.float64
        )
        if states.shape != (check.trajectory.shape[0], task.n_dims):
            raise ValueError(
                f"the executor {tt.executor!r} returned shape {states.shape}; expected "
                f"({check.trajectory.shape[0]}, {task.n_dims}) measured states"
            )
        stamps = np.arange(states.shape[0]) * task.dt
        trial = self.folder / f"trial_{self.step:03d}.csv"
        with atomic_write(trial, "w") as handle:
            handle.write(",".join(["time", *tt.columns]) + "\n")
            for t, row in zip(stamps, states):
                handle.write(",".join(repr(float(v)) for v in (t, *row)) + "\n")
        self.record["new_file"] = trial.name
        self.echo(f"step {self.step}: executed; measured states saved as {trial.name}")
        self.recorded.append((stamps, states))
        return torch.tensor(resample(stamps, states, task.n_steps))


def teach_step(
    folder: str | Path,
    *,
    once: bool = False,
    dry_run: bool = False,
    execute: bool = False,
    confirm: Callable[[str], bool] | None = None,
    poll_s: float = 0.5,
    timeout_s: float | None = None,
    echo: Callable[[str], None] = print,
) -> dict:
    """One teaching step in ``folder``: fit, propose, show, then wait for (or stop before) the data.

    The step is one :meth:`torchpromp.active.Learner.step` of a learner rebuilt from the folder's
    files (seed ``task seed + number of files``), with the task's ``demonstrate`` showing the
    proposal and waiting for the person's file, and its ``execute`` checking and running robot
    trials. The model is fitted to the demonstrations as recorded (each with its own time stamps
    and length). With fewer than 2 files there is no model yet: the goal is drawn uniformly from
    the goal box (seeded).

    Parameters
    ----------
    folder:
        The session folder (task file + CSV demonstrations).
    once:
        Return after writing the proposal instead of waiting for the person's new file.
    dry_run:
        Show what would happen (the proposal, a robot movement and its limit check) and execute
        nothing; implies ``once``.
    execute:
        Consent to run robot trials on the task's executor without asking. Without it (the
        default) a robot trial runs only when ``confirm`` says yes; ``once`` and ``dry_run``
        never execute (and cannot be combined with ``execute``).
    confirm:
        ``question -> bool`` asked before each robot trial when ``execute`` is False (the
        command line's prompt); None: no robot trial is executed.
    poll_s, timeout_s:
        How often to look for a new file, and how long to wait at most (None: forever).

    Returns
    -------
    dict
        The step's record (also in ``teach/log.jsonl``): ``step``, ``n_data``, ``modality``,
        ``rule``, ``goal`` (or ``expected_goal`` and ``motion`` of a robot trial), ``picture``,
        and ``new_file`` once the data came in; ``stop`` when the loop should not go on; for a
        robot trial ``motion``, ``time_scale``, ``clipped``, ``refused`` (the limit check) and
        ``executed``.
    """
    if execute and (once or dry_run):
        raise ValueError(
            "execute=True (--execute) cannot be combined with once (--once) or dry_run "
            "(--dry-run): those never execute"
        )
    folder = Path(folder)
    tt = load_teaching_task(folder)
    (folder / OUT_DIR).mkdir(exist_ok=True)
    names, recorded, data = _recorded(folder, tt)
    n = len(names)
    ctx = _Step(
        folder, tt, data, names, recorded, once, dry_run, execute, confirm, poll_s, timeout_s, echo
    )
    try:
        if n < 2:
            gen = torch.Generator().manual_seed(tt.seed + n)
            box = tt.task.goal_bounds
            u = torch.rand(tt.task.goal_size, generator=gen, dtype=torch.float64)
            ctx.record["rule"] = "uniform (fewer than 2 recorded)"
            ctx.demonstrate(box[0] + (box[1] - box[0]) * u)
        else:
            executor = tt.load_executor()
            task = tt.task.replace(  # the step's execute checks the limits, shows and asks
                demonstrate=ctx.demonstrate,
                execute=ctx.execute if executor is not None else None,
                joint_limits=None,
                velocity_limits=None,
            )
            ctx.record["rule"] = {"active": "Alg 3", "imitation": "Alg 1", "intrinsic": "Alg 2"}[
                tt.strategy
            ]
            ctx.learner = Learner(
                task,
                data,
                task_modalities(task),
                tt.strategy,
                make_model=_make_model(tt, recorded),
                seed=tt.seed + n,
            )
            ctx.record["n_components"] = ctx.learner.model.n_components_
            ctx.learner.step()
    except Pending:
        pass
    record = ctx.record
    if once or dry_run:
        record.setdefault("stop", False)
    _append_log(folder / OUT_DIR, record)
    return record


def _append_log(out: Path, record: dict) -> None:
    log = out / "log.jsonl"
    lines = log.read_text().splitlines() if log.exists() else []
    lines = [
        line for line in lines if json.loads(line).get("step") != record["step"]
    ]  # a rerun replaces
    lines.append(json.dumps(record))
    with atomic_write(log, "w") as handle:
        handle.write("\n".join(lines) + "\n")


def _wait_for_new_file(
    folder: Path,
    tt: TeachingTask,
    known: set[str],
    poll_s: float,
    timeout_s: float | None,
    echo: Callable[[str], None],
) -> str:
    """The name of the first new CSV file of ``folder`` that is a valid demonstration of the task.

    A file that does not load is read again at the next look (it may be half-written); once it
    stayed unchanged between two looks and still does not load, its error is shown (once).
    """
    start = _time.monotonic()
    looked: dict[str, tuple[int, int]] = {}  # name -> (size, mtime) of a file that did not load
    told: set[tuple[str, tuple[int, int]]] = set()
    while True:
        for path in sorted(p for p in folder.glob("*.csv") if p.name not in known):
            try:
                _load_checked(path, tt)
                return path.name
            except ValueError as exc:
                info = path.stat()
                stamp = (info.st_size, info.st_mtime_ns)
                if looked.get(path.name) == stamp and (path.name, stamp) not in told:
                    echo(f"{exc} — fix or remove the file; still waiting for a demonstration")
                    told.add((path.name, stamp))
                looked[path.name] = stamp
        if timeout_s is not None and _time.monotonic() - start > timeout_s:
            raise TimeoutError(f"no new demonstration in {folder} after {timeout_s} s")
        _time.sleep(poll_s)
