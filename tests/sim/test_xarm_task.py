"""The xArm reach as a Task: its layout, Alg 1 / Alg 2 / Alg 3 through the public API, the task
cost of a perfect policy, and ``torchpromp run`` on it."""

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import torchpromp as tp
from torchpromp.cli import app
from torchpromp.sim import xarm
from torchpromp.sim.xarm.oracle import reach_trajectory
from torchpromp.sim.xarm.task import xarm_reach_task

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def demos():
    task = xarm_reach_task(cost_grid=None)
    return torch.stack(
        [task.run_demonstrate(torch.tensor(g)) for g in ([0.25, -0.2, 0.2], [0.45, 0.2, 0.35])]
    )


def test_layout_differs_from_the_throw():
    task = xarm_reach_task()
    assert task.blocks == {"joints": 6, "tool": 3} and task.robot == "joints"
    assert task.goal == tp.Goal("tool", (0, 1, 2), step=-1) and task.goal_size == 3
    torch.testing.assert_close(task.goal_bounds, xarm.goal_box())
    np.testing.assert_allclose(task.joint_limits.numpy(), [xarm.JOINT_LOWER, xarm.JOINT_UPPER])
    np.testing.assert_allclose(task.velocity_limits.numpy(), xarm.VELOCITY_LIMITS)
    assert task.n_steps * task.dt == pytest.approx(1.5)
    with pytest.raises(ValueError, match="demonstrator must be"):
        xarm_reach_task(demonstrator="database")


def test_cost_of_a_perfect_policy_is_near_zero():
    class Perfect:
        def goal_policy(self, goals):
            return torch.stack([torch.from_numpy(reach_trajectory(g)) for g in goals])

    metrics = xarm_reach_task(cost_grid=2).run_cost(Perfect())
    assert set(metrics) == {"task_cost", "task_cost_interior"}
    assert max(metrics.values()) < 1e-3


@pytest.mark.parametrize("strategy", ["imitation", "intrinsic", "active"])
def test_algorithms_run_through_the_public_api(demos, strategy):
    task = xarm_reach_task(cost_grid=None)
    result = tp.active.learn(task, demos, strategy=strategy, n_iterations=1, seed=0)
    assert result.trajectories.shape == (3, 90, 9) and len(result.records) == 2
    record = result.records[-1]
    assert record["modality"] in ("imitation", "intrinsic")
    if (
        record["modality"] == "imitation"
    ):  # Alg 1 asks for a goal in the 3-D box; the oracle reaches it
        goal = torch.tensor(record["query"], dtype=torch.float64)
        assert goal.shape == (3,) and bool(
            ((goal >= task.goal_bounds[0]) & (goal <= task.goal_bounds[1])).all()
        )
        assert float((result.trajectories[-1, -1, 6:] - goal).norm()) < 2e-3
    again = tp.active.learn(task, demos, strategy=strategy, n_iterations=1, seed=0)
    torch.testing.assert_close(again.trajectories, result.trajectories, rtol=0, atol=0)


@pytest.mark.slow
def test_cli_run_writes_results_and_resumes(tmp_path):
    runner = CliRunner()
    args = [
        "run",
        "--task",
        "xarm-reach",
        "--strategies",
        "il_active,il_random",
        "--reps",
        "2",
        "--iterations",
        "1",
        "--cost-grid",
        "2",
        "--out",
        str(tmp_path),
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    payload = json.loads((tmp_path / "xarm-reach.json").read_text())
    final = payload["final"]["task_cost_interior"]
    assert final["iteration"] == 1 and final["il_active"]["n"] == 2
    diff = final["paired_difference"]
    assert diff["low"] <= diff["mean"] <= diff["high"] and diff["of"] == "il_active - il_random"
    assert (tmp_path / "xarm-reach.png").stat().st_size > 1000
    rows = (tmp_path / "xarm-reach.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2 * 2  # header + strategies x reps x iterations 0..1
    again = runner.invoke(app, args)  # every unit is checkpointed: nothing reruns
    assert (
        again.exit_code == 0
        and json.loads((tmp_path / "xarm-reach.json").read_text())["final"] == payload["final"]
    )
