"""The xArm reach as one :class:`torchpromp.Task`: its layout, goal box, limits and data sources.

Examples
--------
>>> import torchpromp as tp
>>> from torchpromp.sim.xarm.task import xarm_reach_task
>>> task = xarm_reach_task()
>>> task.blocks, task.goal, tuple(task.goal_bounds.shape), task.n_steps
({'joints': 6, 'tool': 3}, Goal(block='tool', dims=(0, 1, 2), step=-1, phase=None), (2, 3), 90)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ...task import Task
from .env import (
    DT,
    JOINT_LOWER,
    JOINT_UPPER,
    N_STEPS,
    VELOCITY_LIMITS,
    XARM_BLOCKS,
    XARM_GOAL,
    XARM_ROBOT,
    XArmReachEnv,
    goal_box,
)
from .cost import reach_cost
from .oracle import XArmOracle

__all__ = ["XARM_BLOCKS", "XARM_GOAL", "XARM_ROBOT", "shared_xarm_env", "xarm_reach_task"]


_ENV: XArmReachEnv | None = None


def shared_xarm_env() -> XArmReachEnv:
    """This process's reusable xArm environment (built on first use)."""
    global _ENV
    if _ENV is None:
        _ENV = XArmReachEnv()
    return _ENV


def _demonstrator(demonstrator: Any):
    if demonstrator is None:
        return None
    if isinstance(demonstrator, str):
        if demonstrator != "live":
            raise ValueError(
                f"demonstrator must be 'live', an oracle, a callable or None; got {demonstrator!r}"
            )
        return XArmOracle(shared_xarm_env()).demonstrate
    if hasattr(demonstrator, "demonstrate"):
        return demonstrator.demonstrate
    if callable(demonstrator):
        return demonstrator
    raise TypeError(
        "demonstrator must be 'live', an oracle with demonstrate(goal), a callable or None; "
        f"got {type(demonstrator).__name__}"
    )


def _executor(env: Any):
    if env is None:
        return None
    if isinstance(env, str):
        if env != "shared":
            raise ValueError(f"env must be 'shared', an environment, or None; got {env!r}")
        return lambda robot_trajectory: shared_xarm_env().rollout(robot_trajectory)
    if hasattr(env, "rollout"):
        return env.rollout
    raise TypeError(
        f"env must be 'shared', an environment with rollout(joint_traj) or None; "
        f"got {type(env).__name__}"
    )


def _cost(grid: int, sobol: int | None):
    def cost(model: Any) -> dict:
        """Mean final tool-to-goal distance (m) on the ``grid**3`` goal grid, its interior grid
        and (if asked) ``sobol`` Sobol goals."""
        env, policy = shared_xarm_env(), model
        out = {
            "task_cost": reach_cost(policy, "grid", grid, env=env).mean,
            "task_cost_interior": reach_cost(policy, "interior", grid, env=env).mean,
        }
        if sobol is not None:
            out["task_cost_sobol"] = reach_cost(policy, "sobol", sobol, env=env).mean
        return out

    return cost


def xarm_reach_task(
    demonstrator: Any = "live",
    env: Any = "shared",
    cost_grid: int | None = 3,
    cost_sobol: int | None = None,
) -> Task:
    """The xArm 6 reaching a 3-D goal with its tool point, as a :class:`~torchpromp.Task`.

    Blocks ``joints`` (6 joint angles) and ``tool`` (the tool point's xyz); the goal is the tool
    point at the last step, in the box :func:`~torchpromp.sim.xarm.goal_box`; 90 steps of 1/60 s;
    the URDF's joint position and velocity limits.

    Parameters
    ----------
    demonstrator:
        ``"live"`` (:class:`~torchpromp.sim.xarm.oracle.XArmOracle` in this process's
        environment), an oracle with ``demonstrate(goal)``, a callable, or None (no imitation).
    env:
        ``"shared"`` (this process's :class:`~torchpromp.sim.xarm.XArmReachEnv`), an environment
        with ``rollout(joint_traj)``, or None (no robot trials).
    cost_grid:
        Points per axis of the task-cost grids (``task_cost`` on the ``cost_grid**3`` grid with
        edges, ``task_cost_interior`` on the interior grid, in metres), or None for no cost.
    cost_sobol:
        Also report ``task_cost_sobol`` on that many Sobol goals (None: not).
    """
    limits = torch.as_tensor(np.stack([JOINT_LOWER, JOINT_UPPER]), dtype=torch.float64)
    return Task(
        blocks=dict(XARM_BLOCKS),
        robot=XARM_ROBOT,
        goal=XARM_GOAL,
        goal_bounds=goal_box(),
        n_steps=N_STEPS,
        dt=DT,
        joint_limits=limits,
        velocity_limits=torch.as_tensor(np.array(VELOCITY_LIMITS), dtype=torch.float64),
        demonstrate=_demonstrator(demonstrator),
        execute=_executor(env),
        cost=None if cost_grid is None else _cost(cost_grid, cost_sobol),
        name="xarm_reach",
        limit_policy="clip",
    )  # as the Panda task: trials clipped into the URDF limits
