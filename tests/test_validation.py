"""Integer arguments: one rule everywhere (``check_int``), seen through the public entry points."""

import numpy as np
import pytest
import torch

from torchpromp import RBFBasis, active
from torchpromp._validation import check_finite, check_int
from torchpromp.bgmm import BayesianGMM


@pytest.mark.parametrize("value", [3, np.int64(3), np.int32(3), torch.tensor(3).item()])
def test_integral_values_are_accepted_and_returned_as_int(value):
    out = check_int(value, "n", 1)
    assert out == 3 and type(out) is int


@pytest.mark.parametrize("value", [True, False, 2.0, "3", None, 0])
def test_bools_floats_strings_and_small_values_are_rejected_by_name(value):
    with pytest.raises(ValueError, match=r"n_things must be an integer >= 1"):
        check_int(value, "n_things", 1)


def test_public_entry_points_share_the_rule():
    # A bool is never a count, a numpy integer always is.
    with pytest.raises(ValueError, match="n_basis"):
        RBFBasis(n_basis=True, n_steps=100)
    assert RBFBasis(n_basis=np.int64(5), n_steps=np.int64(50)).matrix.shape == (50, 5)
    with pytest.raises(ValueError, match="n_components"):
        BayesianGMM(n_components=True).fit(torch.randn(20, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match="grid size"):
        active.box_grid(torch.tensor([[0.0], [1.0]]), True)


def test_interior_grid_is_the_cell_centres():
    bounds = torch.tensor([[0.0, -1.0], [2.0, 1.0]], dtype=torch.float64)
    grid = active.box_grid(bounds, 2, interior=True)
    expected = torch.tensor([[0.5, -0.5], [0.5, 0.5], [1.5, -0.5], [1.5, 0.5]], dtype=torch.float64)
    torch.testing.assert_close(grid, expected, rtol=0, atol=1e-15)
    assert active.box_grid(bounds, 1, interior=True).tolist() == [[1.0, 0.0]]
    with pytest.raises(ValueError, match="grid size"):
        active.box_grid(bounds, 1)


def test_check_iterations_sorts_dedups_and_names_bad_entries():
    from torchpromp._validation import check_iterations

    assert check_iterations([10, 5, 5, np.int64(20)], "eval_at") == (5, 10, 20)
    with pytest.raises(TypeError, match="eval_at must be a collection"):
        check_iterations("5,10", "eval_at")
    with pytest.raises(ValueError, match="eval_at entries must be an integer >= 1; got 0"):
        check_iterations((0, 5), "eval_at")


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_check_finite_names_bad_entries(bad):
    x = torch.ones(4, 3, dtype=torch.float64)
    x[2, 1] = bad
    with pytest.raises(ValueError, match="x contains 1 NaN or infinite"):
        check_finite(x, "x")


def test_check_finite_accepts_finite_entries_whose_sum_overflows():
    # the fast test (a finite sum) fails here; the entry-wise check must still accept the tensor
    x = torch.full((4,), torch.finfo(torch.float64).max, dtype=torch.float64)
    assert check_finite(x, "x") is x
    assert check_finite(torch.empty(0, 3), "x").numel() == 0
    assert check_finite(torch.tensor([1, 2]), "x") is not None
