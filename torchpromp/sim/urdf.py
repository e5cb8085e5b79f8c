"""Reading a URDF file: joint limits, and the text that pytorch-kinematics' parser accepts.

The simulator, the kinematic chain and the demonstrators of a robot read the same file, so their
joint limits never disagree.

Examples
--------
>>> from torchpromp.sim.urdf import read_joint_limits
>>> from torchpromp.sim.panda.constants import URDF_PATH
>>> limits = read_joint_limits(URDF_PATH, 7)
>>> limits.lower.shape, bool((limits.lower < limits.upper).all())
((7,), True)
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple
from xml.etree import ElementTree

import numpy as np

__all__ = ["JointLimits", "read_joint_limits", "urdf_for_kinematics"]


class JointLimits(NamedTuple):
    """Limits of the first ``n`` revolute joints of a URDF, each a read-only ``(n,)`` float64 array.

    Attributes
    ----------
    lower, upper:
        Position limits (rad).
    velocity:
        Velocity limits (rad/s).
    effort:
        Effort limits (N m), used as the motors' maximum force.
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def read_joint_limits(path: str | Path, n_joints: int) -> JointLimits:
    """The ``<limit>`` of the first ``n_joints`` revolute joints of the URDF at ``path``, in file order.

    Raises
    ------
    ValueError
        If the file has fewer than ``n_joints`` revolute joints.
    """
    root = ElementTree.parse(path).getroot()
    rows = []
    for joint in root.iter("joint"):
        if joint.get("type") != "revolute":
            continue
        limit = joint.find("limit")
        rows.append([float(limit.get(k)) for k in ("lower", "upper", "velocity", "effort")])
    if len(rows) < n_joints:
        raise ValueError(
            f"n_joints must be at most the {len(rows)} revolute joints of {path}; got {n_joints}"
        )
    columns = [np.array(column) for column in np.asarray(rows[:n_joints], dtype=np.float64).T]
    for column in columns:
        column.setflags(write=False)
    return JointLimits(*columns)


def urdf_for_kinematics(path: str | Path) -> bytes:
    """The URDF text at ``path`` without its ``<transmission>`` elements.

    pytorch-kinematics' parser rejects ROS transmissions (e.g. those of pybullet_data's xArm); they
    describe actuators and change no kinematics. The file itself is left as it is.
    """
    text = Path(path).read_text(encoding="utf-8")
    return re.sub(r"<transmission\b.*?</transmission>", "", text, flags=re.DOTALL).encode()
