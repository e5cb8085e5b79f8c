"""The pybullet Panda can-throwing environment (docs/simulator.md#the-world).

A Franka Emika Panda on a fixed base holds a can by a fixed constraint from ``panda_hand`` (link 8)
and follows a 7-joint trajectory under position control; the constraint is removed at
:data:`RELEASE_STEP`, so the robot trajectory alone decides where the can lands.

Examples
--------
>>> from torchpromp.sim import PandaThrowEnv, N_STEPS, START_POSE
>>> import torch
>>> env = PandaThrowEnv()
>>> states = env.rollout(torch.tensor(START_POSE).expand(N_STEPS, 7))   # (639, 10)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pybullet
import torch
from pybullet_utils import bullet_client

from ..bullet import BulletEnv, JointLimitWarning, clip_joint_trajectory
from .constants import (
    CAN_HEIGHT,
    CAN_MASS,
    CAN_OFFSET,
    CAN_RADIUS,
    DT,
    EFFORTS,
    GRAVITY,
    HAND_LINK,
    JOINT_LOWER,
    JOINT_UPPER,
    N_JOINTS,
    N_STEPS,
    RELEASE_STEP,
    START_POSE,
    URDF_PATH,
)

__all__ = [
    "JointLimitWarning",
    "PandaThrowEnv",
    "check_joint_trajectory",
]  # JointLimitWarning: re-export

_FINGER_JOINTS = (9, 10)
_FINGER_OPENING = 0.04
_HAND_COM_Z = 0.04
"""z of the hand's centre of mass in its URDF frame: pybullet reads constraint frames there."""
_FRICTION = {
    "lateralFriction": 1.0,
    "rollingFriction": 0.03,
    "spinningFriction": 0.01,
    "restitution": 0.0,
}


def check_joint_trajectory(
    joint_traj: Any, name: str = "joint_traj", *, batched: bool = False
) -> np.ndarray:
    """Validate a Panda joint trajectory ``(T, 7)`` (``(n, T, 7)`` when ``batched``, ``T = N_STEPS``)
    and clip it to the URDF joint limits: :func:`~torchpromp.sim.bullet.clip_joint_trajectory`."""
    return clip_joint_trajectory(
        joint_traj, JOINT_LOWER, JOINT_UPPER, N_STEPS, name, batched=batched, robot="Panda"
    )


class PandaThrowEnv(BulletEnv):
    """Panda + can + ground plane in a pybullet client (DIRECT by default), 240 Hz.

    The world is built once and every :meth:`rollout` restores the saved initial state, so rollouts
    are deterministic and cost no world rebuild: bit-identical for the same input in a fresh client
    or after the same earlier rollouts. pybullet's ``restoreState`` does not reset every cache of
    its contact solver, so after *other* rollouts a throw can, rarely, come out slightly differently
    (seen: task costs 1e-7 to 3e-3 relative apart, one landing 0.3 mm away; see the reproduction
    report's "Replayed evaluations"); use one client per independent sequence where the last digit
    matters. A client that died (disconnected) is rebuilt on the next call.

    Parameters
    ----------
    gui:
        Open the pybullet GUI instead of a DIRECT (headless) client.
    """

    def _populate(self, client: bullet_client.BulletClient) -> None:
        client.setGravity(0.0, 0.0, GRAVITY)
        client.setTimeStep(DT)
        self.plane = client.loadURDF("plane.urdf")
        self.robot = client.loadURDF(URDF_PATH, useFixedBase=True)
        shape = client.createCollisionShape(
            pybullet.GEOM_CYLINDER, radius=CAN_RADIUS, height=CAN_HEIGHT
        )
        visual = client.createVisualShape(
            pybullet.GEOM_CYLINDER,
            radius=CAN_RADIUS,
            length=CAN_HEIGHT,
            rgbaColor=[0.8, 0.1, 0.1, 1.0],
        )
        self.can = client.createMultiBody(CAN_MASS, shape, visual, basePosition=[0.5, 0.0, 1.0])
        for body in (self.can, self.plane):
            client.changeDynamics(body, -1, **_FRICTION)
        for joint in _FINGER_JOINTS:
            client.resetJointState(self.robot, joint, _FINGER_OPENING)
        client.setJointMotorControlArray(
            self.robot,
            list(_FINGER_JOINTS),
            pybullet.POSITION_CONTROL,
            targetPositions=[_FINGER_OPENING] * 2,
            forces=[20.0, 20.0],
        )

    # -------------------------------------------------------------------------------- rollouts
    def _reset(self, client: bullet_client.BulletClient, q0: np.ndarray) -> int:
        """Restore the initial world, put the arm at ``q0`` and attach the can to the hand."""
        client.restoreState(self._state)
        for joint in range(N_JOINTS):
            client.resetJointState(self.robot, joint, float(q0[joint]), 0.0)
        link = client.getLinkState(self.robot, HAND_LINK, computeForwardKinematics=True)
        hand_pos, hand_orn = link[4], link[5]
        can_pos, _ = client.multiplyTransforms(
            hand_pos, hand_orn, [0.0, 0.0, CAN_OFFSET], [0, 0, 0, 1]
        )
        client.resetBasePositionAndOrientation(self.can, can_pos, hand_orn)
        client.resetBaseVelocity(self.can, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        return client.createConstraint(
            self.robot,
            HAND_LINK,
            self.can,
            -1,
            pybullet.JOINT_FIXED,
            [0.0, 0.0, 0.0],
            parentFramePosition=[0.0, 0.0, CAN_OFFSET - _HAND_COM_Z],
            childFramePosition=[0.0, 0.0, 0.0],
        )

    def _simulate(self, client: bullet_client.BulletClient, q: np.ndarray) -> np.ndarray:
        qd = np.gradient(q, DT, axis=0)
        states = np.empty((N_STEPS, N_JOINTS + 3))
        constraint = self._reset(client, q[0])
        joints = list(range(N_JOINTS))
        forces = EFFORTS.tolist()
        states[0, :N_JOINTS] = q[0]
        states[0, N_JOINTS:] = client.getBasePositionAndOrientation(self.can)[0]
        for t in range(1, N_STEPS):
            if t == RELEASE_STEP:
                client.removeConstraint(constraint)
            client.setJointMotorControlArray(
                self.robot,
                joints,
                pybullet.POSITION_CONTROL,
                targetPositions=q[t].tolist(),
                targetVelocities=qd[t].tolist(),
                forces=forces,
            )
            client.stepSimulation()
            states[t, :N_JOINTS] = [s[0] for s in client.getJointStates(self.robot, joints)]
            states[t, N_JOINTS:] = client.getBasePositionAndOrientation(self.can)[0]
        return states

    def rollout(self, joint_traj: Any) -> torch.Tensor:
        """Execute a joint trajectory and record the arm and the can at every step.

        Parameters
        ----------
        joint_traj: (T, 7)
            Target joint angles (rad) for ``T = N_STEPS`` steps; row 0 is also the initial pose.
            Target velocities are its finite differences. Entries outside the URDF joint limits
            are clipped with a :class:`JointLimitWarning`.

        Returns
        -------
        (T, 10) float64 tensor: measured joint angles (7) and the can's centre xyz (3) per step.
        """
        return torch.from_numpy(self.rollout_numpy(check_joint_trajectory(joint_traj)))


def start_trajectory() -> np.ndarray:
    """(T, 7) trajectory holding :data:`START_POSE` (the can simply drops at the release step)."""
    return np.tile(np.asarray(START_POSE, dtype=np.float64), (N_STEPS, 1))
