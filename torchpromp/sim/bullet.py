"""What every pybullet environment of the package shares: a rebuildable client and joint clipping.

A subclass of :class:`BulletEnv` builds its world once in :meth:`BulletEnv._populate` and
simulates one movement in :meth:`BulletEnv._simulate`; the base class saves the initial state,
rebuilds a client that died and reruns the movement once.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils import bullet_client
from typing_extensions import Self

from .._quiet import silenced_fds
from .._validation import as_float_tensor, check_finite

__all__ = ["BulletEnv", "JointLimitWarning", "clip_joint_trajectory"]


class JointLimitWarning(UserWarning):
    """A joint trajectory left the URDF joint limits and was clipped to them."""


def clip_joint_trajectory(
    joint_traj: Any,
    lower: np.ndarray,
    upper: np.ndarray,
    n_steps: int,
    name: str = "joint_traj",
    *,
    batched: bool = False,
    robot: str = "robot",
) -> np.ndarray:
    """Validate a joint trajectory and clip it to joint limits.

    Parameters
    ----------
    joint_traj: (T, J), or (n, T, J) when ``batched``
        Joint angles in radians, one row per step, ``T = n_steps``, ``J = len(lower)``.
    lower, upper: (J,)
        Joint position limits (rad).
    n_steps:
        Required number of steps ``T``.
    name, robot:
        Used in messages.

    Returns
    -------
    numpy float64 array of the same shape, clipped to ``[lower, upper]``; a
    :class:`JointLimitWarning` says how far the input went outside (clipping, not rejection,
    because model-generated movements legitimately graze the limits).

    Raises
    ------
    ValueError
        On a wrong shape or a NaN / infinite entry.
    """
    n_joints = len(lower)
    tensor = as_float_tensor(joint_traj, name)
    expected = ("n", n_steps, n_joints) if batched else (n_steps, n_joints)
    if tensor.dim() != len(expected) or tuple(tensor.shape[-2:]) != (n_steps, n_joints):
        raise ValueError(
            f"{name} must have shape {expected} (steps x {robot} joints); got {tuple(tensor.shape)}"
        )
    check_finite(tensor, name)
    array = tensor.detach().cpu().numpy().astype(np.float64)
    clipped = np.clip(array, lower, upper)
    excess = float(np.abs(clipped - array).max(initial=0.0))
    if excess > 0.0:
        warnings.warn(
            f"{name} exceeds the {robot} joint limits by up to {excess:.3g} rad; "
            "clipped to the URDF limits",
            JointLimitWarning,
            stacklevel=3,
        )
    return clipped


class BulletEnv:
    """A pybullet world built once, restored before every movement (DIRECT client by default).

    Parameters
    ----------
    gui:
        Open the pybullet GUI instead of a DIRECT (headless) client.
    """

    def __init__(self, gui: bool = False) -> None:
        self.gui = bool(gui)
        self._client: bullet_client.BulletClient | None = None
        self._build()

    def _populate(self, client: bullet_client.BulletClient) -> None:
        """Load the bodies of the world into ``client`` (gravity and data path are set)."""
        raise NotImplementedError

    def _simulate(self, client: bullet_client.BulletClient, joint_traj: np.ndarray) -> np.ndarray:
        """Run one validated movement from the saved initial state; return the recorded states."""
        raise NotImplementedError

    def _build(self) -> None:
        with silenced_fds(1):  # pybullet prints "argv[0]=" to the C-level stdout on connecting
            client = bullet_client.BulletClient(
                connection_mode=pybullet.GUI if self.gui else pybullet.DIRECT
            )
        client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self._populate(client)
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

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def rollout_numpy(self, joint_traj: np.ndarray) -> np.ndarray:
        """Run an already validated float64 joint trajectory; returns a numpy array of states."""
        client = self._ensure_connected()
        try:
            return self._simulate(client, joint_traj)
        except pybullet.error:
            if client.isConnected():
                raise
            self._build()  # the physics server died mid-rollout: rebuild once and rerun
            return self._simulate(self._client, joint_traj)
