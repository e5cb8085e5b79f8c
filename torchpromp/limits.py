"""Joint limits of robot movements: one policy for ``learn`` and ``teach``.

Before a robot movement ``(n, n_robot)`` at step ``dt`` (s) is executed, :func:`check_motion`
compares it with the joint position limits ``(2, n_robot)`` and the joint speed limits
``(n_robot,)`` of the task, under one of two policies:

``"refuse"`` (the default)
    A joint position outside its limits refuses the movement (a path cannot be fixed by timing):
    nothing is executed. Speeds above their limits re-time it: the path is kept and the movement
    slowed down by ``time_scale = margin · max(speed / limit)`` (linear interpolation at the same
    ``dt``, so ``n' >= n`` samples). Nothing is clipped.
``"clip"`` (only when asked)
    Positions are clipped into the limits and the movement is rate-limited (the follower lags
    where it is too fast and catches up; :func:`rate_limit`), keeping its timing and its ``n``
    samples — the paper's simulator behaviour.

Either way the :class:`MotionCheck` says what was done, and the learning records and the
teaching log carry its message.

Examples
--------
>>> import torch
>>> from torchpromp.limits import check_motion
>>> q = torch.linspace(0, 1, 11, dtype=torch.float64)[:, None]       # 1 rad in 10 steps
>>> check = check_motion(q, 0.1, velocity_limits=torch.tensor([0.5]))  # 1 rad/s, limit 0.5
>>> check.ok, check.time_scale, check.trajectory.shape
(True, 2.1, torch.Size([22, 1]))
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import torch

from ._validation import DEFAULT_DTYPE, as_float_tensor

__all__ = [
    "LIMIT_POLICIES",
    "MotionCheck",
    "MotionRefused",
    "check_limit_policy",
    "check_motion",
    "rate_limit",
    "retime",
]

#: Accepted values of ``limit_policy``.
LIMIT_POLICIES = ("refuse", "clip")


class MotionRefused(ValueError):
    """A robot movement that leaves its joint position limits under the ``"refuse"`` policy."""


@dataclass(frozen=True)
class MotionCheck:
    """Outcome of :func:`check_motion`.

    Attributes
    ----------
    ok:
        False when the movement is refused (nothing may be executed).
    trajectory: (n', n_robot)
        The movement to execute: the input, re-timed (``n' >= n`` samples at the same ``dt``) or
        clipped.
    time_scale:
        Factor by which the duration grew (1 = unchanged).
    clipped:
        Number of joint samples the ``"clip"`` policy changed (0 otherwise).
    message:
        What was found and done, for the person and the records.
    """

    ok: bool
    trajectory: torch.Tensor
    time_scale: float
    clipped: int
    message: str

    def record(self) -> dict:
        """The check as plain values for a record: ``motion``, ``time_scale``, ``clipped``,
        ``refused``."""
        return {
            "motion": self.message,
            "time_scale": self.time_scale,
            "clipped": self.clipped,
            "refused": not self.ok,
        }


def check_limit_policy(policy: Any, name: str = "limit_policy") -> str:
    """``policy`` if it is one of :data:`LIMIT_POLICIES`, else a ``ValueError`` naming ``name``."""
    if not isinstance(policy, str) or policy not in LIMIT_POLICIES:
        raise ValueError(
            f"{name} must be one of {LIMIT_POLICIES} ('refuse': refuse positions "
            f"outside the limits and re-time speeds above them; 'clip': clip and "
            f"rate-limit); got {policy!r}"
        )
    return policy


def retime(trajectory: torch.Tensor, n_new: int) -> torch.Tensor:
    """Linear interpolation of ``trajectory (n, k)`` onto ``n_new`` equally spaced phases -> ``(n_new, k)``.

    The same path at another number of samples: the first and last samples are kept.
    """
    n = trajectory.shape[0]
    pos = torch.linspace(0.0, n - 1.0, n_new, dtype=trajectory.dtype, device=trajectory.device)
    lo = pos.floor().long().clamp(max=n - 2)
    frac = (pos - lo.to(pos.dtype))[:, None]
    return trajectory[lo] * (1.0 - frac) + trajectory[lo + 1] * frac


def rate_limit(traj: torch.Tensor, max_step: torch.Tensor) -> torch.Tensor:
    """Follow ``traj (T, n)`` with steps no larger than ``max_step (n,)`` (velocity limit × dt).

    Where the trajectory is slow enough it is returned unchanged; where it is too fast the
    follower lags and catches up. The time of every step (and so the release step) is kept.
    """
    max_step = as_float_tensor(max_step, "max_step", dtype=traj.dtype)
    if not bool((max_step > 0).all()) or not bool(torch.isfinite(max_step).all()):
        raise ValueError(f"max_step must be finite and > 0 in every joint; got {max_step.tolist()}")
    out = traj.clone()
    for t in range(1, traj.shape[0]):
        out[t] = out[t - 1] + (traj[t] - out[t - 1]).clamp(-max_step, max_step)
    return out


def check_motion(
    trajectory: Any,
    dt: float,
    joint_limits: Any = None,
    velocity_limits: Any = None,
    policy: Literal["refuse", "clip"] = "refuse",
    margin: float = 1.01,
) -> MotionCheck:
    """Check a robot movement ``trajectory (n, n_robot)`` at step ``dt`` (s) against joint limits.

    Parameters
    ----------
    trajectory: (n, n_robot)
        Joint positions, ``n >= 2``.
    dt:
        Step duration (s).
    joint_limits: (2, n_robot), optional
        Lower row, upper row.
    velocity_limits: (n_robot,), optional
        Joint speed limits (per second).
    policy:
        ``"refuse"``: positions outside the limits refuse the movement, speeds above them re-time
        it (``time_scale = margin · max(speed / limit)``, the path unchanged); ``"clip"``: clip
        the positions and rate-limit the speeds (see the module docstring).
    margin:
        Re-timing safety factor (> 1 keeps every speed strictly below its limit).

    Returns
    -------
    MotionCheck
        ``ok``, the movement to execute, ``time_scale``, ``clipped`` and a message. A movement with
        NaN or infinite positions is refused under either policy.
    """
    policy = check_limit_policy(policy, "policy")
    q = as_float_tensor(trajectory, "trajectory", dtype=DEFAULT_DTYPE).detach()
    if q.dim() != 2 or q.shape[0] < 2:
        raise ValueError(f"trajectory must have shape (n >= 2, n_robot); got {tuple(q.shape)}")
    if not bool(torch.isfinite(q).all()):
        return MotionCheck(
            False, q, 1.0, 0, "refused: the movement contains NaN or infinite joint positions"
        )
    clipped = torch.zeros_like(q, dtype=torch.bool)
    if joint_limits is not None:
        limits = as_float_tensor(joint_limits, "joint_limits", dtype=q.dtype)
        low, high = limits[0], limits[1]
        outside = (q < low) | (q > high)
        if bool(outside.any()):
            if policy == "refuse":
                step, joint = (int(i) for i in outside.nonzero()[0])
                return MotionCheck(
                    False,
                    q,
                    1.0,
                    0,
                    f"refused: joint {joint} reaches {float(q[step, joint]):.4g} at step {step}, "
                    f"outside its limits [{float(low[joint]):.4g}, {float(high[joint]):.4g}]",
                )
            clipped |= outside
            q = torch.minimum(torch.maximum(q, low), high)
    if velocity_limits is not None:
        vel = as_float_tensor(velocity_limits, "velocity_limits", dtype=q.dtype)
        ratio = float((q.diff(dim=0).abs() / dt / vel).max())
        if ratio > 1.0:
            if policy == "refuse":
                n_new = math.ceil((q.shape[0] - 1) * margin * ratio) + 1
                scale = (n_new - 1) / (q.shape[0] - 1)
                return MotionCheck(
                    True,
                    retime(q, n_new),
                    scale,
                    0,
                    f"time-scaled: speeds reached {ratio:.3g}× their limits; the movement now "
                    f"takes {(n_new - 1) * dt:.3g} s instead of {(q.shape[0] - 1) * dt:.3g} s",
                )
            limited = rate_limit(q, vel * dt)
            clipped |= limited != q
            q = limited
    n_clipped = int(clipped.sum())
    if n_clipped:
        return MotionCheck(
            True,
            q,
            1.0,
            n_clipped,
            f"clipped: {n_clipped} joint samples clipped to the position limits or "
            f"rate-limited to the speed limits (limit_policy 'clip')",
        )
    return MotionCheck(True, q, 1.0, 0, "within the joint position and velocity limits")
