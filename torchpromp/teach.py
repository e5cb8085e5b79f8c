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

Robot movements for an executor are checked against the task's joint position and velocity
limits first: a position outside the limits refuses the movement; a velocity above its limit
slows the whole movement down (time scaling, the path unchanged) — never a silent clip.
``--dry-run`` shows the movement without executing it.
"""

from __future__ import annotations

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
from .active import Learner, task_modalities
from .demos import load_csv, load_csv_folder
from .task import Task

__all__ = [
    "MotionCheck",
    "TeachingTask",
    "check_motion",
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
    ``--dry-run``)."""


@dataclass(frozen=True)
class TeachingTask:
    """A :class:`~torchpromp.Task` read from a folder's task file, plus the teaching settings.

    Attributes
    ----------
    task:
        The task (blocks, robot, goal, goal box, steps, ``dt = duration / (n_steps - 1)``).
    duration:
        Seconds of one movement on the model's grid.
    n_basis:
        RBFs per dimension.
    seed:
        Seed of the model and of the proposals.
    goal_units:
        Unit of the goal dims, for the picture (e.g. ``"m"``).
    joint_limits: (2, n_robot) or None
        Lower / upper joint positions of the robot block.
    velocity_limits: (n_robot,) or None
        Joint speed limits (per second).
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
    joint_limits: np.ndarray | None = None
    velocity_limits: np.ndarray | None = None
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
    ``position_high``, ``velocity``) and ``executor`` (``"module:function"``).
    """
    folder = Path(folder)
    path, raw = _read_task_file(folder)

    def need(table: dict, key: str, where: str = "") -> Any:
        if key not in table:
            raise ValueError(f"{path}: missing key {where + key!r}")
        return table[key]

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
        duration = float(need(raw, "duration"))
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(
                f"{path}: 'duration' must be a number of seconds > 0; got {raw['duration']!r}"
            )
        n_steps = int(raw.get("n_steps", 100))
        box = torch.tensor(
            [need(goal, "low", "goal."), need(goal, "high", "goal.")], dtype=torch.float64
        )
        task = Task(
            blocks={str(k): v for k, v in blocks.items()},
            robot=need(raw, "robot"),
            goal=(need(goal, "block", "goal."), tuple(need(goal, "dims", "goal."))),
            goal_bounds=box,
            n_steps=n_steps,
            dt=duration / (n_steps - 1),
            name=str(raw.get("name", folder.name)),
        )
        limits = raw.get("limits", {}) or {}
        n_robot = task.blocks[task.robot]
        jl = vl = None
        if "position_low" in limits or "position_high" in limits:
            jl = np.array(
                [need(limits, "position_low", "limits."), need(limits, "position_high", "limits.")],
                dtype=np.float64,
            )
            if jl.shape != (2, n_robot) or not (jl[0] < jl[1]).all():
                raise ValueError(
                    f"{path}: limits.position_low / position_high must each hold {n_robot} numbers "
                    f"(the robot block {task.robot!r}) with low < high"
                )
        if "velocity" in limits:
            vl = np.asarray(limits["velocity"], dtype=np.float64)
            if vl.shape != (n_robot,) or not (vl > 0).all():
                raise ValueError(
                    f"{path}: limits.velocity must hold {n_robot} numbers > 0 (per second)"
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
        int(raw.get("n_basis", 10)),
        int(raw.get("seed", 0)),
        str(goal.get("units", "")),
        jl,
        vl,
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


def _recorded(
    folder: Path, tt: TeachingTask
) -> tuple[list[str], list[tuple[np.ndarray, np.ndarray]], torch.Tensor | None]:
    """File names, the demos as recorded ``[(times (T_i,), values (T_i, D))]`` and the same demos
    resampled onto the task's step grid ``(N, n_steps, D)`` (for goals and pictures), checked
    against the task."""
    if not list(folder.glob("*.csv")):
        return [], [], None
    demos = load_csv_folder(folder, blocks=dict(tt.task.blocks))
    if demos.columns != tt.columns:
        raise ValueError(
            f"{folder / demos.names[0]}, line 1: columns {demos.columns}; the task "
            f"{tt.path.name} expects {tt.columns}"
        )
    recorded = list(zip(demos.times, demos.trajectories))
    trajs = [resample(t, x, tt.task.n_steps) for t, x in recorded]
    return demos.names, recorded, torch.tensor(np.stack(trajs))


# ------------------------------------------------------------------------------------ motions
@dataclass(frozen=True)
class MotionCheck:
    """Outcome of :func:`check_motion`.

    Attributes
    ----------
    ok:
        False when the movement is refused (a joint position outside its limits).
    trajectory: (n', n_robot)
        The movement to execute: the input, or slowed down (``n' >= n`` samples at the same ``dt``).
    time_scale:
        Factor by which the duration grew (1 = unchanged).
    message:
        What was found, for the person.
    """

    ok: bool
    trajectory: np.ndarray
    time_scale: float
    message: str


def check_motion(
    trajectory: Any,
    dt: float,
    joint_limits: np.ndarray | None = None,
    velocity_limits: np.ndarray | None = None,
    margin: float = 1.01,
) -> MotionCheck:
    """Check a robot movement ``(n, n_robot)`` at step ``dt`` (s) against joint limits.

    Positions outside ``joint_limits (2, n_robot)`` refuse it (a path cannot be fixed by timing).
    Finite-difference speeds above ``velocity_limits (n_robot,)`` slow it down: the path is kept
    and re-timed over ``time_scale = margin · max(speed / limit)`` times the duration (linear
    interpolation at the same ``dt``), so that every speed is below its limit. Nothing is clipped.
    """
    q = np.asarray(trajectory, dtype=np.float64)
    if q.ndim != 2 or q.shape[0] < 2:
        raise ValueError(f"trajectory must have shape (n >= 2, n_robot); got {q.shape}")
    if not np.isfinite(q).all():
        return MotionCheck(
            False, q, 1.0, "refused: the movement contains NaN or infinite joint positions"
        )
    if joint_limits is not None:
        low, high = np.asarray(joint_limits)[0], np.asarray(joint_limits)[1]
        below, above = q < low, q > high
        if below.any() or above.any():
            step, joint = np.argwhere(below | above)[0]
            return MotionCheck(
                False,
                q,
                1.0,
                f"refused: joint {joint} reaches {q[step, joint]:.4g} at step {step}, "
                f"outside its limits [{low[joint]:.4g}, {high[joint]:.4g}]",
            )
    if velocity_limits is not None:
        speed = np.abs(np.diff(q, axis=0)) / dt
        ratio = float((speed / np.asarray(velocity_limits)).max())
        if ratio > 1.0:
            scale = margin * ratio
            n_new = math.ceil((q.shape[0] - 1) * scale) + 1
            old = np.linspace(0.0, 1.0, q.shape[0])
            new = np.linspace(0.0, 1.0, n_new)
            slow = np.stack([np.interp(new, old, q[:, j]) for j in range(q.shape[1])], -1)
            return MotionCheck(
                True,
                slow,
                (n_new - 1) / (q.shape[0] - 1),
                f"time-scaled: speeds reached {ratio:.3g}× their limits; the movement now "
                f"takes {(n_new - 1) * dt:.3g} s instead of {(q.shape[0] - 1) * dt:.3g} s",
            )
    return MotionCheck(True, q, 1.0, "within the joint position and velocity limits")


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
    dims = list(task.goal_dims)[:2]
    A = model.via_point_map(task.goal_time, task.goal_block, dims)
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
            check.trajectory[:, j],
            color=colours(j),
            label=f"{tt.task.robot}.{j} to execute" if check.ok else None,
        )
        if tt.joint_limits is not None:
            ax.axhline(
                tt.joint_limits[0, j],
                color=colours(j),
                lw=0.8,
                ls="--",
                label="joint limits" if j == 0 else None,
            )
            ax.axhline(tt.joint_limits[1, j], color=colours(j), lw=0.8, ls="--")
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
        new = _wait_for_new_file(self.folder, set(self.names), self.poll_s, self.timeout_s)
        self.record["new_file"] = new
        self.echo(f"step {self.step}: got {new}")
        t, values, _ = load_csv(self.folder / new)
        self.recorded.append((t, values))
        return torch.tensor(resample(t, values, task.n_steps))

    def execute(self, robot_trajectory: torch.Tensor) -> torch.Tensor:
        import matplotlib.pyplot as plt

        tt, task = self.tt, self.tt.task
        proposed = robot_trajectory.detach().numpy()
        check = check_motion(proposed, task.dt, tt.joint_limits, tt.velocity_limits)
        self.record.update(
            modality="intrinsic",
            rule=self.record.get("rule", "Alg 3"),
            motion=check.message,
            time_scale=check.time_scale,
            refused=not check.ok,
        )
        model = self.current_model
        expected = None
        if model is not None:
            w_robot = model.basis.fit(torch.as_tensor(proposed))
            cond = model.condition_on_block(task.robot, w_robot, output=task.goal_block)
            traj = model.basis.trajectory(cond.mean)  # (n_steps, width of the goal block)
            expected = traj[task.goal_time, list(task.goal_dims)].detach().numpy()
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
                f"demonstration or change the limits, then run again"
            )
            raise Pending
        if self.dry_run:
            self.echo(f"step {self.step}: dry run: not executed")
            raise Pending
        states = np.asarray(tt.load_executor()(check.trajectory.copy(), task.dt), dtype=np.float64)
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
    poll_s, timeout_s:
        How often to look for a new file, and how long to wait at most (None: forever).

    Returns
    -------
    dict
        The step's record (also in ``teach/log.jsonl``): ``step``, ``n_data``, ``modality``,
        ``rule``, ``goal`` (or ``expected_goal`` and ``motion`` of a robot trial), ``picture``,
        and ``new_file`` once the data came in; ``stop`` when the loop should not go on.
    """
    folder = Path(folder)
    tt = load_teaching_task(folder)
    (folder / OUT_DIR).mkdir(exist_ok=True)
    names, recorded, data = _recorded(folder, tt)
    n = len(names)
    ctx = _Step(folder, tt, data, names, recorded, once, dry_run, poll_s, timeout_s, echo)
    try:
        if n < 2:
            gen = torch.Generator().manual_seed(tt.seed + n)
            box = tt.task.goal_bounds
            u = torch.rand(tt.task.goal_size, generator=gen, dtype=torch.float64)
            ctx.record["rule"] = "uniform (fewer than 2 recorded)"
            ctx.demonstrate(box[0] + (box[1] - box[0]) * u)
        else:
            executor = tt.load_executor()
            task = tt.task.replace(
                demonstrate=ctx.demonstrate, execute=ctx.execute if executor is not None else None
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
    folder: Path, known: set[str], poll_s: float, timeout_s: float | None
) -> str:
    start = _time.monotonic()
    while True:
        fresh = sorted(p.name for p in folder.glob("*.csv") if p.name not in known)
        for name in fresh:
            try:
                load_csv(
                    folder / name
                )  # complete and valid: a half-written file is read again later
                return name
            except ValueError:
                pass
        if timeout_s is not None and _time.monotonic() - start > timeout_s:
            raise TimeoutError(f"no new demonstration in {folder} after {timeout_s} s")
        _time.sleep(poll_s)
