"""xArm reaching task: FK against pybullet, IK reach, the demonstrator's limits, the task cost and
the database's determinism and cache."""

import warnings

import numpy as np
import pybullet
import pytest
import torch

from torchpromp.sim import JointLimitWarning
from torchpromp.sim.database import read_database
from torchpromp.sim.xarm import (
    DT,
    JOINT_LOWER,
    JOINT_UPPER,
    N_STEPS,
    START_POSE,
    TOOL_LINK,
    URDF_PATH,
    VELOCITY_LIMITS,
    XArmReachEnv,
    goal_box,
    tool_position,
)
from torchpromp.sim.xarm import database as xarm_database
from torchpromp.sim.xarm.cost import reach_cost, reach_goals
from torchpromp.sim.xarm.oracle import (
    MOVE_STEPS,
    XArmOracle,
    minimum_jerk,
    reach_ik,
    reach_trajectory,
)

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def env():
    with XArmReachEnv() as environment:
        yield environment


@pytest.fixture(scope="module")
def goals():
    """The 8 corners of the goal box and 8 Sobol points inside."""
    return torch.cat([reach_goals("grid", 2), reach_goals("sobol", 8, seed=5)])


def test_limits_are_the_urdfs():
    client = pybullet.connect(pybullet.DIRECT)
    try:
        robot = pybullet.loadURDF(URDF_PATH, useFixedBase=True, physicsClientId=client)
        info = [pybullet.getJointInfo(robot, j, physicsClientId=client) for j in range(1, 7)]
    finally:
        pybullet.disconnect(client)
    np.testing.assert_allclose(JOINT_LOWER, [i[8] for i in info])
    np.testing.assert_allclose(JOINT_UPPER, [i[9] for i in info])
    np.testing.assert_allclose(VELOCITY_LIMITS, [i[11] for i in info])
    assert info[-1][12] == b"link6"


def test_fk_equals_pybullet(env):
    rng = np.random.default_rng(0)
    q = rng.uniform(np.maximum(JOINT_LOWER, -3.0), np.minimum(JOINT_UPPER, 3.0), size=(20, 6))
    client, robot = env._ensure_connected(), env.robot
    expected = []
    for row in q:
        for joint, angle in zip(env.joints, row):
            client.resetJointState(robot, joint, float(angle))
        expected.append(client.getLinkState(robot, TOOL_LINK, computeForwardKinematics=True)[4])
    np.testing.assert_allclose(tool_position(torch.from_numpy(q)).numpy(), expected, atol=1e-7)


def test_ik_reaches_goals_and_respects_limits(env, goals):
    for goal in goals:
        q = reach_ik(goal)
        assert float((tool_position(q) - goal).norm()) < 1e-5
        assert bool(((q.numpy() >= JOINT_LOWER) & (q.numpy() <= JOINT_UPPER)).all())
    with pytest.raises(ValueError, match="not reachable"):
        reach_ik([2.0, 0.0, 0.3])  # beyond the arm's reach


def test_minimum_jerk_closed_form():
    start, end = np.array([0.0, 1.0]), np.array([1.0, -1.0])
    q = minimum_jerk(start, end, 50, 41)
    duration = 40 * DT
    speed = np.gradient(q, DT, axis=0)
    np.testing.assert_allclose(q[[0, 40, 49]], [start, end, end])
    np.testing.assert_allclose(q[20], (start + end) / 2)  # symmetric profile
    np.testing.assert_allclose(speed[20], 1.875 * (end - start) / duration, rtol=2e-3)
    s = (
        np.arange(1, 40)[:, None] / 40
    )  # closed-form velocity (end - start)(30 s^2 - 60 s^3 + 30 s^4) / D
    analytic = (end - start) * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    # central differences err by at most DT^2 / 6 * max|jerk| = DT^2 / 6 * 60 |end - start| / D^3
    np.testing.assert_allclose(speed[1:40], analytic, atol=DT**2 * 10 * 2.0 / duration**3)
    np.testing.assert_allclose(speed[41:], 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="move_steps"):
        minimum_jerk(start, end, 10, 11)


