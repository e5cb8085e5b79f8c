"""torchpromp.Task: layout, validation of every field and of the callables' outputs; boxes and goal sets."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

import torchpromp as tp
from torchpromp.task import as_box, box_grid, goal_set

BOX = torch.tensor([[-1.0, -2.0], [1.0, 2.0]], dtype=torch.float64)


def make(**changes):
    fields = {
        "blocks": {"arm": 3, "ball": 2, "extra": 1},
        "robot": "arm",
        "goal": ("ball", (0, 1)),
        "goal_bounds": BOX,
        "n_steps": 20,
    }
    fields.update(changes)
    return tp.Task(**fields)


def test_layout_is_read_from_the_blocks():
    task = make()
    assert task.n_dims == 6 and task.robot_size == 3 and task.goal_size == 2
    assert task.columns("arm").tolist() == [0, 1, 2]
    assert task.columns("extra").tolist() == [5]
    assert task.goal_columns.tolist() == [3, 4]
    traj = torch.arange(20 * 6, dtype=torch.float64).reshape(20, 6)
    assert torch.equal(task.goal_of(traj), traj[-1, 3:5])
    assert torch.equal(task.outcome(traj), traj[-1, 3:5])
    assert torch.equal(task.robot_part(traj), traj[:, :3])
    assert task.goal == tp.Goal("ball", (0, 1), step=-1) and task.goal_time == -1
    one = make(goal=tp.Goal("ball", [1], step=5), goal_bounds=[[0.0], [1.0]])
    assert one.goal_columns.tolist() == [4] and torch.equal(one.goal_of(traj), traj[5, 4:5])


def test_fields_are_copied_and_read_only():
    box = BOX.clone()
    task = make(goal_bounds=box)
    box[0, 0] = 5.0
    assert task.goal_bounds[0, 0] == -1.0
    with pytest.raises(AttributeError):
        task.robot = "ball"
    assert task.replace(n_steps=30).n_steps == 30 and task.n_steps == 20


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"blocks": {}}, "Task.blocks"),
        ({"blocks": {"arm": 0, "ball": 2}}, r"Task.blocks\['arm'\]"),
        ({"robot": "hand"}, "Task.robot"),
        ({"goal": ("cup", (0,))}, "Task.goal block"),
        ({"goal": ("arm", (0,))}, "differ from the robot block"),
        ({"goal": ("ball", (0, 2))}, "Task.goal dims"),
        ({"goal": ("ball", (0, 0))}, "Task.goal dims"),
        ({"goal": "ball"}, r"Task.goal must be a Goal or \(block, dims\)"),
        ({"goal_bounds": torch.tensor([[1.0, -2.0], [1.0, 2.0]])}, "lower < upper"),
        ({"goal_bounds": torch.tensor([[0.0, 3.0], [1.0, 2.0]])}, "lower < upper"),
        ({"goal_bounds": torch.tensor([[0.0, float("nan")], [1.0, 2.0]])}, "Task.goal_bounds"),
        ({"goal_bounds": torch.tensor([[0.0], [1.0]])}, r"\(2, 2\) for the 2 goal dims"),
        (
            {"goal_bounds": torch.zeros(3, 2)},
            r"Task.goal_bounds must have shape \(2, q\).*pass Task.goal_bounds.T",
        ),
        ({"n_steps": 1}, "Task.n_steps"),
        ({"goal": tp.Goal("ball", (0, 1), step=20)}, "Task.goal step"),
        ({"goal": tp.Goal("ball", (0, 1), step=-21)}, "Task.goal step"),
        ({"dt": 0.0}, "Task.dt"),
        ({"dt": float("inf")}, "Task.dt"),
        ({"joint_limits": torch.zeros(2, 2)}, r"Task.joint_limits must be \(2, 3\)"),
        ({"joint_limits": torch.tensor([[0.0, 0, 0], [1.0, -1.0, 1]])}, "Task.joint_limits"),
        ({"velocity_limits": torch.ones(2)}, r"Task.velocity_limits must be \(3,\)"),
        ({"velocity_limits": torch.tensor([1.0, 0.0, 1.0])}, "Task.velocity_limits"),
    ],
)
def test_bad_fields_raise_value_error_naming_the_field(changes, match):
    with pytest.raises(ValueError, match=match):
        make(**changes)


def test_callables_must_be_callable():
    with pytest.raises(TypeError, match="Task.demonstrate"):
        make(demonstrate=3)


def _demo(goal):
    return torch.zeros(20, 6)


@pytest.mark.parametrize(
    "output, match",
    [
        (
            torch.zeros(19, 6),
            r"Task.demonstrate\(goal\) must have shape \(n_steps, D\) = \(20, 6\)",
        ),
        (torch.full((20, 6), float("nan")), r"Task.demonstrate\(goal\) contains 120 NaN"),
        ("hello", r"Task.demonstrate\(goal\) must be"),
    ],
)
def test_demonstrator_output_is_checked(output, match):
    task = make(demonstrate=lambda goal: output)
    with pytest.raises(ValueError, match=match):
        task.run_demonstrate(torch.zeros(2))


def test_executor_output_and_input_are_checked():
    task = make(execute=lambda robot: torch.zeros(20, 5))
    with pytest.raises(ValueError, match=r"Task.execute\(robot_trajectory\)"):
        task.run_execute(torch.zeros(20, 3))
    with pytest.raises(ValueError, match="robot_trajectory"):
        task.run_execute(torch.zeros(20, 4))
    with pytest.raises(ValueError, match="no execute"):
        make().run_execute(torch.zeros(20, 3))
    with pytest.raises(ValueError, match=r"goal must have shape \(2,\)"):
        make(demonstrate=_demo).run_demonstrate(torch.zeros(3))


def test_callables_are_called_with_checked_copies():
    seen = []

    def demo(goal):
        seen.append(goal)
        goal += 1.0  # a careless demonstrator must not alter the caller's goal
        return np.ones((20, 6))

    task = make(demonstrate=demo)
    goal = torch.zeros(2, dtype=torch.float64)
    out = task.run_demonstrate(goal)
    assert out.dtype == torch.float64 and out.shape == (20, 6) and torch.equal(goal, torch.zeros(2))


def test_make_model_fits_the_task_layout():
    task = make()
    t = torch.linspace(0, 1, 20, dtype=torch.float64)
    trajs = torch.stack(
        [torch.stack([a * t, t, -t, a * t**2, t + a, t * 0 + a], -1) for a in (0.5, 1, 1.5, 2)]
    )
    model = task.make_model(n_basis=4).fit(trajs)
    assert model.blocks == task.blocks and model.basis.n_steps == 20


# ----------------------------------------------------------------------------------------- boxes


def test_as_box_names_the_argument():
    with pytest.raises(ValueError, match="my_box"):
        as_box(torch.tensor([[0.0, 1.0], [1.0, 1.0]]), "my_box")


@pytest.mark.parametrize("q", [1, 2, 3])
def test_box_grid_any_dimension_equals_itertools_product(q):
    lo, hi = -np.arange(1, q + 1, dtype=float), np.arange(1, q + 1, dtype=float) * 2
    bounds = torch.tensor(np.stack([lo, hi]))
    grid = box_grid(bounds, 3)
    axes = [np.linspace(lo[j], hi[j], 3) for j in range(q)]
    np.testing.assert_allclose(
        grid.numpy(), np.array(list(itertools.product(*axes))), rtol=0, atol=1e-15
    )
    inner = box_grid(bounds, 2, interior=True)
    centres = [lo[j] + (hi[j] - lo[j]) * np.array([0.25, 0.75]) for j in range(q)]
    np.testing.assert_allclose(
        inner.numpy(), np.array(list(itertools.product(*centres))), atol=1e-15
    )


def test_goal_set_sobol_is_fixed_size_inside_the_box_and_reproducible():
    bounds = torch.tensor([[0.0, -1.0, 2.0], [1.0, 1.0, 3.0]], dtype=torch.float64)
    pts = goal_set(bounds, 64, "sobol", seed=3)
    assert pts.shape == (64, 3)
    assert ((pts >= bounds[0]) & (pts <= bounds[1])).all()
    assert torch.equal(pts, goal_set(bounds, 64, "sobol", seed=3))
    # low discrepancy: the mean of uniform points over the box is its centre
    assert torch.allclose(pts.mean(0), bounds.mean(0), atol=0.02)
    assert goal_set(bounds, 2, "interior").shape == (8, 3)
    with pytest.raises(ValueError, match="kind"):
        goal_set(bounds, 2, "halton")
