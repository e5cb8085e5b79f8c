"""Oracle demonstrator: placing by inverse kinematics, throwing by a shooting swing
(docs/simulator.md#the-oracle-demonstrator).

* **Placing** (goals inside the reachable workspace, :func:`is_placeable`): the hand points down
  and moves through an approach via-point 8–25 cm above the release pose (straight over it, or
  6–15 cm to its left or right) to a release pose 5–20 mm above the floor, holds still around
  :data:`RELEASE_STEP`, then lifts off vertically. Key poses come from a Gauss–Newton IK on the
  pytorch-kinematics chain; segments are smooth (half-cosine speed ramps) in joint space and
  time-scaled so every joint stays within ``VELOCITY_SAFETY`` x the URDF velocity limit
  (pybullet does not enforce them). With the release step fixed, that limit — not the arm's reach —
  bounds placing near the base: the placeable region is x ≈ 0.54–0.78 m at y = 0 and
  0.45–0.72 m at |y| = 0.3 (22 % of the goal space); the rest is thrown. Recorded joint speeds
  stay below 0.92 x the limits.
* **Throwing** (the rest of the goal space): base yaw ``atan2(y, x)`` and a 0.5 s swing of joints
  2, 4, 6 whose velocity (a cos² bump) peaks at the release step, from one of three release poses
  ("high", "mid", "low"). The swing amplitude starts from a 9-point range table and is refined by
  secant (1-D Broyden) shooting in the simulator, the yaw by the bearing error, until the can lands
  within ``tol`` of the goal.

Styles (approach mode, via height, release height, release pose and its jitter) are drawn from a
seeded generator, so demonstrations are multimodal yet reproducible.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Literal

import numpy as np
import torch

from ..._validation import as_float_tensor, check_finite, check_last_dim
from .constants import (
    CAN_HEIGHT,
    CAN_OFFSET,
    DT,
    GOAL_SPACE,
    JOINT_LOWER,
    JOINT_UPPER,
    N_JOINTS,
    N_STEPS,
    RELEASE_STEP,
    START_POSE,
    VELOCITY_LIMITS,
)
from .env import PandaThrowEnv
from .kinematics import panda_chain

__all__ = [
    "ORACLE_VERSION",
    "SWING_SAFETY",
    "VELOCITY_SAFETY",
    "DatabaseOracle",
    "Demonstration",
    "LiveOracle",
    "check_goals",
    "is_placeable",
    "place_trajectory",
    "place_with_fallback",
    "sample_style",
    "shoot",
    "throw_trajectory",
]

ORACLE_VERSION = 1
"""Bumped whenever a change alters the demonstrations: cached databases of another version are
regenerated."""
VELOCITY_SAFETY = 0.9
"""Smooth oracle segments command at most this fraction of each URDF joint velocity limit; the
tracking controller overshoots by up to ≈7 %, so the *recorded* speeds stay within the limits."""
SWING_SAFETY = 0.95
"""Peak speed of a throwing swing as a fraction of the limits (a single smooth bump: the
recorded speeds stay within 0.94 of the limits)."""
_PLANAR = [1, 3, 5]  # joints 2, 4, 6: the arm's plane; joints 3 and 5 stay at 0
_WRIST = START_POSE[6]
_HOLD_START, _HOLD_END = RELEASE_STEP - 12, RELEASE_STEP + 20  # the hand is still in between
_LIFT = 0.2  # the hand rises this far after placing (m)
_SWING_STEPS = 120  # 0.5 s
_SWING_SIGNS = np.array([1.0, -1.0, -1.0])
_RELEASE_POSES = {  # joints 2, 4, 6 at release (measured ranges ≈0.25–2.1, 0.5–1.75, 0.72–1.36 m)
    "high": (-0.4, -0.4, 3.2),
    "mid": (-0.2, -0.7, 3.0),
    "low": (0.0, -1.0, 3.0),
}
_SERVED_RANGE = {"high": (0.3, 1.9), "mid": (0.58, 1.65), "low": (0.78, 1.3)}
"""Landing distances (m) each release pose is used for: its measured range less a margin."""
_AMPLITUDE_RANGE = {"high": (0.3, 1.0), "mid": (0.1, 1.0), "low": (0.1, 1.0)}


# ----------------------------------------------------------------------------------- goals
def check_goals(goal: Any, name: str = "goal") -> torch.Tensor:
    """Validate goals on the floor: (..., 2) inside :data:`GOAL_SPACE` (1 µm slack)."""
    tensor = as_float_tensor(goal, name, min_dim=1).to(torch.float64)
    check_last_dim(tensor, 2, name, "floor x, y in metres")
    check_finite(tensor, name)
    (x_lo, x_hi), (y_lo, y_hi) = GOAL_SPACE
    x, y = tensor[..., 0], tensor[..., 1]
    slack = 1e-6  # float32 goals such as 0.35 are 0.3499999940
    outside = (x < x_lo - slack) | (x > x_hi + slack) | (y < y_lo - slack) | (y > y_hi + slack)
    if outside.any():
        raise ValueError(
            f"{name} has {int(outside.sum())} point(s) outside the goal space "
            f"x in [{x_lo}, {x_hi}], y in [{y_lo}, {y_hi}] m"
        )
    return tensor


# -------------------------------------------------------------------------------------- IK
def _solve_normal_equations(jac: torch.Tensor, residual: torch.Tensor) -> torch.Tensor:
    """Least-squares step ``argmin |J x - r|`` for J (n, 6, 3), r (n, 6), by the 3 x 3 normal
    equations and Cramer's rule. Elementwise torch only: LAPACK's ``gelsy`` (``torch.linalg.lstsq``)
    changed its last bit from call to call after pybullet had run, and demonstrations must be
    bit-reproducible."""
    a = (jac.unsqueeze(-1) * jac.unsqueeze(-2)).sum(-3) + 1e-12 * torch.eye(3, dtype=jac.dtype)
    b = (jac * residual.unsqueeze(-1)).sum(-2)  # (n, 3)
    columns = a.unbind(-1)

    def det(c0: torch.Tensor, c1: torch.Tensor, c2: torch.Tensor) -> torch.Tensor:
        return (c0 * torch.linalg.cross(c1, c2, dim=-1)).sum(-1)

    d = det(*columns)
    return torch.stack(
        [
            det(b, columns[1], columns[2]),
            det(columns[0], b, columns[2]),
            det(columns[0], columns[1], b),
        ],
        -1,
    ) / d.unsqueeze(-1)


def _down_ik(hand_xyz: torch.Tensor, iters: int = 30) -> tuple[torch.Tensor, torch.Tensor]:
    """Joint angles putting the hand at ``hand_xyz`` (n, 3) pointing straight down.

    The arm stays planar (joints 3, 5 = 0, joint 1 = bearing, joint 7 fixed); Gauss–Newton on
    joints 2, 4, 6 with the pytorch-kinematics Jacobian. Returns ``(q (n, 7), error (n,))`` with
    the error the norm of [position (m), hand-axis misalignment].
    """
    chain = panda_chain()
    n = hand_xyz.shape[0]
    q = torch.tensor([0.0, 0.4, 0.0, -2.2, 0.0, 2.6, _WRIST], dtype=torch.float64).repeat(n, 1)
    q[:, 0] = torch.atan2(hand_xyz[:, 1], hand_xyz[:, 0])
    lower, upper = torch.tensor(JOINT_LOWER), torch.tensor(JOINT_UPPER)
    down = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64)
    for _ in range(iters):
        pose = chain.forward_kinematics(q).get_matrix()
        residual = torch.cat(
            [hand_xyz - pose[:, :3, 3], torch.linalg.cross(pose[:, :3, 2], down.expand(n, 3))], -1
        )
        jac = chain.jacobian(q)[:, :, _PLANAR]  # (n, 6, 3)
        step = _solve_normal_equations(jac, residual)
        q[:, _PLANAR] = torch.minimum(
            torch.maximum(q[:, _PLANAR] + step, lower[_PLANAR]), upper[_PLANAR]
        )
    pose = chain.forward_kinematics(q).get_matrix()
    error = torch.cat([hand_xyz - pose[:, :3, 3], pose[:, :3, 2] - down], -1).norm(dim=-1)
    return q, error


def _release_hand_xyz(goals: torch.Tensor, release_height: torch.Tensor | float) -> torch.Tensor:
    z = CAN_HEIGHT / 2 + release_height + CAN_OFFSET
    return torch.cat(
        [goals, torch.as_tensor(z, dtype=torch.float64).expand(goals.shape[0]).unsqueeze(-1)], -1
    )


_PLACE_MARGIN = 0.05  # rad from the joint limits for a goal to count as placeable


def is_placeable(goals: Any) -> torch.Tensor:
    """Whether the placing oracle can serve each goal: (n, 2) -> bool (n,).

    The key poses of the most direct placing style must be solved to 0.1 mm with every joint at
    least 0.05 rad inside its limits, and the approach from :data:`START_POSE` must fit before the
    release step within the velocity limits. Goals close to the base fail the last test: they
    need a ≈2 rad elbow motion in ≈1.1 s, so they are thrown.
    """
    goals = check_goals(goals, "goals").reshape(-1, 2)
    q, error = _place_keys(goals, _DIRECT)
    inside = (
        (
            (q - torch.tensor(JOINT_LOWER) >= _PLACE_MARGIN)
            & (torch.tensor(JOINT_UPPER) - q >= _PLACE_MARGIN)
        )
        .all(-1)
        .all(-1)
    )
    start = np.asarray(START_POSE)
    q_np = q.numpy()
    in_time = torch.tensor(
        [_min_steps(start, k[0]) + _min_steps(k[0], k[1]) <= _HOLD_START for k in q_np]
    )
    return (error < 1e-4).all(-1) & inside & in_time


# ------------------------------------------------------------------------------ trajectories
_BLEND = 0.25  # fraction of a segment spent accelerating (and decelerating)
_MIN_SEGMENT_STEPS = 45
"""Shortest segment (0.19 s): quicker stops overshoot against the torque limits (a 25-step
descent overshot 2 cm, pushed the can into the floor before release and jolted the recorded
joint speeds to 1.1 x the limits)."""
_PEAK = 1.0 / (1.0 - _BLEND)  # peak speed of a segment relative to its mean speed


def _segment(start: np.ndarray, end: np.ndarray, n: int) -> np.ndarray:
    """``n + 1`` samples from ``start`` to ``end`` (both included), at rest at both ends.

    The speed ramps up and down along half-cosines over ``_BLEND`` of the segment and stays
    constant in between (continuous acceleration, peak speed ``_PEAK`` x the mean).
    """
    tau = np.linspace(0.0, 1.0, n + 1)

    def ramp(x: np.ndarray) -> np.ndarray:  # progress while accelerating, x in [0, _BLEND]
        return _PEAK * (x / 2 - _BLEND / (2 * np.pi) * np.sin(np.pi * x / _BLEND))

    s = np.where(
        tau < _BLEND,
        ramp(np.minimum(tau, _BLEND)),
        np.where(
            tau > 1 - _BLEND,
            1 - ramp(np.minimum(1 - tau, _BLEND)),
            _PEAK * (_BLEND / 2 + tau - _BLEND),
        ),
    )
    return start + (end - start) * s[:, None]


def _min_steps(start: np.ndarray, end: np.ndarray) -> float:
    """Fewest steps of a :func:`_segment` from ``start`` to ``end``: within the velocity limits
    and no shorter than ``_MIN_SEGMENT_STEPS``."""
    by_speed = np.max(_PEAK * np.abs(end - start) / (VELOCITY_SAFETY * VELOCITY_LIMITS)) / DT
    return float(max(by_speed, _MIN_SEGMENT_STEPS))


def _keyframe_trajectory(
    keys: list[np.ndarray], windows: list[tuple[int, int, list[int]]]
) -> np.ndarray:
    """Join key poses by smooth :func:`_segment` pieces, holding still between windows.

    ``windows`` lists ``(start_step, stop_step, [key indices])``: the keys of a window are visited in
    order between the two steps, the window split among its segments in proportion to the time
    each needs at the velocity limit (time scaling); poses are held in between and after.
    Raises ValueError when a window is too short for the velocity limits.
    """
    traj = np.empty((N_STEPS, N_JOINTS))
    cursor = 0
    traj[0] = keys[0]
    for start, stop, idx in windows:
        traj[cursor : start + 1] = keys[idx[0] - 1]
        needs = [_min_steps(keys[i - 1], keys[i]) for i in idx]
        if sum(needs) > stop - start:
            raise ValueError(
                "the movement cannot reach its key poses within the joint velocity limits"
            )
        scale = (stop - start) / sum(needs)
        t = start
        for i, need in zip(idx, needs):
            n = max(round(need * scale), 1) if i != idx[-1] else stop - t
            traj[t : t + n + 1] = _segment(keys[i - 1], keys[i], n)
            t += n
        cursor = stop
    traj[cursor:] = keys[windows[-1][2][-1]]
    return traj


@dataclasses.dataclass(frozen=True)
class PlaceStyle:
    """How a placing movement approaches its goal."""

    via_height: float = 0.08  # hand height above the release pose at the via-point (m)
    via_lateral: float = 0.0  # sideways offset of the via-point, left > 0 seen from the base (m)
    release_height: float = 0.005  # can bottom above the floor at release (m)

    @property
    def approach(self) -> str:
        """The mode: "above", "left" or "right"."""
        return "above" if self.via_lateral == 0 else ("left" if self.via_lateral > 0 else "right")


_DIRECT = PlaceStyle()
"""The quickest placing style: :func:`is_placeable` guarantees that it fits the time window."""


@dataclasses.dataclass(frozen=True)
class ThrowStyle:
    """Which release pose a throw swings through (its height and range), and a small jitter."""

    pose: Literal["high", "mid", "low"] = "mid"
    jitter: tuple[float, float] = (0.0, 0.0)  # offsets of joints 2 and 4 at release (rad)


def _place_keys(goals: torch.Tensor, style: PlaceStyle) -> tuple[torch.Tensor, torch.Tensor]:
    """Via, release and lift-off joint poses for goals (n, 2): ``(q (n, 3, 7), IK error (n, 3))``."""
    n = goals.shape[0]
    bearing = goals / goals.norm(dim=-1, keepdim=True)
    release = _release_hand_xyz(goals, style.release_height)
    via = release.clone()
    via[:, 2] += style.via_height
    via[:, :2] += style.via_lateral * torch.stack([-bearing[:, 1], bearing[:, 0]], -1)
    lift = release.clone()
    lift[:, 2] += _LIFT
    q, error = _down_ik(torch.cat([via, release, lift]))
    return q.reshape(3, n, N_JOINTS).transpose(0, 1), error.reshape(3, n).T


_PLACE_WINDOWS = [(0, _HOLD_START, [1, 2]), (_HOLD_END, N_STEPS - 80, [3])]
"""Start -> via -> release before the hold around the release step, then release -> lift-off."""


def place_trajectory(goal: Any, style: PlaceStyle = _DIRECT) -> np.ndarray:
    """(T, 7) placing movement for goal (2,).

    Raises ValueError when the goal is out of reach or the style's path does not fit the time
    before the release step within the joint velocity limits (:func:`is_placeable` goals always
    fit the default, most direct style).
    """
    goal = check_goals(goal).reshape(1, 2)
    q, error = _place_keys(goal, style)
    if (error > 1e-4).any():
        raise ValueError(
            f"goal {goal[0].tolist()} is out of reach for placing (IK error "
            f"{float(error.max()):.3g}); throw instead"
        )
    return _keyframe_trajectory([np.asarray(START_POSE), *q[0].numpy()], _PLACE_WINDOWS)


def throw_trajectory(yaw: float, amplitude: float, style: ThrowStyle = ThrowStyle()) -> np.ndarray:
    """(T, 7) throwing movement: yaw the base, then swing joints 2, 4, 6 peaking at release.

    ``amplitude`` in (0, 1] scales the peak joint speeds relative to ``SWING_SAFETY`` x limits.
    """
    release = np.asarray([yaw, 0.0, 0.0, 0.0, 0.0, 0.0, _WRIST])
    release[_PLANAR] = np.asarray(_RELEASE_POSES[style.pose]) + np.array([*style.jitter, 0.0])
    peak = np.zeros(N_JOINTS)
    peak[_PLANAR] = amplitude * SWING_SAFETY * VELOCITY_LIMITS[_PLANAR] * _SWING_SIGNS
    duration = _SWING_STEPS * DT
    s = np.clip((np.arange(N_STEPS) - RELEASE_STEP) / _SWING_STEPS, -0.5, 0.5)[:, None]
    traj = release + peak * duration * (s / 2 + np.sin(2 * np.pi * s) / (4 * np.pi))
    swing_start = RELEASE_STEP - _SWING_STEPS // 2
    approach = _keyframe_trajectory(
        [np.asarray(START_POSE), traj[swing_start]], [(0, swing_start - 10, [1])]
    )
    traj[:swing_start] = approach[:swing_start]
    return traj


def sample_style(kind: str, rng: np.random.Generator, goal: Any = None) -> PlaceStyle | ThrowStyle:
    """Draw a demonstration style: the source of the database's multimodality.

    A throw picks one of the release poses whose range covers the distance of ``goal`` (2,).
    """
    if kind == "place":
        side = rng.integers(-1, 2)  # right, above, left
        return PlaceStyle(
            float(rng.uniform(0.08, 0.25)),
            float(side * rng.uniform(0.06, 0.15)),
            float(rng.uniform(0.005, 0.02)),
        )
    if kind == "throw":
        distance = (
            float(torch.as_tensor(goal, dtype=torch.float64).norm()) if goal is not None else 1.0
        )
        poses = [p for p, (lo, hi) in _SERVED_RANGE.items() if lo <= distance <= hi] or ["high"]
        pose = str(rng.choice(poses))
        return ThrowStyle(pose, (float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-0.05, 0.05))))
    raise ValueError(f"kind must be 'place' or 'throw'; got {kind!r}")


# --------------------------------------------------------------------------------- shooting
@functools.cache
def _range_table(pose: str) -> tuple[np.ndarray, np.ndarray]:
    """Landing distance of 9 swing amplitudes from a release pose (monotonic part kept)."""
    env = PandaThrowEnv()
    amplitudes = np.linspace(*_AMPLITUDE_RANGE[pose], 9)
    distances = np.array(
        [
            np.hypot(*env.rollout_numpy(throw_trajectory(0.0, a, ThrowStyle(pose)))[-1, 7:9])
            for a in amplitudes
        ]
    )
    env.close()
    keep = np.concatenate([[True], np.diff(np.maximum.accumulate(distances)) > 0])
    return amplitudes[keep], distances[keep]


@dataclasses.dataclass(frozen=True)
class Demonstration:
    """One oracle demonstration: commanded joints, recorded states and how it was made."""

    goal: np.ndarray  # (2,) requested goal
    kind: str  # "place" | "throw"
    commands: np.ndarray  # (T, 7) commanded joint trajectory
    states: np.ndarray  # (T, 10) recorded joints + can xyz
    style: PlaceStyle | ThrowStyle
    n_rollouts: int

    @property
    def error(self) -> float:
        """Distance on the floor between the can's final position and the goal (m)."""
        return float(np.hypot(*(self.states[-1, 7:9] - self.goal)))


