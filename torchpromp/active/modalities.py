"""Learning modalities behind one interface, and Alg 3 (choice of modality by EER, eqs 20–24).

A modality proposes a query from the current model (``propose``), predicts how much that query would
reduce the expected epistemic entropy (``expected_entropy_reduction``, evaluated at the most probable
new data point, eq 22 footnote 3) and executes it, returning a new 10-D trajectory (``execute``).
A new modality only has to implement ``propose`` and ``execute``; ``choose_modality`` (Alg 3) never
needs to change.

Modalities
----------
``ImitationModality``
    Alg 1 (or the random / minimum-likelihood baselines): a goal; a demonstrator brings the can there.
``IntrinsicModality``
    Alg 2 (or the random baseline): a robot movement in the PCA plane, executed in the simulator.
``GoalFeedbackModality`` (beyond the paper; its "future work" on human feedback)
    The robot *attempts* the Alg-1 goal with its own MAP movement and the outcome — where the can
    actually landed — is the only feedback: a cheap "goal label" a person can give with one click
    instead of a full demonstration (hindsight relabelling). In simulation the measured can
    trajectory plays the person.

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

from ..optim import available_methods, maximize
from ._space import ee_grid, goal_bounds
from .baselines import min_likelihood_goal, random_goal, random_robot_weights, seed_from
from .eer import expected_entropy, expected_entropy_reduction
from .objectives import ImitationObjective, IntrinsicObjective, _check_alpha, _check_beta, _check_density

__all__ = ["Proposal", "Modality", "ImitationModality", "IntrinsicModality", "GoalFeedbackModality",
           "Choice", "choose_modality", "most_probable", "rate_limit"]


@dataclass
class Proposal:
    """What a modality proposes to do next.

    Attributes
    ----------
    modality: name of the proposing modality.
    query: (q,) the acquisition variable (a goal for IL, PCA coordinates for IM).
    value: acquisition value at ``query`` (NaN for random selection rules).
    w_new: (d,) most probable new data point under the model (robot + object weights).
    robot_trajectory: (T, 7) the robot joint trajectory to execute, for modalities that execute one.
    """

    modality: str
    query: torch.Tensor
    value: float
    w_new: torch.Tensor
    robot_trajectory: torch.Tensor | None = None


def most_probable(mix) -> torch.Tensor:
    """Approximate mode of a (non-batched) Student-t mixture: the component mean of highest density."""
    candidates = mix.loc.detach()
    return candidates[mix.log_prob(candidates).argmax()]


def _joint_weights(model, robot_weights: torch.Tensor) -> torch.Tensor:
    """Full weights: the given robot block and the MAP object block given it."""
    robot, obj = model.block_index("robot"), model.block_index("object")
    w = model.weights_.new_empty(model.weights_.shape[-1])
    w[robot] = robot_weights
    w[obj] = most_probable(model.condition_on_block("robot", robot_weights, part="full"))
    return w


def _full_given_goal(model, goal: torch.Tensor, noise: float = 1e-9) -> torch.Tensor:
    """Most probable full weights ``(d,)`` given the final object (x, y) = ``goal`` (eq 22 footnote 3).

    The predictive is pushed through ``[I ; A]`` (weights and the goal via-point) and conditioned on
    the goal; ``noise`` (a ``1e-9`` jitter on every output) keeps the rank-deficient map invertible.
    """
    A = model.via_point_map(-1, "object", (0, 1))
    d = A.shape[-1]
    joint = model.predictive_.affine(torch.cat([torch.eye(d, dtype=A.dtype, device=A.device), A]), noise=noise)
    return most_probable(joint.condition([d, d + 1], goal))


def rate_limit(traj: torch.Tensor, max_step: torch.Tensor) -> torch.Tensor:
    """Follow ``traj (T, n)`` with steps no larger than ``max_step (n,)`` (velocity limit × dt).

    Where the trajectory is slow enough it is returned unchanged; where it is too fast the
    follower lags and catches up. The time of every step (and so the release step) is kept.
    """
    out = traj.clone()
    for t in range(1, traj.shape[0]):
        out[t] = out[t - 1] + (traj[t] - out[t - 1]).clamp(-max_step, max_step)
    return out


def _execute_robot(env, robot_traj: torch.Tensor, joint_limits: torch.Tensor | None,
                   max_step: torch.Tensor | None) -> torch.Tensor:
    """Clip ``(T, 7)`` to the joint limits, rate-limit it, roll it out -> measured ``(T, 10)``."""
    if joint_limits is not None:
        robot_traj = torch.minimum(torch.maximum(robot_traj, joint_limits[0]), joint_limits[1])
    if max_step is not None:
        robot_traj = rate_limit(robot_traj, max_step)
    return torch.as_tensor(env.rollout(robot_traj), dtype=robot_traj.dtype)


class Modality(abc.ABC):
    """One way of getting a new trajectory. Subclasses implement ``propose`` and ``execute``.

    Attributes
    ----------
    name: short identifier used in results.
    price: cost of one query in nats of expected entropy (cost-aware arbitration; 0 = paper).
    is_demonstration: whether a query costs a human demonstration (counted in the results).
    """

    name: str = "modality"
    price: float = 0.0
    is_demonstration: bool = False

    @abc.abstractmethod
    def propose(self, model, generator: torch.Generator) -> Proposal:
        """Choose the next query from the fitted ``model``."""

    @abc.abstractmethod
    def execute(self, proposal: Proposal) -> torch.Tensor:
        """Carry the proposal out -> a new trajectory ``(T, 10)`` (7 joints + can xyz)."""

    def expected_entropy_reduction(self, model, proposal: Proposal, goal_grid=None, **kwargs) -> float:
        """Eq 23/24: EER of the proposal's most probable new data point."""
        return float(expected_entropy_reduction(model, proposal.w_new, goal_grid=goal_grid, **kwargs))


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


