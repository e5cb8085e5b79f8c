"""Learning modalities behind one interface, and Alg 3 (choice of modality by EER, eqs 20–24).

A modality proposes a query from the current model (``propose``), predicts how much that query would
reduce the expected epistemic entropy (``expected_entropy_reduction``, evaluated at the most probable
new data point, eq 22 footnote 3) and executes it, returning a new trajectory ``(n_steps, D)`` of the
task (``execute``). Every modality takes its layout — robot block, goal, goal box, limits, step
duration, demonstrator and executor — from a :class:`~torchpromp.Task`.
A new modality only has to implement ``propose`` and ``execute``; ``choose_modality`` (Alg 3) never
needs to change.

Modalities
----------
``ImitationModality``
    Alg 1 (or the random / minimum-likelihood baselines): a goal; a demonstrator reaches it.
``IntrinsicModality``
    Alg 2 (or the random baseline): a robot movement in the PCA plane, executed in the simulator.
``GoalFeedbackModality`` (beyond the paper; its "future work" on human feedback)
    The robot *attempts* the Alg-1 goal with its own MAP movement and the outcome — the goal it
    actually reached — is the only feedback: a cheap "goal label" a person can give with one click
    instead of a full demonstration (hindsight relabelling). In simulation the measured trajectory
    plays the person.

Cost-aware arbitration (beyond the paper): each modality has a ``price`` in nats (default 0 — the
paper's Alg 3). ``choose_modality`` picks the largest ``EER - price``: a demonstration is asked
for only when it is expected to remove ``price`` nats more epistemic entropy than a free trial.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np
import torch

from ..limits import MotionCheck, MotionRefused, check_limit_policy, check_motion
from ..optim import available_methods, maximize
from ..task import Task, require_task
from ._space import ee_grid
from .baselines import min_likelihood_goal, random_goal, random_robot_weights, seed_from
from .eer import expected_entropy, expected_entropy_reduction
from .lookahead import (
    full_weights_given_goal,
    full_weights_given_robot,
    lookahead_goal,
    lookahead_movement,
)
from .objectives import (
    ImitationObjective,
    IntrinsicObjective,
    check_alpha,
    check_beta,
    check_density,
)

__all__ = [
    "Proposal",
    "Modality",
    "ImitationModality",
    "IntrinsicModality",
    "GoalFeedbackModality",
    "MODALITIES",
    "make_modality",
    "Choice",
    "choose_modality",
]


@dataclass
class Proposal:
    """What a modality proposes to do next.

    Attributes
    ----------
    modality: name of the proposing modality.
    query: (q,) the acquisition variable (a goal for IL, PCA coordinates for IM).
    value: acquisition value at ``query`` (NaN for random selection rules).
    w_new: (d,) most probable new data point under the model (the weights of all blocks).
    robot_trajectory: (T, n_robot) the robot trajectory to execute, for modalities that execute one.
    """

    modality: str
    query: torch.Tensor
    value: float
    w_new: torch.Tensor
    robot_trajectory: torch.Tensor | None = None


class Modality(abc.ABC):
    """One way of getting a new trajectory. Subclasses implement ``propose`` and ``execute``.

    Attributes
    ----------
    name: short identifier used in results.
    price: cost of one query in nats of expected entropy (cost-aware arbitration; 0 = paper).
    is_demonstration: whether a query costs a human demonstration (counted in the results).
    last_motion: the joint-limit check of the last robot movement ``execute`` ran (a
        :class:`~torchpromp.limits.MotionCheck`; None for demonstrations), put in the records.
    """

    name: str = "modality"
    price: float = 0.0
    is_demonstration: bool = False
    last_motion: MotionCheck | None = None

    @abc.abstractmethod
    def propose(self, model, generator: torch.Generator) -> Proposal:
        """Choose the next query from the fitted ``model``."""

    @abc.abstractmethod
    def execute(self, proposal: Proposal) -> torch.Tensor:
        """Carry the proposal out -> a new trajectory ``(n_steps, D)`` of the task."""

    def expected_entropy_reduction(
        self, model, proposal: Proposal, goal_grid=None, **kwargs
    ) -> float:
        """Eq 23/24: EER of the proposal's most probable new data point (``task`` by default the
        modality's own)."""
        kwargs.setdefault("task", getattr(self, "task", None))
        return float(
            expected_entropy_reduction(model, proposal.w_new, goal_grid=goal_grid, **kwargs)
        )


