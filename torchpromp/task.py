"""A learning task: the layout of its trajectories, its goal box, its limits and where data comes from.

A :class:`Task` is data. The active-learning layer (:mod:`torchpromp.active`) and the experiments read
everything task-specific from it — the ordered state blocks of a recorded trajectory, which block the
robot commands, which dimensions of which block at which time step are the goal, the goal box, the
number of steps, the step duration and the robot's limits — and never name a block or a column.
The optional callables say how new data is obtained: ``demonstrate(goal)`` (a person, an oracle, a
database), ``execute(robot_trajectory)`` (a robot or a simulator) and ``cost(model)`` (evaluation).

Boxes are ``(2, q)`` tensors everywhere in the package: row 0 the lower corner, row 1 the upper
corner (the layout of :func:`torchpromp.optim.maximize`'s ``bounds``).

Examples
--------
>>> import torch, torchpromp as tp
>>> from torchpromp.task import box_grid
>>> task = tp.Task(blocks={"robot": 2, "object": 2}, robot="robot", goal=("object", (0, 1)),
...                goal_bounds=torch.tensor([[-1.0, -1.0], [1.0, 1.0]]), n_steps=50)
>>> task.goal_size, task.n_dims, task.goal_columns.tolist()
(2, 4, [2, 3])
>>> task.goal
Goal(block='object', dims=(0, 1), step=-1, phase=None)
>>> box_grid(task.goal_bounds, 3).shape
torch.Size([9, 2])
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import torch

from ._validation import DEFAULT_DTYPE, as_float_tensor, check_box, check_finite, check_int
from .layout import Goal, Layout
from .limits import check_limit_policy, retime

__all__ = ["Task", "as_box", "box_grid", "goal_set", "require_task"]


# ----------------------------------------------------------------------------------------- boxes


def as_box(bounds: Any, name: str = "bounds", dtype: torch.dtype = DEFAULT_DTYPE) -> torch.Tensor:
    """Validate a box ``(2, q)``: row 0 the lower corner, row 1 the upper corner -> float tensor copy.

    Raises ``ValueError`` naming ``name`` for another shape (with a hint where it looks like a table
    of ``(lower, upper)`` pairs), non-finite entries or a lower edge that is not strictly below the
    upper one.
    """
    return check_box(bounds, name, dtype)


def box_grid(bounds: torch.Tensor, n: int, interior: bool = False) -> torch.Tensor:
    """Regular grid of ``n`` points per axis over a box ``bounds (2, q)`` -> ``(n**q, q)``, first axis major.

    ``interior=False``: ``n >= 2`` evenly spaced values per axis, edges and corners included;
    ``interior=True``: the centres of an ``n**q`` partition of the box (``n >= 1``), none on the
    boundary.
    """
    bounds = as_box(
        bounds,
        "bounds",
        dtype=bounds.dtype
        if isinstance(bounds, torch.Tensor) and bounds.is_floating_point()
        else DEFAULT_DTYPE,
    )
    n = check_int(n, "grid size", 1 if interior else 2)
    lo, hi = bounds[0], bounds[1]
    q = bounds.shape[1]
    if interior:
        offsets = torch.arange(n, dtype=bounds.dtype, device=bounds.device) + 0.5
        axes = [lo[j] + (hi[j] - lo[j]) * offsets / n for j in range(q)]
    else:
        axes = [torch.linspace(float(lo[j]), float(hi[j]), n, dtype=bounds.dtype) for j in range(q)]
    return torch.cartesian_prod(*axes).reshape(-1, q)


def goal_set(
    bounds: torch.Tensor, n: int, kind: Literal["grid", "interior", "sobol"] = "grid", seed: int = 0
) -> torch.Tensor:
    """Evaluation or expectation goals over a box ``bounds (2, q)`` -> ``(G, q)``, for any ``q``.

    ``kind="grid"``: :func:`box_grid` with ``n`` points per axis (``G = n**q``, edges included);
    ``"interior"``: the cell centres of that grid; ``"sobol"``: a fixed-size set of ``G = n``
    scrambled Sobol points (seeded, so the same set every call) — for large ``q``, where ``n**q``
    grows too fast.
    """
    if kind in ("grid", "interior"):
        return box_grid(bounds, n, interior=kind == "interior")
    if kind != "sobol":
        raise ValueError(f"kind must be 'grid', 'interior' or 'sobol'; got {kind!r}")
    box = as_box(bounds, "bounds")
    n = check_int(n, "number of goals", 1)
    engine = torch.quasirandom.SobolEngine(
        box.shape[1], scramble=True, seed=check_int(seed, "seed")
    )
    u = engine.draw(n, dtype=box.dtype)
    return box[0] + u * (box[1] - box[0])


# ----------------------------------------------------------------------------------------- task


def _check_callable(value: Any, name: str) -> Any:
    if value is not None and not callable(value):
        raise TypeError(f"Task.{name} must be a callable or None; got {type(value).__name__}")
    return value


@dataclasses.dataclass(frozen=True, eq=False)
class Task:
    """Description of a learning task (validated on construction; fields are read-only).

    Parameters
    ----------
    blocks:
        Ordered mapping ``name -> width``: a recorded trajectory ``(n_steps, D)`` is the
        concatenation of the blocks' state dimensions in this order (``D = sum of widths``).
    robot:
        The block the robot commands (its joint positions); ``execute`` takes a trajectory of it.
    goal:
        A :class:`~torchpromp.Goal` (block, block-relative dims, one step), or ``(block, dims)``
        read as ``Goal(block, dims)`` at the last step; ``q = len(dims)``. The block must differ
        from ``robot``. After construction it is a :class:`~torchpromp.Goal`.
    goal_bounds:
        ``(2, q)`` goal box: row 0 the lower corner, row 1 the upper corner.
    n_steps:
        Steps per trajectory ``T`` (>= 2).
    dt:
        Step duration in seconds (sets the velocity limit per step).
    joint_limits:
        ``(2, n_robot)`` lower / upper joint position limits of the robot block, or None.
    velocity_limits:
        ``(n_robot,)`` joint speed limits (units per second, > 0), or None.
    demonstrate:
        ``goal (q,) -> trajectory (n_steps, D)``: a demonstrator (imitation needs it).
    execute:
        ``robot_trajectory (n, n_robot) -> trajectory (n, D)``: the robot or a simulator,
        returning what was measured (intrinsic motivation and goal feedback need it); ``n`` is
        ``n_steps``, or more for a movement slowed down for the velocity limits (see
        ``limit_policy``).
    cost:
        ``model -> dict`` of metrics (floats), recorded while learning.
    name:
        A short name for results and messages.
    limit_policy:
        What a robot trial outside the limits gets (:func:`torchpromp.limits.check_motion`):
        ``"refuse"`` (default) refuses positions outside ``joint_limits`` and re-times (slows down)
        movements faster than ``velocity_limits``; ``"clip"`` clips the positions and rate-limits
        the speeds. The records of every robot trial say what was done.

    Raises
    ------
    ValueError
        Naming the field: an unknown block, goal dims outside their block, a box of another
        shape or with lower >= upper, limits of the wrong shape, a bad goal step / ``dt``.
    TypeError
        A callable field that is not callable.
    """

    blocks: Mapping[str, int]
    robot: str
    goal: Goal | tuple[str, Sequence[int]]
    goal_bounds: torch.Tensor
    n_steps: int
    dt: float = 1.0
    joint_limits: torch.Tensor | None = None
    velocity_limits: torch.Tensor | None = None
    demonstrate: Callable[[torch.Tensor], Any] | None = None
    execute: Callable[[torch.Tensor], Any] | None = None
    cost: Callable[[Any], Mapping[str, float]] | None = None
    name: str = "task"
    limit_policy: str = "refuse"
    layout: Layout = dataclasses.field(init=False, repr=False)

    def __post_init__(self) -> None:
        put = object.__setattr__
        if not isinstance(self.blocks, Mapping):
            raise TypeError(
                f"Task.blocks must be a mapping name -> width (or a Layout); got {self.blocks!r}"
            )
        layout = Layout(self.blocks, "Task.blocks")
        blocks = dict(layout)
        put(self, "blocks", blocks)
        put(self, "layout", layout)
        if self.robot not in blocks:
            raise ValueError(
                f"Task.robot must name one of the blocks {list(blocks)}; got {self.robot!r}"
            )
        try:
            goal = Goal.of(self.goal)
        except TypeError:
            raise ValueError(
                f"Task.goal must be a Goal or (block, dims), e.g. ('object', (0, 1)); got {self.goal!r}"
            ) from None
        goal = goal.validate(layout, "Task.goal")
        if goal.phase is not None or not isinstance(goal.step, int):
            raise ValueError(
                f"Task.goal must be read at one step (Goal(block, dims, step=...)); got {goal!r}"
            )
        if goal.block == self.robot:
            raise ValueError(f"Task.goal block must differ from the robot block {self.robot!r}")
        put(self, "goal", goal)
        q = len(goal.dims)
        put(self, "goal_bounds", as_box(self.goal_bounds, "Task.goal_bounds"))
        if self.goal_bounds.shape[1] != q:
            raise ValueError(
                f"Task.goal_bounds must be (2, {q}) for the {q} goal dims; "
                f"got shape {tuple(self.goal_bounds.shape)}"
            )
        width = self.goal_bounds[1] - self.goal_bounds[0]
        if not bool(torch.isfinite(width).all()):
            raise ValueError(
                f"Task.goal_bounds: the box's width upper - lower overflows to "
                f"{width.tolist()} (float64 holds up to {torch.finfo(width.dtype).max:.3g}); "
                f"give a box of finite width, in units where its numbers are moderate"
            )
        put(self, "n_steps", check_int(self.n_steps, "Task.n_steps", 2))
        if not -self.n_steps <= goal.step < self.n_steps:
            raise ValueError(
                f"Task.goal step must be an integer step in [-{self.n_steps}, {self.n_steps}); "
                f"got {goal.step!r}"
            )
        if isinstance(self.dt, bool) or not (
            isinstance(self.dt, numbers.Real) and math.isfinite(self.dt) and self.dt > 0
        ):
            raise ValueError(f"Task.dt must be a finite number of seconds > 0; got {self.dt!r}")
        put(self, "dt", float(self.dt))
        n_robot = blocks[self.robot]
        if self.joint_limits is not None:
            limits = as_float_tensor(self.joint_limits, "Task.joint_limits", dtype=DEFAULT_DTYPE)
            if limits.shape != (2, n_robot):
                raise ValueError(
                    f"Task.joint_limits must be (2, {n_robot}) (lower row, upper row) for the "
                    f"robot block {self.robot!r}; got shape {tuple(limits.shape)}"
                )
            put(self, "joint_limits", as_box(limits, "Task.joint_limits"))
        if self.velocity_limits is not None:
            vel = as_float_tensor(
                self.velocity_limits, "Task.velocity_limits", dtype=DEFAULT_DTYPE
            ).clone()
            if vel.shape != (n_robot,):
                raise ValueError(
                    f"Task.velocity_limits must be ({n_robot},) for the robot block "
                    f"{self.robot!r}; got shape {tuple(vel.shape)}"
                )
            if not (torch.isfinite(vel).all() and (vel > 0).all()):
                raise ValueError(f"Task.velocity_limits must be finite and > 0; got {vel.tolist()}")
            put(self, "velocity_limits", vel)
        for field in ("demonstrate", "execute", "cost"):
            _check_callable(getattr(self, field), field)
        if not isinstance(self.name, str):
            raise TypeError(f"Task.name must be a str; got {type(self.name).__name__}")
        check_limit_policy(self.limit_policy, "Task.limit_policy")

    # ------------------------------------------------------------------ layout
    @property
    def n_dims(self) -> int:
        """State dimensions ``D`` of a recorded trajectory."""
        return self.layout.n_dims

    @property
    def goal_block(self) -> str:
        """Name of the block the goal is read from."""
        return self.goal.block

    @property
    def goal_dims(self) -> tuple[int, ...]:
        """Block-relative dims of the goal (``q`` of them)."""
        return self.goal.dims

    @property
    def goal_time(self) -> int:
        """Step at which the goal is read (negative counts from the end)."""
        return self.goal.step

    @property
    def goal_size(self) -> int:
        """Goal dimension ``q``."""
        return len(self.goal.dims)

    @property
    def robot_size(self) -> int:
        """Width of the robot block (number of joints)."""
        return self.blocks[self.robot]

    def columns(self, block: str) -> torch.LongTensor:
        """State columns of ``block`` in a trajectory ``(n_steps, D)`` (:meth:`Layout.columns`)."""
        return self.layout.columns(self.layout.check(block, "block"))

    @property
    def goal_columns(self) -> torch.LongTensor:
        """State columns of the goal dims ``(q,)``."""
        return self.columns(self.goal_block)[list(self.goal_dims)]

    @property
    def max_step(self) -> torch.Tensor | None:
        """Largest joint change per step ``velocity_limits · dt`` ``(n_robot,)``, or None."""
        return None if self.velocity_limits is None else self.velocity_limits * self.dt

    def goal_of(self, trajectories: torch.Tensor) -> torch.Tensor:
        """The goal reached by ``trajectories (..., n_steps, D)`` -> ``(..., q)``."""
        return trajectories[..., self.goal_time, self.goal_columns]

    def outcome(self, trajectory: torch.Tensor) -> torch.Tensor:
        """The whole goal block at the goal step of ``trajectory (..., n_steps, D)`` -> ``(..., width)``."""
        return trajectory[..., self.goal_time, self.columns(self.goal_block)]

    def robot_part(self, trajectories: torch.Tensor) -> torch.Tensor:
        """The robot block of ``trajectories (..., n_steps, D)`` -> ``(..., n_steps, n_robot)``."""
        return trajectories[..., self.columns(self.robot)]

    def grid(self, n: int, interior: bool = False) -> torch.Tensor:
        """Regular goal grid ``(n**q, q)`` over the goal box (see :func:`box_grid`)."""
        return box_grid(self.goal_bounds, n, interior)

    # ------------------------------------------------------------------ checked data
    def check_trajectory(self, trajectory: Any, name: str = "trajectory") -> torch.Tensor:
        """``trajectory`` as a float64 ``(n_steps, D)`` tensor, or ``ValueError`` naming ``name``."""
        try:
            traj = as_float_tensor(trajectory, name, dtype=DEFAULT_DTYPE)
        except TypeError as exc:
            raise ValueError(str(exc)) from exc
        if traj.shape != (self.n_steps, self.n_dims):
            raise ValueError(
                f"{name} must have shape (n_steps, D) = ({self.n_steps}, {self.n_dims}) "
                f"(blocks {self.blocks}); got {tuple(traj.shape)}"
            )
        check_finite(traj, name)
        return traj.detach().clone()

    def check_trajectories(self, trajectories: Any, name: str = "trajectories") -> torch.Tensor:
        """``trajectories`` as float64 ``(N, n_steps, D)`` (a tensor or a list of ``(n_steps, D)``)."""
        if isinstance(trajectories, (list, tuple)):
            if not trajectories:
                raise ValueError(f"{name} must hold at least one trajectory")
            return torch.stack(
                [self.check_trajectory(t, f"{name}[{i}]") for i, t in enumerate(trajectories)]
            )
        trajs = as_float_tensor(trajectories, name, dtype=DEFAULT_DTYPE)
        if trajs.dim() != 3 or trajs.shape[1:] != (self.n_steps, self.n_dims):
            raise ValueError(
                f"{name} must have shape (N, n_steps, D) = (N, {self.n_steps}, {self.n_dims}); "
                f"got {tuple(trajs.shape)}"
            )
        return check_finite(trajs, name).detach().clone()

    def check_goal(self, goal: Any, name: str = "goal") -> torch.Tensor:
        """``goal`` as a float64 ``(q,)`` tensor, or ``ValueError`` naming ``name``."""
        g = as_float_tensor(goal, name, dtype=DEFAULT_DTYPE)
        if g.shape != (self.goal_size,):
            raise ValueError(
                f"{name} must have shape ({self.goal_size},) (goal dims {self.goal_dims} of "
                f"block {self.goal_block!r}); got {tuple(g.shape)}"
            )
        return check_finite(g, name)

    def run_demonstrate(self, goal: Any) -> torch.Tensor:
        """Call ``demonstrate(goal (q,))`` and check its output ``(n_steps, D)``.

        Raises ``ValueError`` when the task has no demonstrator or the demonstrator returns
        another shape or a NaN; exceptions of the demonstrator itself pass through unchanged.
        """
        if self.demonstrate is None:
            raise ValueError(
                f"task {self.name!r} has no demonstrate callable (Task.demonstrate is None)"
            )
        goal = self.check_goal(goal)
        return self.check_trajectory(self.demonstrate(goal.clone()), "Task.demonstrate(goal)")

    def run_execute(self, robot_trajectory: Any) -> torch.Tensor:
        """Call ``execute(robot_trajectory (n, n_robot))`` and check its output ``(n, D)`` -> ``(n_steps, D)``.

        ``n`` is ``n_steps``, or more for a movement re-timed (slowed down) for the velocity limits
        (:func:`torchpromp.limits.check_motion`): its measured ``(n, D)`` is resampled onto the
        ``n_steps`` phases of the task (linear interpolation, first and last samples kept).
        """
        if self.execute is None:
            raise ValueError(f"task {self.name!r} has no execute callable (Task.execute is None)")
        robot = as_float_tensor(robot_trajectory, "robot_trajectory", dtype=DEFAULT_DTYPE)
        if robot.dim() != 2 or robot.shape[0] < self.n_steps or robot.shape[1] != self.robot_size:
            raise ValueError(
                f"robot_trajectory must have shape (n, {self.robot_size}) with n >= n_steps = "
                f"{self.n_steps}; got {tuple(robot.shape)}"
            )
        name = "Task.execute(robot_trajectory)"
        if robot.shape[0] == self.n_steps:
            return self.check_trajectory(self.execute(robot.detach().clone()), name)
        return self.check_retimed(self.execute(robot.detach().clone()), robot.shape[0], name)

    def check_retimed(self, trajectory: Any, n: int, name: str = "trajectory") -> torch.Tensor:
        """A measured ``trajectory (n, D)`` of a re-timed movement, resampled onto the task's
        ``n_steps`` phases -> float64 ``(n_steps, D)``, or ``ValueError`` naming ``name``."""
        try:
            traj = as_float_tensor(trajectory, name, dtype=DEFAULT_DTYPE)
        except TypeError as exc:
            raise ValueError(str(exc)) from exc
        if traj.shape != (n, self.n_dims):
            raise ValueError(
                f"{name} must have shape (n, D) = ({n}, {self.n_dims}) for a movement re-timed to "
                f"{n} steps (blocks {self.blocks}); got {tuple(traj.shape)}"
            )
        return retime(check_finite(traj, name).detach(), self.n_steps)

    def run_cost(self, model: Any) -> dict:
        """Call ``cost(model)`` and check that it returns a mapping (``TypeError`` otherwise)."""
        if self.cost is None:
            return {}
        result = self.cost(model)
        if not isinstance(result, Mapping):
            raise TypeError(
                f"Task.cost(model) must return a dict of metrics; got {type(result).__name__}"
            )
        return dict(result)

    # ------------------------------------------------------------------ model
    def make_model(self, n_basis: int = 30, random_state: int | None = 0, **options: Any):
        """An unfitted :class:`~torchpromp.BayesianProMP` for this task's blocks and steps.

        ``n_basis`` RBFs per dimension (paper 30) and the defaults of
        :class:`~torchpromp.BayesianProMP` (a component rule and priors taken from the data, so
        the fit follows the data's units) unless ``options`` (any
        :class:`~torchpromp.BayesianProMP` keyword) say otherwise; the paper's model is
        ``make_model(**torchpromp.promp.PAPER_MODEL)`` (its component rule and priors, in metres
        and radians), as the paper experiments build it.
        """
        from .basis import RBFBasis
        from .promp import BayesianProMP

        return BayesianProMP(
            RBFBasis(n_basis=n_basis, n_steps=self.n_steps),
            blocks=dict(self.blocks),
            random_state=random_state,
            **options,
        )

    def replace(self, **changes: Any) -> Task:
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)


def require_task(task: Any, caller: str) -> Task:
    """``task`` if it is a :class:`Task`, else ``TypeError`` naming ``caller``: the active layer reads
    the layout, the goal and its box from a task and assumes none."""
    if not isinstance(task, Task):
        raise TypeError(
            f"{caller}: task must be a torchpromp.Task (its blocks, robot block, goal and goal "
            f"box); got {type(task).__name__}"
        )
    return task
