"""Simulated tasks, one folder each over a shared core (docs/simulator.md, docs/second_task.md).

- :mod:`torchpromp.sim.panda`: the Franka Emika Panda throws a can (paper Section V.A);
- :mod:`torchpromp.sim.xarm`: the xArm 6 reaches a point.

Each folder holds the task's environment, oracle demonstrator, demonstration database, cost and
:class:`~torchpromp.Task`; what they share stays here: the pybullet client
(:mod:`~torchpromp.sim.bullet`), URDF reading (:mod:`~torchpromp.sim.urdf`), kinematics chains
(:mod:`~torchpromp.sim.kinematics`), database files (:mod:`~torchpromp.sim.database`), the
cost record (:mod:`~torchpromp.sim.cost`) and the process pool (:mod:`~torchpromp.sim.parallel`).
A third task is one more folder. The names below are re-exported from the task folders. Needs the
``sim`` extra (``pybullet``, ``pytorch-kinematics``).
"""

from .bullet import JointLimitWarning
from .cost import TaskCost
from .database import Database, DatabaseError, read_database, save_database
from .panda import (
    GOAL_BOUNDS,
    GOAL_SPACE,
    N_STEPS,
    PANDA_BLOCKS,
    PANDA_GOAL,
    PANDA_ROBOT,
    RELEASE_STEP,
    START_POSE,
    DatabaseOracle,
    LiveOracle,
    PandaThrowEnv,
    can_position,
    can_velocity,
    generate_database,
    goal_grid,
    hand_pose,
    is_placeable,
    load_database,
    panda_chain,
    panda_throw_task,
    task_cost,
)
from .parallel import rollout_many  # after .panda, whose environment the pool runs
from .xarm import (
    XARM_BLOCKS,
    XArmOracle,
    XArmReachEnv,
    generate_xarm_database,
    load_xarm_database,
    reach_cost,
    reach_goals,
    tool_position,
    xarm_chain,
    xarm_reach_task,
)

__all__ = [
    "GOAL_BOUNDS",
    "GOAL_SPACE",
    "N_STEPS",
    "PANDA_BLOCKS",
    "PANDA_GOAL",
    "PANDA_ROBOT",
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
    "read_database",
    "reach_cost",
    "reach_goals",
    "rollout_many",
    "save_database",
    "task_cost",
    "tool_position",
    "xarm_chain",
    "xarm_reach_task",
]
