"""Fixed quantities of the Panda can-throwing benchmark (docs/simulator.md#the-world).

Joint limits, velocity limits and efforts are read from the same ``franka_panda/panda.urdf`` of
``pybullet_data`` that the simulator and the kinematic chain load, so the three never disagree.
"""

from __future__ import annotations

import os

import numpy as np
import pybullet_data

from ...layout import Goal
from ..urdf import read_joint_limits

__all__ = [
    "CAN_HEIGHT",
    "CAN_MASS",
    "CAN_OFFSET",
    "CAN_RADIUS",
    "DT",
    "EFFORTS",
    "GOAL_BOUNDS",
    "GOAL_SPACE",
    "GRAVITY",
    "HAND_LINK",
    "JOINT_LOWER",
    "JOINT_UPPER",
    "N_JOINTS",
    "N_STEPS",
    "PANDA_BLOCKS",
    "PANDA_GOAL",
    "PANDA_ROBOT",
    "RELEASE_STEP",
    "START_POSE",
    "URDF_PATH",
    "VELOCITY_LIMITS",
]

URDF_PATH = os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")

N_STEPS = 639
"""Steps per movement (the paper's T)."""
RELEASE_STEP = 280
"""Step at which the hand lets go of the can, the same for every movement."""
DT = 1.0 / 240.0
GRAVITY = -9.81
GOAL_SPACE = ((0.35, 1.5), (-0.3, 0.3))
"""Goal rectangle on the floor, ``((x_min, x_max), (y_min, y_max))`` in metres (the pairs form)."""
GOAL_BOUNDS = np.array(GOAL_SPACE, dtype=np.float64).T.copy()
"""The same goal rectangle as a ``(2, 2)`` box: row 0 ``(x_min, y_min)``, row 1 ``(x_max, y_max)``."""
GOAL_BOUNDS.setflags(write=False)
START_POSE = (0.0, -0.4, 0.0, -0.9, 0.0, 2.4, 0.785)
N_JOINTS = 7
PANDA_BLOCKS = {"robot": N_JOINTS, "object": 3}
"""State blocks of a recorded throw: the 7 joint angles, then the can's xyz."""
PANDA_ROBOT = "robot"
"""The block the Panda commands."""
PANDA_GOAL = Goal("object", (0, 1), step=-1)
"""The goal: the can's final floor position ``(x, y)``."""
HAND_LINK = 8
"""pybullet link index of ``panda_hand``."""

CAN_RADIUS = 0.033
CAN_HEIGHT = 0.12
CAN_MASS = 0.2
CAN_OFFSET = 0.13
"""Distance of the can's centre from the hand frame along the hand's z axis (m)."""


JOINT_LOWER, JOINT_UPPER, VELOCITY_LIMITS, EFFORTS = read_joint_limits(URDF_PATH, N_JOINTS)