def shoot(
    env: PandaThrowEnv, goal: np.ndarray, style: ThrowStyle, tol: float, max_shots: int
) -> Demonstration:
    """Throw at ``goal (2,)`` in ``style``, correcting yaw and amplitude after each shot.

    The first shot's amplitude comes from the style's range table; each later one is a secant
    step on the landing distance. Stops when the can lands within ``tol`` (m) of the goal or
    after ``max_shots`` rollouts in ``env``, and returns the closest shot.
    """
    table_a, table_d = _range_table(style.pose)
    target = float(np.hypot(*goal))
    bearing = math.atan2(goal[1], goal[0])
    yaw, amplitude = bearing, float(np.interp(target, table_d, table_a))
    slope = float(np.interp(amplitude, table_a[1:], np.diff(table_d) / np.diff(table_a)))
    best = None
    previous = None
    for shot in range(1, max_shots + 1):
        commands = throw_trajectory(yaw, amplitude, style)
        states = env.rollout_numpy(commands)
        demo = Demonstration(goal, "throw", commands, states, style, shot)
        if best is None or demo.error < best.error:
            best = demo
        if demo.error < tol:
            break
        landed = states[-1, 7:9]
        distance = float(np.hypot(*landed))
        if (
            previous is not None
            and abs(amplitude - previous[0]) > 1e-9
            and abs(distance - previous[1]) > 1e-9
        ):
            slope = (distance - previous[1]) / (amplitude - previous[0])
        previous = (amplitude, distance)
        if slope <= 0:
            slope = float(np.max(np.diff(table_d) / np.diff(table_a)))
        lo, hi = _AMPLITUDE_RANGE[style.pose][0] * 0.5, 1.0
        amplitude = float(np.clip(amplitude + (target - distance) / slope, lo, hi))
        yaw += bearing - math.atan2(landed[1], landed[0])
    return dataclasses.replace(best, n_rollouts=shot)