def _check_optimizer(optimizer: str) -> str:
    return _check_choice(optimizer, "optimizer", available_methods())


def _alg1_goal(model, goal_space, alpha: float, optimizer: str,
               generator: torch.Generator) -> tuple[torch.Tensor, float]:
    """Alg 1: the goal ``(2,)`` of maximal epistemic entropy lower bound, and that maximum."""
    objective = ImitationObjective(model, goal_space, alpha=alpha)
    goal, value = maximize(objective, objective.bounds, method=optimizer, seed=seed_from(generator))
    return goal.detach(), float(value)


class ImitationModality(Modality):
    """Ask a demonstrator for the goal chosen by Alg 1 (or by a baseline rule).

    Parameters
    ----------
    oracle:
        Anything with ``demonstrate(goal (2,)) -> (T, 10)``, e.g. ``sim.DatabaseOracle``.
    selection:
        ``"active"`` (Alg 1), ``"random"`` (uniform goal) or ``"min_likelihood"``.
    goal_space, alpha:
        Goal box and Chernoff exponent.
    optimizer:
        Method of ``torchpromp.optim.maximize`` (``"gradient"``, ``"botorch"``, ``"tpe"``, ``"gp-bo"``,
        ``"random"``).
    price:
        Price of a demonstration in nats (0 = the paper's Alg 3).
    """

    name = "imitation"
    is_demonstration = True

    def __init__(self, oracle, selection: Literal["active", "random", "min_likelihood"] = "active",
                 goal_space=None, alpha: float = 0.5, optimizer: str = "gradient", price: float = 0.0) -> None:
        self.oracle = oracle
        self.selection = _check_choice(selection, "selection", ("active", "random", "min_likelihood"))
        self.goal_space = goal_space
        goal_bounds(goal_space)
        self.alpha, self.optimizer, self.price = _check_alpha(alpha), _check_optimizer(optimizer), _check_price(price)

    def _goal(self, model, generator) -> tuple[torch.Tensor, float]:
        if self.selection == "random":
            return random_goal(self.goal_space, generator), float("nan")
        if self.selection == "min_likelihood":
            return min_likelihood_goal(model, self.goal_space, self.optimizer, seed_from(generator)), float("nan")
        return _alg1_goal(model, self.goal_space, self.alpha, self.optimizer, generator)

    def propose(self, model, generator: torch.Generator) -> Proposal:
        goal, value = self._goal(model, generator)
        return Proposal(self.name, goal, value, _full_given_goal(model, goal).detach())

    def execute(self, proposal: Proposal) -> torch.Tensor:
        return torch.as_tensor(self.oracle.demonstrate(proposal.query))


