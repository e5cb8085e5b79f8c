"""pytorch-kinematics chain against pybullet's own link states, and the Jacobian velocity."""

import numpy as np
import pytest
import torch

from torchpromp.sim import PandaThrowEnv, panda_chain
from torchpromp.sim.panda.constants import HAND_LINK, JOINT_LOWER, JOINT_UPPER
from torchpromp.sim.panda.kinematics import can_position, can_velocity, hand_pose

pytestmark = pytest.mark.sim


def test_hand_pose_matches_pybullet_on_random_configurations():
    rng = np.random.default_rng(0)
    q = rng.uniform(JOINT_LOWER, JOINT_UPPER, size=(20, 7))
    pose = hand_pose(torch.from_numpy(q))  # batched
    env = PandaThrowEnv()
    client = env._client
    for i in range(len(q)):
        for j in range(7):
            client.resetJointState(env.robot, j, q[i, j])
        link = client.getLinkState(env.robot, HAND_LINK, computeForwardKinematics=True)
        np.testing.assert_allclose(pose[i, :3, 3].numpy(), link[4], atol=1e-5)
        rotation = np.asarray(client.getMatrixFromQuaternion(link[5])).reshape(3, 3)
        np.testing.assert_allclose(pose[i, :3, :3].numpy(), rotation, atol=1e-5)
    env.close()


def test_can_velocity_is_the_derivative_of_can_position():
    rng = np.random.default_rng(1)
    q = torch.from_numpy(rng.uniform(JOINT_LOWER, JOINT_UPPER, size=(6, 7)))
    qd = torch.from_numpy(rng.normal(size=(6, 7)))
    eps = 1e-6
    finite = (can_position(q + eps * qd) - can_position(q - eps * qd)) / (2 * eps)
    torch.testing.assert_close(can_velocity(q, qd), finite, atol=1e-8, rtol=0)


def test_batched_shapes_and_gradients():
    q = torch.zeros(2, 3, 7, dtype=torch.float64, requires_grad=True)
    assert hand_pose(q).shape == (2, 3, 4, 4)
    assert torch.autograd.gradcheck(
        lambda x: can_position(x), (torch.rand(2, 7, dtype=torch.float64, requires_grad=True),)
    )
    assert panda_chain().n_joints == 7


def test_bad_joint_vectors_are_rejected():
    with pytest.raises(ValueError, match="q"):
        hand_pose(torch.zeros(3, 6))
    with pytest.raises(ValueError, match="q.*NaN"):
        can_position(torch.full((7,), float("nan")))