def _float64_copy(value) -> torch.Tensor:
    """A float64 tensor copy of a tensor, array (read-only ones included) or sequence."""
    if isinstance(value, torch.Tensor):
        return value.detach().to(torch.float64).clone()
    return torch.from_numpy(np.array(value, dtype=np.float64))


def _check_price(price: float) -> float:
    if not float(price) >= 0:
        raise ValueError(f"price must be a number >= 0 (nats); got {price!r}")
    return float(price)


def _check_choice(value: str, name: str, allowed: Sequence[str]) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}")
    return value


def check_optimizer(optimizer: str) -> str:
    """``optimizer`` if it names an acquisition maximiser of :func:`torchpromp.optim.available_methods`;
    ``ValueError`` listing them otherwise."""
    return _check_choice(optimizer, "optimizer", available_methods())


def _alg1_goal(
    model, task: Task, alpha: float, optimizer: str, generator: torch.Generator
) -> tuple[torch.Tensor, float]:
    """Alg 1: the goal ``(q,)`` of maximal epistemic entropy lower bound, and that maximum."""
    objective = ImitationObjective(model, task, alpha=alpha)
    goal, value = maximize(objective, objective.bounds, method=optimizer, seed=seed_from(generator))
    return goal.detach(), float(value)


def _method_or_callable(obj, method: str, name: str, call: str):
    """``obj.<method>`` if it has one, else ``obj`` if callable, else a ``TypeError`` naming ``name``."""
    if hasattr(obj, method):
        return getattr(obj, method)
    if callable(obj):
        return obj
    raise TypeError(f"{name} must have {call} or be callable; got {type(obj).__name__}")


def _demonstrator(oracle, task: Task):
    """``goal -> trajectory``: the oracle's ``demonstrate`` (or the oracle itself), else the task's."""
    if oracle is not None:
        return _method_or_callable(oracle, "demonstrate", "oracle", "demonstrate(goal)")
    if task.demonstrate is None:
        raise ValueError(
            "ImitationModality needs a demonstrator: an oracle, or a task with demonstrate"
        )
    return None


class ImitationModality(Modality):
    """Ask a demonstrator for the goal chosen by Alg 1 (or by a baseline rule).

    Parameters
    ----------
    oracle:
        Anything with ``demonstrate(goal (q,)) -> (n_steps, D)`` (e.g. ``sim.DatabaseOracle``) or
        such a callable; None: the task's ``demonstrate``.
    selection:
        ``"active"`` (Alg 1), ``"random"`` (uniform goal), ``"min_likelihood"`` or ``"lookahead"``
        (beyond the paper: the goal of largest expected entropy reduction over the interior goal
        grid among screened candidates, :func:`~torchpromp.active.lookahead_goal`).
    alpha:
        Chernoff exponent.
    optimizer:
        Method of ``torchpromp.optim.maximize`` (``"newton"``, ``"gradient"``, ``"botorch"``, ``"tpe"``,
        ``"gp-bo"``, ``"random"``).
    price:
        Price of a demonstration in nats (0 = the paper's Alg 3).
    task:
        The :class:`~torchpromp.Task` (goal, box, demonstrator; outputs are checked against its
        layout); keyword-only, required.
    """

    name = "imitation"
    is_demonstration = True

    def __init__(
        self,
        oracle=None,
        selection: Literal["active", "random", "min_likelihood", "lookahead"] = "active",
        alpha: float = 0.5,
        optimizer: str = "newton",
        price: float = 0.0,
        *,
        task: Task,
    ) -> None:
        self.task = require_task(task, "ImitationModality")
        self._demonstrate = _demonstrator(oracle, task)
        self.oracle = oracle
        self.selection = _check_choice(
            selection, "selection", ("active", "random", "min_likelihood", "lookahead")
        )
        self.alpha, self.optimizer, self.price = (
            check_alpha(alpha),
            check_optimizer(optimizer),
            _check_price(price),
        )

    def _goal(self, model, task, generator) -> tuple[torch.Tensor, float]:
        if self.selection == "random":
            return random_goal(task, generator), float("nan")
        if self.selection == "min_likelihood":
            return min_likelihood_goal(model, task, self.optimizer, seed_from(generator)), float(
                "nan"
            )
        goal, value = _alg1_goal(model, task, self.alpha, self.optimizer, generator)
        if self.selection == "lookahead":
            return lookahead_goal(
                model, task, alpha=self.alpha, include=goal, seed=seed_from(generator)
            )
        return goal, value

    def propose(self, model, generator: torch.Generator) -> Proposal:
        task = self.task
        goal, value = self._goal(model, task, generator)
        return Proposal(self.name, goal, value, full_weights_given_goal(model, goal, task).detach())

    def execute(self, proposal: Proposal) -> torch.Tensor:
        if self._demonstrate is None:
            return self.task.run_demonstrate(proposal.query)
        out = self._demonstrate(proposal.query)
        return self.task.check_trajectory(out, "oracle.demonstrate(goal)")