class _RobotTrialModality(Modality):
    """Base of the modalities whose query the robot executes itself (no demonstrator).

    The movement is clipped to the joint limits, rate-limited, and the *measured* joints and can
    positions are returned; trials whose can lands off the model's prediction (or outside the goal
    box) are data, not errors.

    Parameters
    ----------
    env:
        Anything with ``rollout(joint_traj (T, 7)) -> (T, 10)``, e.g. ``sim.PandaThrowEnv()``.
    alpha:
        Chernoff exponent of the acquisition's lower bound.
    optimizer:
        Method of ``torchpromp.optim.maximize``.
    joint_limits:
        ``(2, 7)`` lower / upper joint limits (rad), or None for none.
    velocity_limits, dt:
        ``(7,)`` joint velocity limits (rad/s) and the time step (s): the movement is rate-limited
        to them (pybullet does not enforce URDF velocity limits, docs/design_choices.md#simulator);
        None for none.
    price:
        Price of a trial in nats.
    """

    def __init__(self, env, alpha: float = 0.5, optimizer: str = "gradient", joint_limits=None,
                 velocity_limits=None, dt: float = 1.0 / 240.0, price: float = 0.0) -> None:
        self.env = env
        self.alpha, self.optimizer = _check_alpha(alpha), _check_optimizer(optimizer)
        self.joint_limits = None if joint_limits is None else _float64_copy(joint_limits)
        self.max_step = None if velocity_limits is None else _float64_copy(velocity_limits) * dt
        if self.max_step is not None and not (self.max_step > 0).all():
            raise ValueError("velocity_limits and dt must be positive")
        self.price = _check_price(price)

    def execute(self, proposal: Proposal) -> torch.Tensor:
        return _execute_robot(self.env, proposal.robot_trajectory, self.joint_limits, self.max_step)


class IntrinsicModality(_RobotTrialModality):
    """Execute the robot movement chosen by Alg 2 (or sampled from ``p(w_robot)``) in the simulator.

    Parameters
    ----------
    env:
        Anything with ``rollout(joint_traj (T, 7)) -> (T, 10)``, e.g. ``sim.PandaThrowEnv()``.
    selection:
        ``"active"`` (Alg 2) or ``"random"`` (sample of the marginal robot mixture).
    beta, density, alpha:
        Of ``IntrinsicObjective``.
    optimizer, joint_limits, velocity_limits, dt, price:
        As for every robot-trial modality: the acquisition optimiser, the ``(2, 7)`` joint limits
        (rad), the ``(7,)`` velocity limits (rad/s) and time step (s) of the rate limit (None for
        none), and the price of a trial in nats.
    """

    name = "intrinsic"

    def __init__(self, env, selection: Literal["active", "random"] = "active", beta: float = 1.0,
                 density: Literal["log", "raw"] = "log", alpha: float = 0.5, optimizer: str = "gradient",
                 joint_limits=None, velocity_limits=None, dt: float = 1.0 / 240.0, price: float = 0.0) -> None:
        super().__init__(env, alpha, optimizer, joint_limits, velocity_limits, dt, price)
        self.selection = _check_choice(selection, "selection", ("active", "random"))
        self.beta, self.density = _check_beta(beta), _check_density(density)

    def propose(self, model, generator: torch.Generator) -> Proposal:
        if self.selection == "random":
            robot = random_robot_weights(model, generator)
            query, value = robot.new_full((0,), float("nan")), float("nan")
        else:
            objective = IntrinsicObjective(model, beta=self.beta, density=self.density, alpha=self.alpha)
            query, value = maximize(objective, objective.bounds, method=self.optimizer, seed=seed_from(generator))
            query = query.detach()
            robot = objective.robot_weights(query).detach()
            value = float(value)
        return Proposal(self.name, query, value, _joint_weights(model, robot).detach(),
                        model.basis.trajectory(robot).detach())


