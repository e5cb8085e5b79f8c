"""Layout and Goal: one validation of blocks, their columns and weight indices, goals checked against them."""

from __future__ import annotations

import pytest
import torch

import torchpromp as tp
from torchpromp.layout import Goal, Layout


def test_columns_and_weight_index_match_a_hand_written_layout():
    layout = Layout({"arm": 3, "cup": 1, "ball": 2})
    # state columns: arm 0 1 2 | cup 3 | ball 4 5; with M = 4 weights per dim, dimension-major
    assert layout.n_dims == 6
    assert layout.columns("arm").tolist() == [0, 1, 2]
    assert layout.columns("cup").tolist() == [3]
    assert layout.columns("ball").tolist() == [4, 5]
    assert layout.weight_index("cup", 4).tolist() == [12, 13, 14, 15]
    assert layout.weight_index("ball", 4).tolist() == list(range(16, 24))
    assert layout.offset("ball") == 4


def test_weight_index_selects_the_block_of_a_basis_fit():
    basis = tp.RBFBasis(n_basis=5, n_steps=30)
    layout = Layout({"a": 2, "b": 3})
    traj = torch.randn(30, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    w = basis.fit(traj[None])[0]
    w_b = basis.fit(traj[None, :, layout.columns("b")])[0]
    torch.testing.assert_close(w[layout.weight_index("b", 5)], w_b)


def test_the_accepted_forms_give_equal_layouts():
    ref = Layout({"x": 1, "y": 1})
    assert Layout([("x", 1), ("y", 1)]) == ref == Layout(["x", "y"]) == Layout(ref)
    assert Layout({"y": 1, "x": 1}) != ref  # order matters
    assert hash(Layout(["x", "y"])) == hash(ref)
    assert repr(ref) == "Layout({'x': 1, 'y': 1})"
    assert dict(ref) == {"x": 1, "y": 1} and list(ref) == ["x", "y"] and len(ref) == 2


@pytest.mark.parametrize(
    "blocks, error, match",
    [
        ("xy", TypeError, "mapping name -> width"),
        (5, TypeError, "mapping name -> width"),
        ({}, ValueError, "at least one block"),
        ([], ValueError, "at least one block"),
        (["x", "x"], ValueError, "repeated names"),
        ([("x", 1, 2)], TypeError, "pairs"),
        ({1: 2}, TypeError, "names \\(str\\)"),
        ({"x": 0}, ValueError, "blocks\\['x'\\]"),
        ({"x": 1.5}, (TypeError, ValueError), "blocks\\['x'\\]"),
    ],
)
def test_bad_blocks_raise_naming_the_argument(blocks, error, match):
    with pytest.raises(error, match=match):
        Layout(blocks)


def test_an_unknown_block_names_the_valid_ones():
    with pytest.raises(ValueError, match=r"valid block names are \['arm'\]"):
        Layout({"arm": 2}).columns("hand")


def test_goal_is_validated_against_a_layout():
    layout = Layout({"arm": 2, "ball": 3})
    assert Goal("ball", -1).validate(layout).dims == (2,)
    assert Goal.of(("ball", [0, 2])) == Goal("ball", (0, 2), step=-1)
    assert Goal("ball", (0, 1), step=(3, 9)).size == 4
    assert Goal("ball", (0, 1), phase=0.5).phases() == [0.5]
    with pytest.raises(ValueError, match="goal dims of block 'ball'"):
        Goal("ball", (3,)).validate(layout)
    with pytest.raises(ValueError, match="goal block 'cup' does not exist"):
        Goal("cup", (0,)).validate(layout)
    with pytest.raises(TypeError, match="Goal.dims"):
        Goal("ball", (0.5,))
    with pytest.raises(TypeError, match="Goal.step"):
        Goal("ball", (0,), step=1.0)
    with pytest.raises(ValueError, match="Goal.phase"):
        Goal("ball", (0,), phase=1.5)
    with pytest.raises(TypeError, match="a goal must be"):
        Goal.of("ball")


def test_models_tasks_and_distributions_share_the_layout():
    basis = tp.RBFBasis(n_basis=4, n_steps=20)
    model = tp.BayesianProMP(basis, blocks=["a", ("b", 2)])
    assert model.layout == Layout({"a": 1, "b": 2})
    task = tp.Task(
        blocks={"a": 1, "b": 2}, robot="a", goal=("b", (0,)), goal_bounds=[[0.0], [1.0]], n_steps=20
    )
    assert task.layout == model.layout
    assert task.columns("b").tolist() == model.block_dims("b").tolist() == [1, 2]


def test_a_goal_by_phase_equals_the_goal_at_that_step():
    basis = tp.RBFBasis(n_basis=5, n_steps=21)
    t = torch.linspace(0, 1, 21, dtype=torch.float64)
    demos = torch.stack(
        [torch.stack([a * t, a * t**2 + 0.1 * a], -1) for a in (0.5, 1.0, 1.5, 2.0)]
    )
    model = tp.BayesianProMP(basis, blocks={"arm": 1, "ball": 1}, n_components=1).fit(demos)
    by_step, by_phase = Goal("ball", (0,), step=10), Goal("ball", (0,), phase=0.5)
    torch.testing.assert_close(model.via_point_map(by_phase), model.via_point_map(by_step))
    values = torch.tensor([[0.3], [0.6]], dtype=torch.float64)
    torch.testing.assert_close(
        model.map_trajectory(values, by_phase, "arm"), model.map_trajectory(values, by_step, "arm")
    )
    assert model.condition_on_goal(values, by_phase, "arm").batch_shape == (2,)
    with pytest.raises(TypeError, match="output"):
        model.goal_joint(by_step)