def test_demonstrations_within_limits_and_reach_the_goal(env, goals):
    oracle = XArmOracle(env)
    for goal in goals:
        command = reach_trajectory(goal)
        np.testing.assert_allclose(command[0], START_POSE)
        assert ((command >= JOINT_LOWER) & (command <= JOINT_UPPER)).all()
        assert (np.abs(np.gradient(command, DT, axis=0)) <= 0.9 * VELOCITY_LIMITS).all()
        states = oracle.demonstrate(goal).numpy()
        assert states.shape == (N_STEPS, 9)
        assert (np.abs(np.gradient(states[:, :6], DT, axis=0)) <= VELOCITY_LIMITS).all()
        assert np.linalg.norm(states[-1, 6:] - goal.numpy()) < 1e-3
        # the recorded tool point is the forward kinematics of the recorded joints
        np.testing.assert_allclose(
            states[:, 6:], tool_position(torch.from_numpy(states[:, :6])), atol=1e-6
        )
    with pytest.raises(ValueError, match="outside the goal box"):
        oracle.demonstrate([0.0, 0.0, 0.3])


def test_rollout_deterministic_and_clipped(env):
    command = reach_trajectory([0.3, 0.1, 0.2])
    np.testing.assert_array_equal(env.rollout(command).numpy(), env.rollout(command).numpy())
    bad = command.copy()
    bad[MOVE_STEPS:, 2] = JOINT_UPPER[2] + 0.3
    with pytest.warns(JointLimitWarning, match="0.3"):
        env.rollout(bad)
    with pytest.raises(ValueError, match=r"\(90, 6\)"):
        env.rollout(np.zeros((90, 7)))


def test_cost_of_the_oracle_is_near_zero_and_of_standing_still_is_the_distance(env):
    def oracle_policy(goals):
        return torch.stack([torch.from_numpy(reach_trajectory(g)) for g in goals])

    result = reach_cost(oracle_policy, "interior", 2, env=env)
    assert result.goals.shape == (8, 3) and result.per_goal.shape == (8,)
    assert result.mean < 1e-3
    # never moving leaves the tool where forward kinematics puts it at the start pose
    still = reach_cost(
        lambda g: torch.tensor(START_POSE).expand(len(g), N_STEPS, 6), "grid", 2, env=env
    )
    expected = (
        reach_goals("grid", 2) - tool_position(torch.tensor(START_POSE, dtype=torch.float64))
    ).norm(dim=-1)
    torch.testing.assert_close(still.per_goal, expected, atol=1e-3, rtol=0)
    with pytest.raises(ValueError, match="must return shape"):
        reach_cost(lambda g: torch.zeros(len(g), N_STEPS, 7), "grid", 2, env=env)
    with pytest.raises(ValueError, match="kind must be"):
        reach_goals("random")


def test_goal_sets():
    assert reach_goals().shape == (27, 3) and reach_goals("interior").shape == (27, 3)
    box = goal_box()
    sobol = reach_goals("sobol", 64)
    assert sobol.shape == (64, 3) and bool(((sobol > box[0]) & (sobol < box[1])).all())
    interior = reach_goals("interior", 2)
    assert bool(((interior > box[0]) & (interior < box[1])).all())


def test_database_deterministic_and_cached(tmp_path, monkeypatch):
    first = xarm_database.generate_xarm_database(3, seed=4, chunk_size=2, progress=False)
    second = xarm_database.generate_xarm_database(3, seed=4, chunk_size=3, progress=False)
    for name in ("trajectories", "commands", "goals", "targets"):
        torch.testing.assert_close(getattr(first, name), getattr(second, name), rtol=0, atol=0)
    torch.testing.assert_close(first.goals, first.trajectories[:, -1, 6:])
    assert float(first.errors.max()) < 1e-3 and list(first.kinds) == ["reach"] * 3

    monkeypatch.setenv("TORCHPROMP_CACHE", str(tmp_path))
    monkeypatch.setitem(xarm_database.XARM_PRESETS, "small", {"n": 3, "seed": 4})
    loaded = xarm_database.load_xarm_database("small", progress=False)
    path = xarm_database._cache_path("small")
    assert path.exists() and not path.with_suffix(".chunks").exists()
    torch.testing.assert_close(loaded.trajectories, first.trajectories, rtol=0, atol=0)
    torch.testing.assert_close(read_database(path).commands, first.commands, rtol=0, atol=0)
    path.write_bytes(path.read_bytes()[:100])  # truncated: regenerated with a warning
    with pytest.warns(RuntimeWarning, match="regenerating"):
        again = xarm_database.load_xarm_database("small", progress=False)
    torch.testing.assert_close(again.trajectories, first.trajectories, rtol=0, atol=0)
    with pytest.raises(ValueError, match="name must be one of"):
        xarm_database.load_xarm_database("huge")


def test_goal_box_is_inside_the_workspace():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        box = goal_box()
    assert box.shape == (2, 3) and bool((box[0] < box[1]).all())
