"""GP-based Bayesian optimisation (``method="gp-bo"``) against closed-form maxima."""

from __future__ import annotations

import pytest
import torch

from torchpromp import optim

pytest.importorskip("botorch")

UNIT_2D = torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=torch.float64)
# a small budget keeps the default suite fast: a GP step costs ~0.1-0.3 s on a CPU core
SMALL = {"max_evals": 24, "n_init": 8}


def smooth_2d(x: torch.Tensor) -> torch.Tensor:
    """A smooth, anisotropic, non-separable bump: maximum 1 at (0.62, 0.31), found in closed form
    (exp of a negative definite quadratic)."""
    d = x - torch.tensor([0.62, 0.31], dtype=x.dtype)
    h = torch.tensor([[6.0, 2.0], [2.0, 3.0]], dtype=x.dtype)
    return torch.exp(-torch.einsum("ni,ij,nj->n", d, h, d))


def test_registered():
    assert "gp-bo" in optim.available_methods()


def test_finds_maximum_of_smooth_2d_function_within_budget():
    result = optim.maximize(smooth_2d, UNIT_2D, method="gp-bo", seed=0, **SMALL)
    assert result.n_evaluations == SMALL["max_evals"]
    assert result.value <= 1.0
    assert result.value >= 1.0 - 1e-3
    torch.testing.assert_close(
        result.x, torch.tensor([0.62, 0.31], dtype=torch.float64), atol=0.03, rtol=0
    )
    # the GP steps, not the initial design, found it: better than Sobol points alone
    sobol_only = optim.maximize(smooth_2d, UNIT_2D, method="gp-bo", seed=0, max_evals=8, n_init=8)
    assert result.value > sobol_only.value


def test_boundary_maximum_on_a_corner():
    # increasing in both coordinates on a shifted box: the maximum is the upper corner (3, 1)
    bounds = torch.tensor([[1.0, -2.0], [3.0, 1.0]], dtype=torch.float64)
    f = lambda x: torch.sin(0.4 * x[:, 0]) + 0.5 * x[:, 1]
    result = optim.maximize(f, bounds, method="gp-bo", seed=2, max_evals=10, n_init=8)
    top = float(f(torch.tensor([[3.0, 1.0]], dtype=torch.float64))[0])
    assert result.value == pytest.approx(top, abs=1e-12)  # corners are in the initial design
    assert ((result.x >= bounds[0]) & (result.x <= bounds[1])).all()


def test_same_seed_same_result_other_seed_other_search():
    torch.manual_seed(5)
    state = torch.random.get_rng_state()
    first = optim.maximize(smooth_2d, UNIT_2D, method="gp-bo", seed=3, max_evals=14, n_init=8)
    assert torch.equal(torch.random.get_rng_state(), state)  # caller's RNG untouched
    torch.manual_seed(77)
    second = optim.maximize(smooth_2d, UNIT_2D, method="gp-bo", seed=3, max_evals=14, n_init=8)
    assert torch.equal(first.x, second.x) and first.value == second.value
    assert torch.equal(first.history.values, second.history.values)
    other = optim.maximize(smooth_2d, UNIT_2D, method="gp-bo", seed=4, max_evals=14, n_init=8)
    assert not torch.equal(first.x, other.x)


def test_black_box_no_gradients_and_minus_inf_tolerated():
    calls = []

    def f(x):
        calls.append(torch.is_grad_enabled() or x.requires_grad)
        value = torch.as_tensor(smooth_2d(x.detach()).numpy())  # not differentiable in torch
        return torch.where(x[:, 0] < 0.1, torch.full_like(value, -float("inf")), value)

    result = optim.maximize(f, UNIT_2D, method="gp-bo", seed=1, max_evals=14, n_init=8)
    assert not any(calls)
    assert result.n_evaluations == 14
    assert result.value > 0.5 and float(result.x[0]) >= 0.1


@pytest.mark.parametrize(
    "options, error, match",
    [
        ({"max_evals": 0}, ValueError, "max_evals"),
        ({"max_evals": 5, "n_init": 6}, ValueError, r"n_init must be in \[1, max_evals = 5\]"),
        ({"n_init": 2.5}, ValueError, "n_init"),
        ({"num_restarts": 8, "raw_samples": 4}, ValueError, "num_restarts <= raw_samples"),
        ({"maxiter": True}, ValueError, "maxiter"),
        ({"n_evals": 10}, TypeError, "max_evals"),
    ],
)
def test_bad_options_are_named(options, error, match):
    with pytest.raises(error, match=match):
        optim.maximize(smooth_2d, UNIT_2D, method="gp-bo", **options)


@pytest.mark.slow
def test_default_budget_matches_tpe_and_reaches_maximum():
    result = optim.maximize(smooth_2d, UNIT_2D, method="gp-bo", seed=0)
    assert result.n_evaluations == 100  # TPE-100's budget
    tpe = optim.maximize(smooth_2d, UNIT_2D, method="tpe", seed=0)
    assert result.value >= tpe.value
    assert result.value >= 1.0 - 1e-5  # the maximum is 1; 100 evaluations reach it to ~4e-6