class GoalFeedbackModality(_RobotTrialModality):
    """Attempt the Alg-1 goal with the robot's own MAP movement; the landing point is the feedback.

    The proposal is the goal of maximal epistemic entropy (as Alg 1), but instead of a demonstration
    the robot executes ``model.goal_policy(goal)``; the recorded trajectory carries the *achieved*
    can position, i.e. the trial is relabelled with the goal it reached (the cheap correction a
    person gives by pointing at where the can landed). The predicted new data point is the MAP
    movement with the MAP object trajectory given it.

    Parameters
    ----------
    env, alpha, optimizer, joint_limits, velocity_limits, dt, price:
        As for ``IntrinsicModality``.
    goal_space:
        Goal box of the Alg-1 search; defaults to the benchmark's goal rectangle.
    """

    name = "goal_feedback"

    def __init__(self, env, goal_space=None, alpha: float = 0.5, optimizer: str = "gradient",
                 joint_limits=None, velocity_limits=None, dt: float = 1.0 / 240.0, price: float = 0.0) -> None:
        super().__init__(env, alpha, optimizer, joint_limits, velocity_limits, dt, price)
        goal_bounds(goal_space)
        self.goal_space = goal_space

    def propose(self, model, generator: torch.Generator) -> Proposal:
        goal, value = _alg1_goal(model, self.goal_space, self.alpha, self.optimizer, generator)
        robot = model.map_weights(goal).detach()
        return Proposal(self.name, goal, value, _joint_weights(model, robot).detach(),
                        model.basis.trajectory(robot).detach())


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


def _eers(modalities, proposals, model, grid, goal_space, alpha, ee) -> list[float]:
    """EER per proposal; modalities keeping the default EER share one batched refit."""
    default = [i for i, m in enumerate(modalities)
               if type(m).expected_entropy_reduction is Modality.expected_entropy_reduction]
    eers = [0.0] * len(modalities)
    if default:
        batch = torch.stack([proposals[i].w_new for i in default])
        values = expected_entropy_reduction(model, batch, grid, goal_space, alpha, baseline=ee)
        for i, v in zip(default, values.tolist()):
            eers[i] = v
    for i, (m, p) in enumerate(zip(modalities, proposals)):
        if i not in default:
            eers[i] = float(m.expected_entropy_reduction(model, p, grid, goal_space=goal_space, alpha=alpha,
                                                         baseline=ee))
    return eers


def choose_modality(modalities: Sequence[Modality], model, generator: torch.Generator,
                    goal_grid: torch.Tensor | None = None, goal_space=None, alpha: float = 0.5) -> Choice:
    """Alg 3: propose with every modality, compare the EERs of their most probable outcomes.

    ``EE(W)`` is computed once; each proposal's augmented model is refitted with the current
    model's settings and seed (deterministic refits, docs/design_choices.md#active-learning), in
    one batched BGMM fit for the
    modalities that keep the default ``expected_entropy_reduction``.
    """
    if len(modalities) < 1:
        raise ValueError("modalities must hold at least one Modality")
    grid = ee_grid(goal_grid, goal_space)
    proposals = [m.propose(model, generator) for m in modalities]
    ee = expected_entropy(model, grid, goal_space, alpha)
    eers = _eers(modalities, proposals, model, grid, goal_space, alpha, ee)
    scores = [e - m.price for e, m in zip(eers, modalities)]
    order = sorted(range(len(scores)), key=lambda i: -scores[i])
    margin = scores[order[0]] - scores[order[1]] if len(order) > 1 else float("inf")
    best = order[0]
    return Choice(best, modalities[best].name, proposals, eers, scores, margin, ee)