def _executor(env, task: Task):
    """``robot_trajectory -> trajectory``: the env's ``rollout`` (or the env itself), else None (the task's)."""
    if env is not None:
        return _method_or_callable(env, "rollout", "env", "rollout(robot_trajectory)")
    if task.execute is None:
        raise ValueError("a robot-trial modality needs an executor: an env, or a task with execute")
    return None


class _RobotTrialModality(Modality):
    """Base of the modalities whose query the robot executes itself (no demonstrator).

    The movement is checked against the joint limits under ``limit_policy``
    (:func:`torchpromp.limits.check_motion`: refused or re-timed by default, clipped only when
    asked) and the *measured* trajectory is returned; trials that miss the model's prediction (or
    leave the goal box) are data, not errors. A refused movement raises
    :class:`~torchpromp.limits.MotionRefused` and nothing is executed.

    Parameters
    ----------
    env:
        Anything with ``rollout(robot_trajectory (n_steps, n_robot)) -> (n_steps, D)`` (e.g.
        ``sim.PandaThrowEnv()``) or such a callable; None: the task's ``execute``.
    alpha:
        Chernoff exponent of the acquisition's lower bound.
    optimizer:
        Method of ``torchpromp.optim.maximize``.
    joint_limits:
        ``(2, n_robot)`` lower / upper joint limits, or None: the task's.
    velocity_limits, dt:
        ``(n_robot,)`` joint velocity limits (per second) and the step duration (s); None: the
        task's.
    price:
        Price of a trial in nats.
    task:
        The :class:`~torchpromp.Task` (keyword-only, required).
    limit_policy:
        ``"refuse"`` (refuse positions outside the limits, re-time speeds above them) or
        ``"clip"`` (clip and rate-limit); None: the task's ``limit_policy``.
    """

    def __init__(
        self,
        env=None,
        alpha: float = 0.5,
        optimizer: str = "newton",
        joint_limits=None,
        velocity_limits=None,
        dt: float | None = None,
        price: float = 0.0,
        *,
        task: Task,
        limit_policy: str | None = None,
    ) -> None:
        self.task = require_task(task, type(self).__name__)
        self._rollout = _executor(env, task)
        self.env = env
        self.alpha, self.optimizer = check_alpha(alpha), check_optimizer(optimizer)
        if joint_limits is None:
            joint_limits = task.joint_limits
        self.joint_limits = None if joint_limits is None else _float64_copy(joint_limits)
        if velocity_limits is None:
            velocity_limits = task.velocity_limits
        if dt is None and velocity_limits is not None:
            dt = task.dt
        self.velocity_limits = None if velocity_limits is None else _float64_copy(velocity_limits)
        self.dt = 1.0 if dt is None else float(dt)
        if self.velocity_limits is not None and not (
            (self.velocity_limits > 0).all() and self.dt > 0
        ):
            raise ValueError("velocity_limits and dt must be positive")
        if limit_policy is None:
            limit_policy = task.limit_policy
        self.limit_policy = check_limit_policy(limit_policy)
        self.price = _check_price(price)

    def execute(self, proposal: Proposal) -> torch.Tensor:
        self.last_motion = check = check_motion(
            proposal.robot_trajectory,
            self.dt,
            self.joint_limits,
            self.velocity_limits,
            self.limit_policy,
        )
        if not check.ok:
            raise MotionRefused(
                f"{type(self).__name__}: the robot movement was {check.message}; nothing was "
                f"executed (limit_policy 'refuse'; pass limit_policy='clip' to clip movements "
                f"into the limits instead)"
            )
        robot_traj, n = check.trajectory, check.trajectory.shape[0]
        if self._rollout is None:
            return self.task.run_execute(robot_traj)
        out = self._rollout(robot_traj)
        name = "env.rollout(robot_trajectory)"
        if n == self.task.n_steps:
            return self.task.check_trajectory(out, name)
        return self.task.check_retimed(out, n, name)


