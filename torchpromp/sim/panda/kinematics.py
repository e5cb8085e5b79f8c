"""Differentiable, batched Panda kinematics with pytorch-kinematics, from the simulator's URDF.

Examples
--------
>>> import torch
>>> from torchpromp.sim import panda_chain
>>> from torchpromp.sim.panda.kinematics import hand_pose, can_position
>>> q = torch.zeros(4, 7, dtype=torch.float64)
>>> hand_pose(q).shape, can_position(q).shape
(torch.Size([4, 4, 4]), torch.Size([4, 3]))
"""

from __future__ import annotations

from typing import Any

import torch

from ..._validation import as_float_tensor, check_finite, check_last_dim
from ..kinematics import serial_chain
from .constants import CAN_OFFSET, N_JOINTS, URDF_PATH

__all__ = ["can_position", "can_velocity", "hand_pose", "panda_chain"]


def panda_chain(dtype: torch.dtype = torch.float64, device: torch.device | str = "cpu") -> Any:
    """The ``pytorch_kinematics.SerialChain`` from the base to ``panda_hand`` (7 joints).

    Built from the same ``franka_panda/panda.urdf`` the simulator loads; cached per dtype/device.
    """
    return serial_chain(URDF_PATH, "panda_hand", dtype, device)


def _joints(q: Any, name: str = "q") -> torch.Tensor:
    tensor = as_float_tensor(q, name, min_dim=1)
    check_last_dim(tensor, N_JOINTS, name, "Panda joints")
    check_finite(tensor, name)
    return tensor


def hand_pose(q: Any) -> torch.Tensor:
    """Homogeneous pose of the ``panda_hand`` frame.

    Parameters
    ----------
    q: (..., 7)
        Joint angles (rad).

    Returns
    -------
    (..., 4, 4) world-from-hand transform, differentiable in ``q``.
    """
    q = _joints(q)
    flat = q.reshape(-1, N_JOINTS)
    matrix = panda_chain(q.dtype, q.device).forward_kinematics(flat).get_matrix()
    return matrix.reshape(*q.shape[:-1], 4, 4)


def can_position(q: Any) -> torch.Tensor:
    """Centre of a held can, :data:`CAN_OFFSET` along the hand's z axis: (..., 7) -> (..., 3)."""
    pose = hand_pose(q)
    return pose[..., :3, 3] + CAN_OFFSET * pose[..., :3, 2]


def can_velocity(q: Any, qd: Any) -> torch.Tensor:
    """Linear velocity of a held can's centre, ``J(q) q̇`` with the Jacobian at the can's point.

    Parameters
    ----------
    q, qd: (..., 7)
        Joint angles (rad) and joint velocities (rad/s), broadcastable.

    Returns
    -------
    (..., 3) world-frame velocity (m/s).
    """
    q = _joints(q)
    q, qd = torch.broadcast_tensors(q, _joints(qd, "qd").to(q.dtype))
    flat = q.reshape(-1, N_JOINTS)
    point = torch.tensor([0.0, 0.0, CAN_OFFSET], dtype=q.dtype, device=q.device).expand(
        flat.shape[0], 3
    )
    jac = panda_chain(q.dtype, q.device).jacobian(flat, locations=point)  # (n, 6, 7)
    velocity = (jac[:, :3] @ qd.reshape(-1, N_JOINTS, 1)).squeeze(-1)
    return velocity.reshape(*q.shape[:-1], 3)
