"""The pybullet Panda can-throwing environment (docs/simulator.md#the-world).

A Franka Emika Panda on a fixed base holds a can by a fixed constraint from ``panda_hand`` (link 8)
and follows a 7-joint trajectory under position control; the constraint is removed at
:data:`RELEASE_STEP`, so the robot trajectory alone decides where the can lands.

Example
-------
>>> from torchpromp.sim import PandaThrowEnv, N_STEPS, START_POSE
>>> import torch
>>> env = PandaThrowEnv()
>>> states = env.rollout(torch.tensor(START_POSE).expand(N_STEPS, 7))   # (639, 10)
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pybullet
import pybullet_data
import torch
from pybullet_utils import bullet_client

from .._quiet import silenced_fds
from .._validation import as_float_tensor, check_finite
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

__all__ = ["JointLimitWarning", "PandaThrowEnv", "check_joint_trajectory"]

_FINGER_JOINTS = (9, 10)
_FINGER_OPENING = 0.04
_HAND_COM_Z = 0.04
"""z of the hand's centre of mass in its URDF frame: pybullet reads constraint frames there."""
_FRICTION = {"lateralFriction": 1.0, "rollingFriction": 0.03, "spinningFriction": 0.01,
             "restitution": 0.0}


class JointLimitWarning(UserWarning):
    """A joint trajectory left the URDF joint limits and was clipped to them."""


def check_joint_trajectory(joint_traj: Any, name: str = "joint_traj", *, batched: bool = False) -> np.ndarray:
    """Validate a joint trajectory and clip it to the URDF joint limits.

    Parameters
    ----------
    joint_traj: (T, 7), or (n, T, 7) when ``batched``
        Joint angles in radians, one row per step, ``T = N_STEPS``.

    Returns
    -------
    numpy float64 array of the same shape, clipped to ``[JOINT_LOWER, JOINT_UPPER]``; a
    :class:`JointLimitWarning` says how far the input went outside (clipping, not rejection, because
    model-generated movements legitimately graze the limits, docs/design_choices.md#simulator).

    Raises
    ------
    ValueError
        On a wrong shape or a NaN / infinite entry.
    """
    tensor = as_float_tensor(joint_traj, name)
    expected = ("n", N_STEPS, N_JOINTS) if batched else (N_STEPS, N_JOINTS)
    if tensor.dim() != len(expected) or tuple(tensor.shape[-2:]) != (N_STEPS, N_JOINTS):
        raise ValueError(f"{name} must have shape {expected} (steps x Panda joints); "
                         f"got {tuple(tensor.shape)}")
    check_finite(tensor, name)
    array = tensor.detach().cpu().numpy().astype(np.float64)
    clipped = np.clip(array, JOINT_LOWER, JOINT_UPPER)
    excess = float(np.abs(clipped - array).max(initial=0.0))
    if excess > 0.0:
        warnings.warn(f"{name} exceeds the Panda joint limits by up to {excess:.3g} rad; "
                      "clipped to the URDF limits", JointLimitWarning, stacklevel=3)
    return clipped


class PandaThrowEnv:
    """Panda + can + ground plane in a pybullet client (DIRECT by default), 240 Hz.

    The world is built once and every :meth:`rollout` restores the saved initial state, so rollouts
    are deterministic (bit-identical for the same input) and cost no world rebuild. A client that
    died (disconnected) is rebuilt on the next call.

    Parameters
    ----------
    gui:
        Open the pybullet GUI instead of a DIRECT (headless) client.
    """

    def __init__(self, gui: bool = False) -> None:
        self.gui = bool(gui)
        self._client: bullet_client.BulletClient | None = None
        self._build()

    # ----------------------------------------------------------------------------------- world
    def _build(self) -> None:
        mode = pybullet.GUI if self.gui else pybullet.DIRECT
        with silenced_fds(1):  # pybullet prints "argv[0]=" to the C-level stdout on connecting
            client = bullet_client.BulletClient(connection_mode=mode)
        client.setAdditionalSearchPath(pybullet_data.getDataPath())
        client.setGravity(0.0, 0.0, GRAVITY)
        client.setTimeStep(DT)
        self.plane = client.loadURDF("plane.urdf")
        self.robot = client.loadURDF(URDF_PATH, useFixedBase=True)
        shape = client.createCollisionShape(pybullet.GEOM_CYLINDER, radius=CAN_RADIUS, height=CAN_HEIGHT)
        visual = client.createVisualShape(pybullet.GEOM_CYLINDER, radius=CAN_RADIUS, length=CAN_HEIGHT,
                                          rgbaColor=[0.8, 0.1, 0.1, 1.0])
        self.can = client.createMultiBody(CAN_MASS, shape, visual, basePosition=[0.5, 0.0, 1.0])
        for body in (self.can, self.plane):
            client.changeDynamics(body, -1, **_FRICTION)
        for joint in _FINGER_JOINTS:
            client.resetJointState(self.robot, joint, _FINGER_OPENING)
        client.setJointMotorControlArray(self.robot, list(_FINGER_JOINTS), pybullet.POSITION_CONTROL,
                                         targetPositions=[_FINGER_OPENING] * 2, forces=[20.0, 20.0])
        self._client = client
        self._state = client.saveState()

    def _ensure_connected(self) -> bullet_client.BulletClient:
        client = self._client
        if client is None or not client.isConnected():
            self._build()
        return self._client

    def close(self) -> None:
        """Disconnect the pybullet client (a later rollout reconnects)."""
        if self._client is not None and self._client.isConnected():
            self._client.disconnect()
        self._client = None

    def __enter__(self) -> PandaThrowEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -------------------------------------------------------------------------------- rollouts
    def _reset(self, client: bullet_client.BulletClient, q0: np.ndarray) -> int:
        """Restore the initial world, put the arm at ``q0`` and attach the can to the hand."""
        client.restoreState(self._state)
        for joint in range(N_JOINTS):
            client.resetJointState(self.robot, joint, float(q0[joint]), 0.0)
        link = client.getLinkState(self.robot, HAND_LINK, computeForwardKinematics=True)
        hand_pos, hand_orn = link[4], link[5]
        can_pos, _ = client.multiplyTransforms(hand_pos, hand_orn, [0.0, 0.0, CAN_OFFSET], [0, 0, 0, 1])
        client.resetBasePositionAndOrientation(self.can, can_pos, hand_orn)
        client.resetBaseVelocity(self.can, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        return client.createConstraint(
            self.robot, HAND_LINK, self.can, -1, pybullet.JOINT_FIXED, [0.0, 0.0, 0.0],
            parentFramePosition=[0.0, 0.0, CAN_OFFSET - _HAND_COM_Z], childFramePosition=[0.0, 0.0, 0.0])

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
            client.setJointMotorControlArray(self.robot, joints, pybullet.POSITION_CONTROL,
                                             targetPositions=q[t].tolist(),
                                             targetVelocities=qd[t].tolist(), forces=forces)
            client.stepSimulation()
            states[t, :N_JOINTS] = [s[0] for s in client.getJointStates(self.robot, joints)]
            states[t, N_JOINTS:] = client.getBasePositionAndOrientation(self.can)[0]
        return states

    def rollout_numpy(self, joint_traj: np.ndarray) -> np.ndarray:
        """:meth:`rollout` on an already validated (T, 7) float64 array; returns a numpy array."""
        client = self._ensure_connected()
        try:
            return self._simulate(client, joint_traj)
        except pybullet.error:
            if client.isConnected():
                raise
            self._build()  # the physics server died mid-rollout: rebuild once and rerun
            return self._simulate(self._client, joint_traj)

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