class IntrinsicModality(_RobotTrialModality):
    """Execute the robot movement chosen by Alg 2 (or sampled from ``p(w_robot)``).

    Parameters
    ----------
    env:
        Anything with ``rollout(robot_trajectory (n_steps, n_robot)) -> (n_steps, D)`` (e.g.
        ``sim.PandaThrowEnv()``) or such a callable; None: the task's ``execute``.
    selection:
        ``"active"`` (Alg 2), ``"random"`` (sample of the marginal robot mixture) or
        ``"lookahead"`` (beyond the paper: among Alg 2's maximiser and Sobol candidates screened
        by its objective, the movement of largest expected entropy reduction over the goal space,
        :func:`~torchpromp.active.lookahead_movement`).
    beta, density, alpha:
        Of ``IntrinsicObjective``.
    optimizer, joint_limits, velocity_limits, dt, price, task, limit_policy:
        As for every robot-trial modality: the acquisition optimiser, the ``(2, n_robot)`` joint
        limits, the ``(n_robot,)`` velocity limits (per second) and step duration (s) (None: the
        task's), the price of a trial in nats, the :class:`~torchpromp.Task`, and what a movement
        outside the limits gets (``"refuse"``: refused or re-timed; ``"clip"``; None: the task's).
    """

    name = "intrinsic"

    def __init__(
        self,
        env=None,
        selection: Literal["active", "random", "lookahead"] = "active",
        beta: float = 1.0,
        density: Literal["log", "raw"] = "log",
        alpha: float = 0.5,
        optimizer: str = "newton",
        joint_limits=None,
        velocity_limits=None,
        dt: float | None = None,
        price: float = 0.0,
        *,
        task: Task | None = None,
        limit_policy: str | None = None,
    ) -> None:
        super().__init__(
            env,
            alpha,
            optimizer,
            joint_limits,
            velocity_limits,
            dt,
            price,
            task=task,
            limit_policy=limit_policy,
        )
        self.selection = _check_choice(selection, "selection", ("active", "random", "lookahead"))
        self.beta, self.density = check_beta(beta), check_density(density)

    def propose(self, model, generator: torch.Generator) -> Proposal:
        task = self.task
        if self.selection == "random":
            robot = random_robot_weights(model, task, generator)
            query, value = robot.new_full((0,), float("nan")), float("nan")
        else:
            objective = IntrinsicObjective(
                model, beta=self.beta, density=self.density, alpha=self.alpha, task=task
            )
            query, value = maximize(
                objective, objective.bounds, method=self.optimizer, seed=seed_from(generator)
            )
            query, value = query.detach(), float(value)
            if self.selection == "lookahead":
                query, value = lookahead_movement(
                    model,
                    task,
                    objective,
                    alpha=self.alpha,
                    include=query,
                    seed=seed_from(generator),
                )
            robot = objective.robot_weights(query).detach()
        return Proposal(
            self.name,
            query,
            value,
            full_weights_given_robot(model, robot, task).detach(),
            model.basis.trajectory(robot).detach(),
        )


class GoalFeedbackModality(_RobotTrialModality):
    """Attempt the Alg-1 goal with the robot's own MAP movement; the goal reached is the feedback.

    The proposal is the goal of maximal epistemic entropy (as Alg 1), but instead of a demonstration
    the robot executes the MAP movement for that goal; the recorded trajectory carries the
    *achieved* goal, i.e. the trial is relabelled with the goal it reached (the cheap correction a
    person gives by pointing at where the object ended up). The predicted new data point is the
    MAP movement with the most probable other blocks given it.

    Parameters
    ----------
    env, alpha, optimizer, joint_limits, velocity_limits, dt, price, task, limit_policy:
        As for ``IntrinsicModality``.
    """

    name = "goal_feedback"

    def __init__(
        self,
        env=None,
        alpha: float = 0.5,
        optimizer: str = "newton",
        joint_limits=None,
        velocity_limits=None,
        dt: float | None = None,
        price: float = 0.0,
        *,
        task: Task,
        limit_policy: str | None = None,
    ) -> None:
        super().__init__(
            env,
            alpha,
            optimizer,
            joint_limits,
            velocity_limits,
            dt,
            price,
            task=task,
            limit_policy=limit_policy,
        )

    def propose(self, model, generator: torch.Generator) -> Proposal:
        task = self.task
        goal, value = _alg1_goal(model, task, self.alpha, self.optimizer, generator)
        robot = model.map_weights(goal, task).detach()
        return Proposal(
            self.name,
            goal,
            value,
            full_weights_given_robot(model, robot, task).detach(),
            model.basis.trajectory(robot).detach(),
        )