def place_with_fallback(goal: torch.Tensor, style: PlaceStyle) -> np.ndarray:
    """The placing movement in ``style``, or in the direct style when that one does not fit."""
    try:
        return place_trajectory(goal, style)
    except ValueError:
        return place_trajectory(goal, _DIRECT)


# ---------------------------------------------------------------------------------- oracles
class LiveOracle:
    """Demonstrations computed on request in the simulator.

    Parameters
    ----------
    env:
        Environment to run in (a fresh :class:`PandaThrowEnv` by default).
    seed:
        Seeds the style generator: the n-th call is reproducible.
    tol:
        Throwing stops shooting once the can lands this close to the goal (m).
    max_shots:
        Most simulator rollouts per throw.
    """

    def __init__(
        self,
        env: PandaThrowEnv | None = None,
        seed: int = 0,
        tol: float = 0.005,
        max_shots: int = 8,
    ) -> None:
        self.env = env if env is not None else PandaThrowEnv()
        self.rng = np.random.default_rng(seed)
        self.tol = float(tol)
        self.max_shots = int(max_shots)

    def plan(
        self, goal: Any, kind: str | None = None, style: PlaceStyle | ThrowStyle | None = None
    ) -> Demonstration:
        """A full :class:`Demonstration` for ``goal`` (2,); ``kind`` defaults to place when reachable."""
        goal_t = check_goals(goal)
        if goal_t.shape != (2,):
            raise ValueError(f"goal must have shape (2,); got {tuple(goal_t.shape)}")
        if kind is None:
            kind = "place" if bool(is_placeable(goal_t)[0]) else "throw"
        style = style if style is not None else sample_style(kind, self.rng, goal_t)
        goal_np = goal_t.numpy()
        if kind == "place":
            commands = place_with_fallback(goal_t, style)
            return Demonstration(
                goal_np, kind, commands, self.env.rollout_numpy(commands), style, 1
            )
        return shoot(self.env, goal_np, style, self.tol, self.max_shots)

    def demonstrate(self, goal: Any) -> torch.Tensor:
        """(T, 10) recorded demonstration (7 joints + can xyz) reaching ``goal`` (2,)."""
        return torch.from_numpy(self.plan(goal).states)


