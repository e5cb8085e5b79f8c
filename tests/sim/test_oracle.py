"""Oracle: lands on place and throw goals, respects velocity limits, rejects bad goals."""

import numpy as np
import pytest
import torch

from torchpromp.sim import DatabaseOracle, LiveOracle, is_placeable, load_database
from torchpromp.sim.panda.constants import (
    DT,
    JOINT_LOWER,
    JOINT_UPPER,
    RELEASE_STEP,
    VELOCITY_LIMITS,
)
from torchpromp.sim.panda.kinematics import hand_pose
from torchpromp.sim.panda.oracle import (
    PlaceStyle,
    ThrowStyle,
    check_goals,
    place_trajectory,
    throw_trajectory,
)

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def oracle():
    return LiveOracle(seed=3)


def _within_limits(commands):
    speed = np.abs(np.diff(commands, axis=0)) / DT
    return (
        (speed <= VELOCITY_LIMITS).all()
        and (commands >= JOINT_LOWER).all()
        and (commands <= JOINT_UPPER).all()
    )


@pytest.mark.parametrize(
    "goal, kind",
    [
        ((0.55, 0.0), "place"),
        ((0.62, -0.25), "place"),
        ((1.0, 0.2), "throw"),
        ((1.45, -0.28), "throw"),
    ],
)
def test_oracle_lands_within_2cm_and_respects_the_limits(oracle, goal, kind):
    demo = oracle.plan(torch.tensor(goal))
    assert demo.kind == kind
    final = demo.states[-1, 7:9]
    assert np.hypot(*(final - np.asarray(goal))) < 0.02  # measured in the simulator
    assert _within_limits(demo.commands)


def test_every_style_respects_the_velocity_limits():
    for style in [PlaceStyle(0.25, 0.15, 0.02), PlaceStyle(0.25, -0.15, 0.005), PlaceStyle()]:
        assert _within_limits(place_trajectory(torch.tensor([0.62, 0.25]), style))
    for pose in ("high", "mid", "low"):
        assert _within_limits(throw_trajectory(0.4, 1.0, ThrowStyle(pose, (0.05, 0.05))))


def test_placeable_region():
    goals = torch.tensor([[0.55, 0.0], [0.6, 0.2], [1.2, 0.0], [0.9, -0.3]], dtype=torch.float64)
    assert is_placeable(goals).tolist() == [True, True, False, False]


def test_live_oracle_is_reproducible_from_its_seed():
    a = LiveOracle(seed=7).demonstrate([0.6, 0.1])
    b = LiveOracle(seed=7).demonstrate([0.6, 0.1])
    assert torch.equal(a, b)


@pytest.mark.parametrize("goal", [(0.2, 0.0), (1.6, 0.0), (0.8, 0.31), (0.8, -0.5)])
def test_goals_outside_the_goal_space_are_rejected(goal):
    with pytest.raises(ValueError, match="goal.*outside the goal space"):
        check_goals(goal)
    with pytest.raises(ValueError, match="goal"):
        DatabaseOracle(load_database("small")).demonstrate(goal)


def test_bad_goal_shapes_and_nan():
    with pytest.raises(ValueError, match="goal.*NaN"):
        check_goals([float("nan"), 0.0])
    with pytest.raises(ValueError, match="goal"):
        LiveOracle().plan([0.5, 0.0, 0.1])


def test_database_oracle_returns_the_nearest_demo():
    db = load_database("small")
    oracle = DatabaseOracle(db)
    rng = np.random.default_rng(0)
    for goal in np.c_[rng.uniform(0.35, 1.5, 10), rng.uniform(-0.3, 0.3, 10)]:
        brute = min(
            range(len(db)), key=lambda i: np.hypot(*(db.trajectories[i, -1, 7:9].numpy() - goal))
        )
        assert torch.equal(oracle.demonstrate(goal), db.trajectories[brute])


def test_database_oracle_can_exclude_used_demos():
    db = load_database("small")
    corner = [1.5, 0.3]
    with_reuse = DatabaseOracle(db)
    assert len({with_reuse.nearest(corner) for _ in range(3)}) == 1
    oracle = DatabaseOracle(db, exclude_used=True)
    first = oracle.nearest(corner)
    for _ in range(3):
        oracle.demonstrate(corner)
    assert len(set(oracle.used)) == 3 and oracle.used[0] == first
    # the 3 returned are the 3 nearest, in order (brute-force reference)
    order = np.argsort(np.hypot(*(db.goals.numpy() - np.asarray(corner)).T))
    assert oracle.used == order[:3].tolist()
    for _ in range(len(db) - 3):
        oracle.demonstrate([0.5, 0.0])
    with pytest.raises(ValueError, match="reset"):
        oracle.demonstrate([0.5, 0.0])
    oracle.reset()
    assert oracle.nearest(corner) == first


def test_demonstrations_are_multimodal_yet_all_land(oracle):
    goal = torch.tensor([0.62, 0.05])
    left = oracle.plan(goal, "place", PlaceStyle(0.1, 0.14, 0.01))
    right = oracle.plan(goal, "place", PlaceStyle(0.1, -0.14, 0.01))
    above = oracle.plan(goal, "place", PlaceStyle(0.25, 0.0, 0.01))
    for demo in (left, right, above):
        assert demo.error < 0.02
        # the hand points straight down when it lets go
        z_axis = hand_pose(torch.from_numpy(demo.states[RELEASE_STEP, :7]))[:3, 2]
        assert float(z_axis[2]) < -0.99
    # different approach paths: the base yaw swings to opposite sides on the way
    assert (left.commands[:, 0] - right.commands[:, 0]).max() > 0.1
    assert (left.commands[:, 0] - right.commands[:, 0]).min() > -1e-9
    far = torch.tensor([1.0, -0.1])
    high = oracle.plan(far, "throw", ThrowStyle("high"))
    low = oracle.plan(far, "throw", ThrowStyle("low"))
    assert high.error < 0.02 and low.error < 0.02
    assert np.abs(high.commands[RELEASE_STEP] - low.commands[RELEASE_STEP]).max() > 0.3
