"""The Panda can throw as one :class:`torchpromp.Task`: its layout, goal box, limits and data sources."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ...task import Task
from .constants import (
    DT,
    GOAL_BOUNDS,
    JOINT_LOWER,
    JOINT_UPPER,
    N_STEPS,
    PANDA_BLOCKS,
    PANDA_GOAL,
    PANDA_ROBOT,
    VELOCITY_LIMITS,
)

__all__ = ["PANDA_BLOCKS", "PANDA_GOAL", "PANDA_ROBOT", "panda_throw_task"]


def _demonstrator(demonstrator: Any):
    from .database import load_database
    from .oracle import DatabaseOracle

    if demonstrator is None:
        return None
    if isinstance(demonstrator, str):
        return DatabaseOracle(load_database(demonstrator)).demonstrate
    if hasattr(demonstrator, "demonstrate"):
        return demonstrator.demonstrate
    if hasattr(demonstrator, "trajectories") and hasattr(demonstrator, "goals"):
        return DatabaseOracle(demonstrator).demonstrate
    if callable(demonstrator):
        return demonstrator
    raise TypeError(
        "demonstrator must be a database name, a Database, an oracle with demonstrate(goal), "
        f"a callable or None; got {type(demonstrator).__name__}"
    )


def _executor(env: Any):
    if env is None:
        return None
    if env == "shared":
        from ..parallel import shared_env

        return lambda robot_trajectory: shared_env().rollout(robot_trajectory)
    if hasattr(env, "rollout"):
        return env.rollout
    raise TypeError(
        "env must be 'shared', an environment with rollout(joint_traj) or None; "
        f"got {type(env).__name__}"
    )


def _cost(grid: int):
    from .cost import task_cost
    from ..parallel import shared_env

    def cost(model) -> dict:
        """Task cost on the ``grid × grid`` goal grid and on its interior grid (serial rollouts)."""
        return {
            "task_cost": float(task_cost(model, grid=grid, env=shared_env()).mean),
            "task_cost_interior": float(
                task_cost(model, grid=grid, env=shared_env(), interior=True).mean
            ),
        }

    return cost


def panda_throw_task(
    demonstrator: Any = "small", env: Any = "shared", cost_grid: int | None = 5
) -> Task:
    """The paper's benchmark as a :class:`~torchpromp.Task`.

    Blocks ``robot`` (7 joints) and ``object`` (can xyz); the goal is the can's final floor position
    ``(x, y)`` in the box :data:`~torchpromp.sim.panda.constants.GOAL_BOUNDS`; 639 steps of 1/240 s; the
    URDF's joint position and velocity limits.

    Parameters
    ----------
    demonstrator:
        Where demonstrations come from: a database name (``"small"``, ``"full"``) or a
        :class:`~torchpromp.sim.Database` (answered by :class:`~torchpromp.sim.DatabaseOracle`),
        an oracle with ``demonstrate(goal)`` (e.g. :class:`~torchpromp.sim.LiveOracle`), a
        callable, or None (no imitation).
    env:
        ``"shared"`` (this process's :class:`~torchpromp.sim.PandaThrowEnv`), an environment with
        ``rollout(joint_traj)``, or None (no robot trials).
    cost_grid:
        Points per axis of the task-cost grids (``task_cost`` and ``task_cost_interior`` in
        the records), or None for no cost.
    """
    limits = torch.as_tensor(np.stack([JOINT_LOWER, JOINT_UPPER]), dtype=torch.float64)
    return Task(
        blocks=dict(PANDA_BLOCKS),
        robot=PANDA_ROBOT,
        goal=PANDA_GOAL,
        goal_bounds=torch.tensor(GOAL_BOUNDS),
        n_steps=N_STEPS,
        dt=DT,
        joint_limits=limits,
        velocity_limits=torch.as_tensor(np.array(VELOCITY_LIMITS), dtype=torch.float64),
        demonstrate=_demonstrator(demonstrator),
        execute=_executor(env),
        cost=None if cost_grid is None else _cost(cost_grid),
        name="panda_throw",
        limit_policy="clip",  # the paper's experiments clip robot trials into the URDF limits
    )