class DatabaseOracle:
    """Answers a request at goal ``g`` with the database demo whose final can xy is nearest to ``g``.

    Parameters
    ----------
    db:
        A :class:`~torchpromp.sim.database.Database` (anything with ``.trajectories (N, T, 10)`` and
        ``.goals (N, 2)``).
    exclude_used:
        Never return the same demonstration twice (docs/design_choices.md#active-learning:
        otherwise the demo nearest to a
        corner keeps coming back); :meth:`reset` forgets the used ones.
    """

    def __init__(self, db: Any, exclude_used: bool = False) -> None:
        self.db = db
        self.exclude_used = bool(exclude_used)
        self.used: list[int] = []

    def nearest(self, goal: Any) -> int:
        """Index of the demonstration answering ``goal`` (2,)."""
        goal = check_goals(goal)
        if goal.shape != (2,):
            raise ValueError(f"goal must have shape (2,); got {tuple(goal.shape)}")
        distance = (torch.as_tensor(self.db.goals, dtype=torch.float64) - goal).norm(dim=-1)
        if self.exclude_used and self.used:
            distance[self.used] = math.inf
            if torch.isinf(distance).all():
                raise ValueError("every demonstration of the database has been used; call reset()")
        return int(torch.argmin(distance))

    def demonstrate(self, goal: Any) -> torch.Tensor:
        """(T, 10) database demonstration nearest to ``goal`` (2,)."""
        index = self.nearest(goal)
        self.used.append(index)
        return torch.as_tensor(self.db.trajectories[index], dtype=torch.float64).clone()

    def reset(self) -> None:
        self.used.clear()
