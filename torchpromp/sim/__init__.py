"""Simulated tasks: the Franka Emika Panda can throw (paper Section V.A, docs/simulator.md) and the xArm 6 reach.

For each: a pybullet environment, the pytorch-kinematics chain of the same URDF, an oracle
demonstrator, a cached demonstration database and a task cost (the Panda's also parallel
rollouts). The xArm task lives in :mod:`~torchpromp.sim.xarm`, :mod:`~torchpromp.sim.xarm_oracle`,
:mod:`~torchpromp.sim.xarm_database` and :mod:`~torchpromp.sim.xarm_cost`. Needs the ``sim``
extra (``pybullet``, ``pytorch-kinematics``).
"""

from .bullet import JointLimitWarning
from .constants import GOAL_BOUNDS, GOAL_SPACE, N_STEPS, RELEASE_STEP, START_POSE
from .cost import TaskCost, goal_grid, task_cost
from .database import Database, DatabaseError, generate_database, load_database, save_database
from .env import PandaThrowEnv
from .kinematics import can_position, can_velocity, hand_pose, panda_chain
from .oracle import DatabaseOracle, LiveOracle, is_placeable
from .panda_task import PANDA_BLOCKS, panda_throw_task
from .parallel import rollout_many
from .xarm import XArmReachEnv, tool_position, xarm_chain
from .xarm_cost import reach_cost, reach_goals
from .xarm_database import generate_xarm_database, load_xarm_database
from .xarm_oracle import XArmOracle
from .xarm_task import XARM_BLOCKS, xarm_reach_task

__all__ = [
    "GOAL_BOUNDS",
    "GOAL_SPACE",
    "N_STEPS",
    "PANDA_BLOCKS",
    "RELEASE_STEP",
    "START_POSE",
    "XARM_BLOCKS",
    "Database",
    "DatabaseError",
    "DatabaseOracle",
    "JointLimitWarning",
    "LiveOracle",
    "PandaThrowEnv",
    "TaskCost",
    "XArmOracle",
    "XArmReachEnv",
    "can_position",
    "can_velocity",
    "generate_database",
    "generate_xarm_database",
    "goal_grid",
    "hand_pose",
    "is_placeable",
    "load_database",
    "load_xarm_database",
    "panda_chain",
    "panda_throw_task",
    "reach_cost",
    "reach_goals",
    "rollout_many",
    "save_database",
    "task_cost",
    "tool_position",
    "xarm_chain",
    "xarm_reach_task",
]