#: Modality name -> class; :func:`make_modality` builds one from a task.
MODALITIES: dict[str, type[Modality]] = {
    "imitation": ImitationModality,
    "intrinsic": IntrinsicModality,
    "goal_feedback": GoalFeedbackModality,
}


def make_modality(name: str, task: Task, selection: str = "active", **options) -> Modality:
    """The modality ``name`` (a key of :data:`MODALITIES`) for ``task``, its data from the task's callables.

    ``options`` are keyword arguments of the modality (``alpha``, ``optimizer``, ``price``, and
    ``beta`` / ``density`` for ``"intrinsic"``); ``selection`` is ignored by ``"goal_feedback"``.
    A demonstrator or executor other than the task's may be given as ``oracle=`` / ``env=``.
    """
    if name not in MODALITIES:
        raise ValueError(
            f"modality must be one of {', '.join(map(repr, MODALITIES))}; got {name!r}"
        )
    if not isinstance(task, Task):
        raise TypeError(f"task must be a torchpromp.Task; got {type(task).__name__}")
    cls = MODALITIES[name]
    if cls is not GoalFeedbackModality:
        options["selection"] = selection
    return cls(task=task, **options)


@dataclass
class Choice:
    """Result of Alg 3.

    Attributes
    ----------
    index, name: the chosen modality.
    proposals: one ``Proposal`` per modality (same order as given).
    eers: expected entropy reductions (nats), one per modality.
    scores: ``eer - price`` per modality (what is compared).
    margin: best score minus the second best (small = a near tie; report it).
    expected_entropy: ``EE(W)`` of the current model.
    """

    index: int
    name: str
    proposals: list[Proposal]
    eers: list[float]
    scores: list[float]
    margin: float
    expected_entropy: float


def _eers(modalities, proposals, model, grid, task, alpha, ee) -> list[float]:
    """EER per proposal; modalities keeping the default EER share one batched refit."""
    default = [
        i
        for i, m in enumerate(modalities)
        if type(m).expected_entropy_reduction is Modality.expected_entropy_reduction
    ]
    eers = [0.0] * len(modalities)
    if default:
        batch = torch.stack([proposals[i].w_new for i in default])
        values = expected_entropy_reduction(model, batch, grid, task, alpha, baseline=ee)
        for i, v in zip(default, values.tolist()):
            eers[i] = v
    for i, (m, p) in enumerate(zip(modalities, proposals)):
        if i not in default:
            eers[i] = float(
                m.expected_entropy_reduction(model, p, grid, task=task, alpha=alpha, baseline=ee)
            )
    return eers


def session_task(task, modalities) -> Task:
    """The task of an Alg-3 call (:func:`choose_modality`, :class:`~torchpromp.active.Learner`):
    ``task``, else the first modality's; ``TypeError`` where there is none."""
    if task is None:
        task = next(
            (m.task for m in modalities if isinstance(getattr(m, "task", None), Task)), None
        )
    return require_task(task, "choose_modality")


def choose_modality(
    modalities: Sequence[Modality],
    model,
    generator: torch.Generator,
    goal_grid: torch.Tensor | None = None,
    task: Task | None = None,
    alpha: float = 0.5,
) -> Choice:
    """Alg 3: propose with every modality, compare the EERs of their most probable outcomes.

    ``EE(W)`` is computed once (over ``goal_grid (G, q)``, by default the task's
    :func:`~torchpromp.active.default_ee_grid`); each proposal's augmented model is refitted with
    the current model's settings and seed (deterministic refits), in one batched BGMM fit for the
    modalities that keep the default ``expected_entropy_reduction``. ``task=None``: the first
    modality's task.
    """
    if len(modalities) < 1:
        raise ValueError("modalities must hold at least one Modality")
    task = session_task(task, modalities)
    grid = ee_grid(goal_grid, task)
    proposals = [m.propose(model, generator) for m in modalities]
    ee = expected_entropy(model, grid, task, alpha)
    eers = _eers(modalities, proposals, model, grid, task, alpha, ee)
    scores = [e - m.price for e, m in zip(eers, modalities)]
    order = sorted(range(len(scores)), key=lambda i: -scores[i])
    margin = scores[order[0]] - scores[order[1]] if len(order) > 1 else float("inf")
    best = order[0]
    return Choice(best, modalities[best].name, proposals, eers, scores, margin, ee)
