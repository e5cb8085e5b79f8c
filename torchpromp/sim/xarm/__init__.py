"""The xArm 6 reaching task (docs/second_task.md).

The environment, its kinematics chain and constants (:mod:`~torchpromp.sim.xarm.env`), an IK
oracle (:mod:`~torchpromp.sim.xarm.oracle`), a cached demonstration database
(:mod:`~torchpromp.sim.xarm.database`), the reach cost (:mod:`~torchpromp.sim.xarm.cost`) and
the :class:`~torchpromp.Task` (:mod:`~torchpromp.sim.xarm.task`).
"""

from .env import (
    DT,
    EFFORTS,
    GOAL_LOWER,
    GOAL_UPPER,
    JOINT_LOWER,
    JOINT_UPPER,
    N_JOINTS,
    N_STEPS,
    START_POSE,
    SUBSTEPS,
    TOOL_LINK,
    URDF_PATH,
    VELOCITY_LIMITS,
    XArmReachEnv,
    check_reach_goals,
    check_xarm_trajectory,
    goal_box,
    tool_position,
    xarm_chain,
)
from .oracle import XArmOracle
from .database import generate_xarm_database, load_xarm_database
from .cost import reach_cost, reach_goals
from .task import XARM_BLOCKS, XARM_GOAL, XARM_ROBOT, xarm_reach_task

__all__ = [
    "DT",
    "EFFORTS",
    "GOAL_LOWER",
    "GOAL_UPPER",
    "JOINT_LOWER",
    "JOINT_UPPER",
    "N_JOINTS",
    "N_STEPS",
    "START_POSE",
    "SUBSTEPS",
    "TOOL_LINK",
    "URDF_PATH",
    "VELOCITY_LIMITS",
    "XARM_BLOCKS",
    "XARM_GOAL",
    "XARM_ROBOT",
    "XArmOracle",
    "XArmReachEnv",
    "check_reach_goals",
    "check_xarm_trajectory",
    "generate_xarm_database",
    "goal_box",
    "load_xarm_database",
    "reach_cost",
    "reach_goals",
    "tool_position",
    "xarm_chain",
    "xarm_reach_task",
]
