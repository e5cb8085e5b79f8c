"""The xArm 6 reaching task: a pybullet environment and its pytorch-kinematics chain.

The 6-joint UFACTORY xArm of ``pybullet_data`` (``xarm/xarm6_robot.urdf``) stands on a fixed
base and follows a joint trajectory under position control; the recorded state is the six measured
joint angles and the position of the tool point (the origin of the last link, ``link6``, the tool
flange). The goal of a movement is where the tool point is at the last step, a point of the box
:func:`goal_box`. Joint limits are read from the same URDF that pybullet and the chain load.

Examples
--------
>>> import torch
>>> from torchpromp.sim.xarm import N_STEPS, START_POSE, XArmReachEnv, tool_position
>>> env = XArmReachEnv()
>>> states = env.rollout(torch.tensor(START_POSE).expand(N_STEPS, 6))   # (90, 9)
>>> bool((states[-1, 6:] - tool_position(torch.tensor(START_POSE))).norm() < 1e-3)
True
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pybullet
import pybullet_data
import torch
from pybullet_utils import bullet_client

from ..._validation import DEFAULT_DTYPE, as_float_tensor, check_finite, check_last_dim
from ..bullet import BulletEnv, clip_joint_trajectory
from ..kinematics import serial_chain
from ..urdf import read_joint_limits
from ...layout import Goal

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
    "XArmReachEnv",
    "check_reach_goals",
    "check_xarm_trajectory",
    "goal_box",
    "tool_position",
    "xarm_chain",
]

URDF_PATH = os.path.join(pybullet_data.getDataPath(), "xarm", "xarm6_robot.urdf")
N_JOINTS = 6
N_STEPS = 90
"""Recorded steps per movement."""
XARM_BLOCKS = {"joints": N_JOINTS, "tool": 3}
"""State blocks of a recorded reach: the 6 joint angles, then the tool point's xyz."""
XARM_ROBOT = "joints"
"""The block the xArm commands."""
XARM_GOAL = Goal("tool", (0, 1, 2), step=-1)
"""The goal: the tool point's xyz at the last step."""
DT = 1.0 / 60.0
"""Seconds between recorded steps (a movement lasts 1.5 s)."""
SUBSTEPS = 4
"""Physics steps per recorded step (pybullet runs at 240 Hz)."""
TOOL_LINK = 6
"""pybullet link index of ``link6`` (index 0 is the fixed ``world_joint``)."""
TOOL_FRAME = "link6"
START_POSE = (0.0, -0.3, -1.2, 0.0, 1.5, 0.0)
"""Joint angles (rad) every movement starts from: the tool at (0.39, 0, 0.51) m, pointing down."""
GOAL_LOWER = (0.2, -0.3, 0.1)
GOAL_UPPER = (0.5, 0.3, 0.45)
"""Corners of the goal box of the tool point (m): x forward, y left, z up from the base."""

JOINT_LOWER, JOINT_UPPER, VELOCITY_LIMITS, EFFORTS = read_joint_limits(URDF_PATH, N_JOINTS)


def goal_box(dtype: torch.dtype = DEFAULT_DTYPE) -> torch.Tensor:
    """The goal box as a ``(2, 3)`` tensor: row 0 the lower corner, row 1 the upper corner (m)."""
    return torch.tensor([GOAL_LOWER, GOAL_UPPER], dtype=dtype)


def check_reach_goals(goals: Any, name: str = "goal", slack: float = 1e-6) -> torch.Tensor:
    """Validate tool goals ``(..., 3)`` inside :func:`goal_box` (``slack`` m tolerance) -> float64.

    Raises ``ValueError`` naming ``name`` for another last dimension, a non-finite entry or a
    point outside the box.
    """
    tensor = as_float_tensor(goals, name, min_dim=1).to(DEFAULT_DTYPE)
    check_last_dim(tensor, 3, name, "tool x, y, z in metres")
    check_finite(tensor, name)
    box = goal_box()
    outside = ((tensor < box[0] - slack) | (tensor > box[1] + slack)).any(-1)
    if bool(outside.any()):
        raise ValueError(
            f"{name} has {int(outside.sum())} point(s) outside the goal box "
            f"{GOAL_LOWER} .. {GOAL_UPPER} m"
        )
    return tensor


# ------------------------------------------------------------------------------- kinematics
def xarm_chain(dtype: torch.dtype = torch.float64, device: torch.device | str = "cpu") -> Any:
    """The ``pytorch_kinematics.SerialChain`` from the base to ``link6`` (6 joints).

    Built from the simulator's URDF with its ``<transmission>`` elements removed in memory (the
    parser rejects them); cached per dtype/device.
    """
    return serial_chain(URDF_PATH, TOOL_FRAME, dtype, device)


