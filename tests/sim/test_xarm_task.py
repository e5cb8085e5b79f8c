"""The xArm reach as a Task: its layout and the task cost of a perfect policy."""

import numpy as np
import pytest
import torch

from torchpromp.sim import xarm
from torchpromp.sim.xarm_oracle import reach_trajectory
from torchpromp.sim.xarm_task import VIA_POINT, xarm_reach_task

pytestmark = pytest.mark.sim


def test_layout_differs_from_the_throw():
    task = xarm_reach_task()
    assert task.blocks == {"joints": 6, "tool": 3} and task.robot == "joints"
    assert task.goal == ("tool", (0, 1, 2)) and task.goal_time == -1 and task.goal_size == 3
    torch.testing.assert_close(task.goal_bounds, xarm.goal_box())
    np.testing.assert_allclose(task.joint_limits.numpy(), [xarm.JOINT_LOWER, xarm.JOINT_UPPER])
    np.testing.assert_allclose(task.velocity_limits.numpy(), xarm.VELOCITY_LIMITS)
    assert task.n_steps * task.dt == pytest.approx(1.5)
    assert task.via_point() == VIA_POINT
    with pytest.raises(ValueError, match="demonstrator must be"):
        xarm_reach_task(demonstrator="database")


def test_cost_of_a_perfect_policy_is_near_zero():
    class Perfect:
        def goal_policy(self, goals, **via_point):
            assert via_point == VIA_POINT
            return torch.stack([torch.from_numpy(reach_trajectory(g)) for g in goals])

    metrics = xarm_reach_task(cost_grid=2).run_cost(Perfect())
    assert set(metrics) == {"task_cost", "task_cost_interior"}
    assert max(metrics.values()) < 1e-3
