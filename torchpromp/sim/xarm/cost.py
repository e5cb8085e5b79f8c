"""Task cost of the xArm reaching task: how close a goal-conditioned policy brings the tool point
to the goals of a 3-D goal set.

Examples
--------
With a goal policy ``goals (n, 3) -> (n, T, 6)``; ``reach_cost(policy)`` takes a 3 x 3 x 3 grid
(edges included), ``goals="interior"`` the centres of a 3 x 3 x 3 partition and ``goals="sobol"``
scrambled Sobol points (64 by default):

>>> from torchpromp import sim
>>> task = sim.xarm_reach_task()
>>> model = task.make_model().fit(sim.load_xarm_database("small").trajectories[:4])
>>> policy = lambda goals: model.goal_policy(goals, task)     # or reach_cost(model, ...)
>>> cost = sim.reach_cost(policy, goals="sobol", n=4)
>>> cost.per_goal.shape, cost.final_positions.shape     # distances (m), final tool points
(torch.Size([4]), torch.Size([4, 3]))
"""

from __future__ import annotations

from typing import Any

import torch

from ...task import goal_set
from ..cost import TaskCost, policy_movements
from .env import N_JOINTS, N_STEPS, XARM_GOAL, XARM_ROBOT, XArmReachEnv, check_reach_goals, goal_box

__all__ = ["GOAL_SETS", "reach_cost", "reach_goals"]

GOAL_SETS = ("grid", "interior", "sobol")


def reach_goals(kind: str = "grid", n: int | None = None, seed: int = 0) -> torch.Tensor:
    """A goal set over the xArm goal box.

    Parameters
    ----------
    kind:
        ``"grid"``: ``n`` evenly spaced values per axis including the edges (``n**3`` goals,
        ``n >= 2``, default 3); ``"interior"``: the centres of an ``n**3`` partition (default 3),
        none on the boundary; ``"sobol"``: ``n`` scrambled Sobol points (default 64) from ``seed``.

    Returns
    -------
    (G, 3) float64 goals (m).
    """
    if kind not in GOAL_SETS:
        raise ValueError(f"kind must be one of {GOAL_SETS}; got {kind!r}")
    return goal_set(goal_box(), (64 if kind == "sobol" else 3) if n is None else n, kind, seed)


def reach_cost(
    model: Any,
    goals: str | Any = "grid",
    n: int | None = None,
    seed: int = 0,
    env: XArmReachEnv | None = None,
) -> TaskCost:
    """Execute the model's movement for each goal and measure the final tool-to-goal distance.

    Parameters
    ----------
    model:
        Object with ``goal_policy(goals (G, 3)) -> (G, T, 6)`` (e.g. a fitted ``BayesianProMP``:
        MAP joint trajectories conditioned on the goals), or such a callable.
    goals:
        A goal-set name of :func:`reach_goals` (with ``n`` and ``seed``), or ``(G, 3)`` goals inside
        the goal box.
    env:
        Environment to execute in (default: a new one, closed afterwards).

    Returns
    -------
    :class:`~torchpromp.sim.TaskCost` with the mean and per-goal 3-D distance (m), the goals and
    the final tool positions ``(G, 3)``.
    """
    goals = (
        reach_goals(goals, n, seed) if isinstance(goals, str) else check_reach_goals(goals, "goals")
    )
    if goals.dim() != 2:
        raise ValueError(f"goals must be (G, 3); got shape {tuple(goals.shape)}")
    trajs = policy_movements(model, goals, N_STEPS, N_JOINTS, XARM_GOAL, XARM_ROBOT)
    own = env is None
    env = XArmReachEnv() if own else env
    try:
        states = env.rollout_many(trajs)
    finally:
        if own:
            env.close()
    final = states[:, -1, N_JOINTS:]
    per_goal = (final - goals).norm(dim=-1)
    return TaskCost(float(per_goal.mean()), per_goal, goals, final)
