"""Simulated Franka Emika Panda can-throwing benchmark (paper Section V.A, docs/simulator.md).

pybullet environment, pytorch-kinematics chain of the same URDF, parallel rollouts, a placing /
throwing oracle, the cached demonstration database and the task cost. Needs the ``sim`` extra
(``pybullet``, ``pytorch-kinematics``).
"""

from .constants import GOAL_BOUNDS, GOAL_SPACE, N_STEPS, RELEASE_STEP, START_POSE
from .cost import TaskCost, goal_grid, task_cost
from .database import Database, DatabaseError, generate_database, load_database, save_database
from .env import JointLimitWarning, PandaThrowEnv
from .kinematics import can_position, can_velocity, hand_pose, panda_chain
from .oracle import DatabaseOracle, LiveOracle, is_placeable
from .panda_task import PANDA_BLOCKS, panda_throw_task
from .parallel import rollout_many

__all__ = [
    "GOAL_BOUNDS",
    "GOAL_SPACE",
    "PANDA_BLOCKS",
    "N_STEPS",
    "RELEASE_STEP",
    "START_POSE",
    "Database",
    "DatabaseError",
    "DatabaseOracle",
    "JointLimitWarning",
    "LiveOracle",
    "PandaThrowEnv",
    "TaskCost",
    "can_position",
    "can_velocity",
    "generate_database",
    "goal_grid",
    "hand_pose",
    "is_placeable",
    "load_database",
    "panda_chain",
    "panda_throw_task",
    "rollout_many",
    "save_database",
    "task_cost",
]
