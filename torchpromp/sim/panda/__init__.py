"""The Franka Emika Panda throwing task (paper Section V.A, docs/simulator.md).

A pybullet environment (:mod:`~torchpromp.sim.panda.env`), the pytorch-kinematics chain of the
same URDF (:mod:`~torchpromp.sim.panda.kinematics`), an oracle demonstrator that places or
throws (:mod:`~torchpromp.sim.panda.oracle`), a cached demonstration database
(:mod:`~torchpromp.sim.panda.database`), the task cost (:mod:`~torchpromp.sim.panda.cost`) and
the :class:`~torchpromp.Task` that ties them together (:mod:`~torchpromp.sim.panda.task`).
"""

from .constants import GOAL_BOUNDS, GOAL_SPACE, N_STEPS, RELEASE_STEP, START_POSE
from .env import PandaThrowEnv
from .kinematics import can_position, can_velocity, hand_pose, panda_chain
from .oracle import DatabaseOracle, LiveOracle, is_placeable
from .database import generate_database, load_database
from .cost import goal_grid, task_cost
from .task import PANDA_BLOCKS, PANDA_GOAL, PANDA_ROBOT, panda_throw_task

__all__ = [
    "GOAL_BOUNDS",
    "GOAL_SPACE",
    "N_STEPS",
    "PANDA_BLOCKS",
    "PANDA_GOAL",
    "PANDA_ROBOT",
    "RELEASE_STEP",
    "START_POSE",
    "DatabaseOracle",
    "LiveOracle",
    "PandaThrowEnv",
    "can_position",
    "can_velocity",
    "generate_database",
    "goal_grid",
    "hand_pose",
    "is_placeable",
    "load_database",
    "panda_chain",
    "panda_throw_task",
    "task_cost",
]