def tool_position(q: Any) -> torch.Tensor:
    """Position of the tool point, differentiable in ``q``.

    Parameters
    ----------
    q: (..., 6)
        Joint angles (rad).

    Returns
    -------
    (..., 3) position of the origin of ``link6`` in the base frame (m).
    """
    q = as_float_tensor(q, "q", min_dim=1)
    check_last_dim(q, N_JOINTS, "q", "xArm joints")
    check_finite(q, "q")
    flat = q.reshape(-1, N_JOINTS)
    matrix = xarm_chain(q.dtype, q.device).forward_kinematics(flat).get_matrix()
    return matrix[:, :3, 3].reshape(*q.shape[:-1], 3)


# ------------------------------------------------------------------------------ environment
def check_xarm_trajectory(
    joint_traj: Any, name: str = "joint_traj", *, batched: bool = False
) -> np.ndarray:
    """Validate an xArm joint trajectory ``(T, 6)`` (``(n, T, 6)`` when ``batched``, ``T = N_STEPS``)
    and clip it to the URDF joint limits: :func:`~torchpromp.sim.bullet.clip_joint_trajectory`."""
    return clip_joint_trajectory(
        joint_traj, JOINT_LOWER, JOINT_UPPER, N_STEPS, name, batched=batched, robot="xArm"
    )


class XArmReachEnv(BulletEnv):
    """The xArm 6 on a fixed base in a pybullet client (DIRECT by default), no other bodies.

    Every :meth:`rollout` restores the saved initial world, so rollouts are deterministic
    (bit-identical for the same input). A client that died is rebuilt on the next call.

    Parameters
    ----------
    gui:
        Open the pybullet GUI instead of a DIRECT (headless) client.
    """

    def _populate(self, client: bullet_client.BulletClient) -> None:
        client.setGravity(0.0, 0.0, -9.81)
        client.setTimeStep(DT / SUBSTEPS)
        self.robot = client.loadURDF(URDF_PATH, useFixedBase=True)
        self.joints = list(range(1, N_JOINTS + 1))

    def _simulate(self, client: bullet_client.BulletClient, q: np.ndarray) -> np.ndarray:
        client.restoreState(self._state)
        qd = np.gradient(q, DT, axis=0)
        for joint, angle in zip(self.joints, q[0]):
            client.resetJointState(self.robot, joint, float(angle), 0.0)
        states = np.empty((N_STEPS, N_JOINTS + 3))
        forces = EFFORTS.tolist()
        for t in range(N_STEPS):
            if t > 0:
                client.setJointMotorControlArray(
                    self.robot,
                    self.joints,
                    pybullet.POSITION_CONTROL,
                    targetPositions=q[t].tolist(),
                    targetVelocities=qd[t].tolist(),
                    forces=forces,
                )
                for _ in range(SUBSTEPS):
                    client.stepSimulation()
            states[t, :N_JOINTS] = [s[0] for s in client.getJointStates(self.robot, self.joints)]
            states[t, N_JOINTS:] = client.getLinkState(
                self.robot, TOOL_LINK, computeForwardKinematics=True
            )[4]
        return states

    def rollout(self, joint_traj: Any) -> torch.Tensor:
        """Execute a joint trajectory and record the arm and its tool point at every step.

        Parameters
        ----------
        joint_traj: (T, 6)
            Target joint angles (rad) for ``T = N_STEPS`` steps; row 0 is also the initial pose.
            Target velocities are its finite differences. Entries outside the URDF joint limits
            are clipped with a :class:`~torchpromp.sim.JointLimitWarning`.

        Returns
        -------
        (T, 9) float64 tensor: measured joint angles (6) and the tool point's xyz (3) per step.
        """
        return torch.from_numpy(self.rollout_numpy(check_xarm_trajectory(joint_traj)))

    def rollout_many(self, joint_trajs: Any) -> torch.Tensor:
        """:meth:`rollout` for each of ``(n, T, 6)`` movements, serially: ``(n, T, 9)``."""
        trajs = check_xarm_trajectory(joint_trajs, "joint_trajs", batched=True)
        states = [self.rollout_numpy(traj) for traj in trajs]
        return (
            torch.from_numpy(np.stack(states))
            if states
            else torch.empty(0, N_STEPS, N_JOINTS + 3, dtype=torch.float64)
        )
