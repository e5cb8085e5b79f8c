"""Differentiable, batched kinematics with pytorch-kinematics, built from a simulator's URDF.

Each task's robot builds its chain here (the Panda's :func:`~torchpromp.sim.panda.kinematics.panda_chain`,
the xArm's :func:`~torchpromp.sim.xarm.env.xarm_chain`), so the chain and the pybullet
environment read the same file.

Examples
--------
>>> import os, pybullet_data, torch
>>> from torchpromp.sim.kinematics import serial_chain
>>> urdf = os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")
>>> chain = serial_chain(urdf, "panda_hand")
>>> chain.forward_kinematics(torch.zeros(2, 7, dtype=torch.float64)).get_matrix().shape
torch.Size([2, 4, 4])
"""

from __future__ import annotations

import functools
import warnings
from typing import Any

import torch

from .urdf import urdf_for_kinematics

__all__ = ["serial_chain"]


@functools.lru_cache(maxsize=16)
def _chain(urdf_path: str, end_frame: str, dtype: torch.dtype, device: str) -> Any:
    import pytorch_kinematics as pk

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Unknown tag")
        chain = pk.build_serial_chain_from_urdf(urdf_for_kinematics(urdf_path), end_frame)
    return chain.to(dtype=dtype, device=device)


def serial_chain(
    urdf_path: str,
    end_frame: str,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str = "cpu",
) -> Any:
    """The ``pytorch_kinematics.SerialChain`` from the URDF's base to ``end_frame``.

    Parameters
    ----------
    urdf_path:
        The URDF file the simulator loads; its ``<transmission>`` elements are dropped in memory
        (:func:`~torchpromp.sim.urdf.urdf_for_kinematics`).
    end_frame:
        Name of the chain's last link (e.g. ``"panda_hand"``).
    dtype, device:
        Of the chain's tensors; the chain is cached per file, frame, dtype and device.
    """
    return _chain(str(urdf_path), end_frame, dtype, str(torch.device(device)))
