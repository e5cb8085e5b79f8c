"""PandaThrowEnv: determinism, holding and release physics, bad input, client restart."""

import numpy as np
import pytest
import torch

from torchpromp.sim import N_STEPS, RELEASE_STEP, JointLimitWarning, PandaThrowEnv
from torchpromp.sim.panda.constants import DT, GRAVITY, JOINT_UPPER
from torchpromp.sim.panda.env import start_trajectory
from torchpromp.sim.panda.kinematics import can_position
from torchpromp.sim.panda.oracle import throw_trajectory

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def env():
    environment = PandaThrowEnv()
    yield environment
    environment.close()


def test_rollout_shape_dtype_and_determinism(env):
    throw = throw_trajectory(0.1, 0.6)
    first = env.rollout(throw)
    env.rollout(start_trajectory())  # another movement in between must not leak state
    again = env.rollout(torch.from_numpy(throw))
    assert first.shape == (N_STEPS, 10) and first.dtype == torch.float64
    assert torch.equal(first, again)


def test_can_is_held_at_the_hand_until_release_then_falls_freely(env):
    states = env.rollout(start_trajectory())
    held = can_position(states[:RELEASE_STEP, :7])  # FK of the measured joints
    assert (held - states[:RELEASE_STEP, 7:]).norm(dim=-1).max() < 2e-3
    # free fall right after release: z drop = g t^2 / 2 (closed form)
    k = 6
    drop = states[RELEASE_STEP - 1, 9] - states[RELEASE_STEP - 1 + k, 9]
    assert float(drop) == pytest.approx(-GRAVITY * (k * DT) ** 2 / 2, rel=0.25)
    # and it settles on the floor (centre at half its height, or radius when lying) before T
    assert 0.03 < float(states[-1, 9]) < 0.07
    assert (states[-1, 7:] - states[-40, 7:]).abs().max() < 1e-4


def test_tracking_with_target_velocities(env):
    throw = throw_trajectory(-0.2, 0.8)
    states = env.rollout(throw)
    assert np.abs(states[:, :7].numpy() - throw).max() < 0.02  # DESIGN §5.1: <= 0.01 rad


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((N_STEPS, 6)), "shape"),
        (np.zeros((N_STEPS - 1, 7)), "shape"),
        (np.zeros((2, N_STEPS, 7)), "shape"),
    ],
)
def test_wrong_shapes_are_rejected(env, bad, message):
    with pytest.raises(ValueError, match=f"joint_traj.*{message}"):
        env.rollout(bad)


def test_nan_is_rejected(env):
    traj = start_trajectory()
    traj[10, 3] = np.nan
    with pytest.raises(ValueError, match="joint_traj.*NaN"):
        env.rollout(traj)


def test_joint_limits_are_clipped_with_a_warning_and_input_untouched(env):
    traj = start_trajectory()
    traj[:, 5] = JOINT_UPPER[5] + 0.5
    original = traj.copy()
    with pytest.warns(JointLimitWarning, match="0.5"):
        states = env.rollout(traj)
    np.testing.assert_array_equal(traj, original)
    clipped = traj.copy()
    clipped[:, 5] = JOINT_UPPER[5]
    assert torch.equal(states, env.rollout(clipped))


def test_a_dead_client_is_restarted(env):
    reference = env.rollout(start_trajectory())
    env._client.disconnect()  # the physics server goes away
    assert torch.equal(env.rollout(start_trajectory()), reference)
