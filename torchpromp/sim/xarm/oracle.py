"""Demonstrator of the xArm reaching task: inverse kinematics plus a minimum-jerk joint profile.

For a goal of the tool point, pytorch-kinematics' damped least-squares ``PseudoInverseIK``
(position only, started from :data:`~torchpromp.sim.xarm.START_POSE`, within the URDF joint
limits) finds the final joint angles; the joints then follow a minimum-jerk profile from the start
pose to them over the first :data:`MOVE_STEPS` steps and hold still for the rest, so the tool
settles on the goal. A goal the profile cannot reach within :data:`VELOCITY_SAFETY` x the URDF
velocity limits is refused (none of the goal box is).

Examples
--------
>>> from torchpromp.sim.xarm.oracle import XArmOracle
>>> oracle = XArmOracle()
>>> states = oracle.demonstrate([0.3, 0.1, 0.2])          # (90, 9): 6 joints, tool xyz
>>> bool((states[-1, 6:] - states.new_tensor([0.3, 0.1, 0.2])).norm() < 2e-3)
True
"""

from __future__ import annotations

import functools
import warnings
from typing import Any

import numpy as np
import torch

from .env import (
    DT,
    JOINT_LOWER,
    JOINT_UPPER,
    N_JOINTS,
    N_STEPS,
    START_POSE,
    VELOCITY_LIMITS,
    XArmReachEnv,
    check_reach_goals,
    xarm_chain,
)

__all__ = [
    "IK_TOLERANCE",
    "MOVE_STEPS",
    "ORACLE_VERSION",
    "VELOCITY_SAFETY",
    "XArmOracle",
    "minimum_jerk",
    "reach_ik",
    "reach_trajectory",
]

ORACLE_VERSION = 1
"""Bumped whenever a change alters the demonstrations (cached databases are then regenerated)."""
MOVE_STEPS = 72
"""Steps of the minimum-jerk movement (1.2 s); the last ``N_STEPS - MOVE_STEPS`` steps hold still."""
VELOCITY_SAFETY = 0.9
"""Commanded joint speeds stay below this fraction of the URDF velocity limits."""
IK_TOLERANCE = 1e-5
"""Largest accepted distance (m) between the IK solution's tool point and the goal."""


def minimum_jerk(start: np.ndarray, end: np.ndarray, n_steps: int, move_steps: int) -> np.ndarray:
    """Minimum-jerk joint profile: ``(n_steps, J)`` from ``start (J,)`` to ``end (J,)``.

    ``q(s) = start + (end - start)(10 s^3 - 15 s^4 + 6 s^5)``, ``s = t / (move_steps - 1)``, with zero
    velocity and acceleration at both ends; after ``move_steps`` steps it stays at ``end``.
    """
    if not 2 <= move_steps <= n_steps:
        raise ValueError(f"move_steps must be in [2, n_steps={n_steps}]; got {move_steps}")
    s = np.minimum(np.arange(n_steps, dtype=np.float64) / (move_steps - 1), 1.0)[:, None]
    shape = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
    return np.asarray(start, dtype=np.float64) + (np.asarray(end) - np.asarray(start)) * shape


@functools.lru_cache(maxsize=2)
def _solver(dtype: torch.dtype) -> Any:
    import pytorch_kinematics as pk

    start = torch.tensor([START_POSE], dtype=dtype)
    return pk.PseudoInverseIK(
        xarm_chain(dtype),
        pos_tolerance=IK_TOLERANCE / 10,
        rot_tolerance=1e9,
        retry_configs=start,
        orientation_weight=0.0,
        max_iterations=60,
        early_stopping_any_converged=True,
        lr=1.0,
    )


def reach_ik(goal: Any) -> torch.Tensor:
    """Joint angles ``(6,)`` that put the tool point on ``goal (3,)`` (m), from the start pose.

    Raises
    ------
    ValueError
        If the solver ends farther than :data:`IK_TOLERANCE` from the goal.
    """
    import pytorch_kinematics as pk

    goal = torch.as_tensor(goal, dtype=torch.float64).reshape(1, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        solution = _solver(torch.float64).solve(pk.Transform3d(pos=goal, dtype=torch.float64))
    error = float(solution.err_pos.reshape(-1)[0])
    if not error <= IK_TOLERANCE:
        raise ValueError(
            f"goal {goal[0].tolist()} is not reachable by the xArm's tool point "
            f"(IK error {error:.3g} m > {IK_TOLERANCE} m)"
        )
    return solution.solutions.reshape(-1, N_JOINTS)[0].clone()


def reach_trajectory(goal: Any) -> np.ndarray:
    """The commanded joint trajectory ``(N_STEPS, 6)`` that reaches ``goal (3,)`` (m).

    Raises
    ------
    ValueError
        If the goal is unreachable or the profile would exceed
        ``VELOCITY_SAFETY`` x the joint velocity limits.
    """
    final = reach_ik(goal).numpy()
    joints = minimum_jerk(np.asarray(START_POSE), final, N_STEPS, MOVE_STEPS)
    speed = np.abs(np.gradient(joints, DT, axis=0)).max(axis=0)
    if (
        (speed > VELOCITY_SAFETY * VELOCITY_LIMITS).any()
        or (joints < JOINT_LOWER).any()
        or (joints > JOINT_UPPER).any()
    ):
        raise ValueError(
            f"goal {np.asarray(goal).tolist()} needs joint speeds {speed.round(2).tolist()} "
            f"rad/s, above {VELOCITY_SAFETY} x the limits, or leaves the joint limits"
        )
    return joints


class XArmOracle:
    """Live demonstrator: plans :func:`reach_trajectory` and records it in an environment.

    Parameters
    ----------
    env:
        Environment to record in (default: a new :class:`~torchpromp.sim.xarm.XArmReachEnv`).
    """

    def __init__(self, env: XArmReachEnv | None = None) -> None:
        self.env = env if env is not None else XArmReachEnv()

    def demonstrate(self, goal: Any) -> torch.Tensor:
        """Demonstration for ``goal (3,)`` in the goal box: the recorded states ``(N_STEPS, 9)``."""
        goal = check_reach_goals(goal, "goal")
        if goal.shape != (3,):
            raise ValueError(f"goal must be one point of shape (3,); got shape {tuple(goal.shape)}")
        return torch.from_numpy(self.env.rollout_numpy(reach_trajectory(goal)))
