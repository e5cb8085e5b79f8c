"""Acquisition optimisers against closed-form maxima and dense-grid references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torchpromp import optim
from torchpromp.optim import base

METHODS = ("gradient", "newton", "botorch", "tpe", "random")
EXACT = ("gradient", "newton", "botorch")
LOCAL = ("gradient", "newton")  # the multi-start local methods with pruning
UNIT_2D = torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=torch.float64)


def quadratic(center: torch.Tensor, hessian: torch.Tensor, top: float = 2.0):
    """``top - (x - c)ᵀ H (x - c)``: maximum ``top`` at ``c`` (box projection of c when H = I)."""

    def f(x: torch.Tensor) -> torch.Tensor:
        diff = x - center
        return top - torch.einsum("ni,ij,nj->n", diff, hessian, diff)

    return f


def bumps(seed: int, n_bumps: int = 6):
    """A sum of Gaussian bumps on the unit square with several local maxima."""
    g = torch.Generator().manual_seed(seed)
    loc = torch.rand(n_bumps, 2, generator=g, dtype=torch.float64)
    amp = 0.5 + 0.5 * torch.rand(n_bumps, generator=g, dtype=torch.float64)
    width = 0.08 + 0.12 * torch.rand(n_bumps, generator=g, dtype=torch.float64)

    def f(x: torch.Tensor) -> torch.Tensor:
        sq = ((x[:, None, :] - loc) ** 2).sum(-1)
        return (amp * torch.exp(-sq / (2 * width**2))).sum(-1)

    # curvature bound: |d²f| <= sum amp / width², so the grid maximum is below the true one by
    # at most ½·L·(h/√2)² for a grid step h
    curvature = float((amp / width**2).sum())
    return f, curvature


@pytest.fixture(scope="module")
def bump_problems():
    n = 1001
    xs = torch.linspace(0, 1, n, dtype=torch.float64)
    grid = torch.stack(torch.meshgrid(xs, xs, indexing="ij"), -1).reshape(-1, 2)
    problems = []
    for seed in range(4):
        f, curvature = bumps(seed)
        grid_max = float(f(grid).max())
        slack = 0.5 * curvature * (1.0 / (n - 1)) ** 2 / 2
        problems.append((seed, f, grid_max, slack))
    return problems


# ---------------------------------------------------------------- closed-form maxima


def interior_problem():
    a = torch.tensor([[3.0, 1.0, 0.0], [1.0, 2.0, 0.5], [0.0, 0.5, 1.0]], dtype=torch.float64)
    center = torch.tensor([0.2, -0.4, 0.6], dtype=torch.float64)
    bounds = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]], dtype=torch.float64)
    return quadratic(center, a), bounds, center, 2.0


@pytest.mark.parametrize(
    "method, tol",
    [("gradient", 1e-8), ("newton", 1e-8), ("botorch", 1e-8), ("tpe", 0.15), ("random", 0.15)],
)
def test_interior_quadratic_maximum(method, tol):
    f, bounds, center, top = interior_problem()
    x_best, f_best = optim.maximize(f, bounds, method=method, seed=0)
    assert f_best <= top + 1e-12
    assert f_best >= top - tol
    assert f_best == pytest.approx(float(f(x_best[None])[0]), abs=1e-12)
    if method in EXACT:
        torch.testing.assert_close(x_best, center, atol=1e-4, rtol=0)


@pytest.mark.parametrize(
    "center, expected",
    [
        ((1.5, 0.5), (1.0, 0.5)),  # edge
        ((1.7, -0.4), (1.0, 0.0)),  # corner
        ((0.3, 1.2), (0.3, 1.0)),  # edge
    ],
)
@pytest.mark.parametrize("method", METHODS)
def test_boundary_maximum_is_box_projection(method, center, expected):
    # isotropic quadratic: the constrained maximiser is the projection of the centre onto the box
    c = torch.tensor(center, dtype=torch.float64)
    f = quadratic(c, torch.eye(2, dtype=torch.float64), top=0.0)
    best_value = -float(((c - torch.tensor(expected, dtype=torch.float64)) ** 2).sum())
    x_best, f_best = optim.maximize(f, UNIT_2D, method=method, seed=1)
    assert ((x_best >= 0) & (x_best <= 1)).all()
    assert f_best <= best_value + 1e-12
    if method in EXACT:
        assert f_best == pytest.approx(best_value, abs=1e-9)
        torch.testing.assert_close(
            x_best, torch.tensor(expected, dtype=torch.float64), atol=1e-6, rtol=0
        )
    else:
        assert f_best >= best_value - 0.05  # no corner evaluation: edges are hard for TPE


@pytest.mark.parametrize("method", LOCAL)
def test_local_methods_reach_boundary_exactly_without_corners(method):
    # q = 6 > 4: no corner evaluation, the projection alone must land on the faces
    c = torch.tensor([1.3, -0.2, 0.5, 0.25, 2.0, -1.0], dtype=torch.float64)
    f = quadratic(c, torch.eye(6, dtype=torch.float64), top=0.0)
    bounds = torch.stack([torch.zeros(6), torch.ones(6)]).double()
    result = optim.maximize(f, bounds, method=method, seed=0)
    expected = c.clamp(0, 1)
    on_faces = [0, 1, 4, 5]
    assert result.x[on_faces].tolist() == expected[on_faces].tolist()  # exactly, not nearly
    torch.testing.assert_close(result.x, expected, atol=1e-6, rtol=0)


@pytest.mark.parametrize("method", LOCAL)
def test_one_dimensional_box(method):
    f = lambda x: torch.sin(3 * x[:, 0])  # noqa: E731 - max 1 at pi/6 in [0, 2]
    x_best, f_best = optim.maximize(f, [[0.0], [2.0]], method=method)
    assert f_best == pytest.approx(1.0, abs=1e-10)
    assert float(x_best[0]) == pytest.approx(math.pi / 6, abs=1e-4)


# ---------------------------------------------------------------- multimodal, dense-grid reference


@pytest.mark.parametrize(
    "method, tol",
    [("gradient", 0.0), ("newton", 0.0), ("botorch", 0.0), ("tpe", 0.15), ("random", 0.1)],
)
def test_multimodal_bumps_reach_grid_maximum(bump_problems, method, tol):
    for seed, f, grid_max, slack in bump_problems[:2] if method == "tpe" else bump_problems:
        result = optim.maximize(f, UNIT_2D, method=method, seed=seed)
        assert result.value <= grid_max + slack, (seed, result.value, grid_max)
        assert result.value >= grid_max - tol - 1e-9, (seed, result.value, grid_max)


@pytest.mark.parametrize("method", LOCAL)
def test_pruning_trailing_restarts_keeps_the_result_and_saves_evaluations(method):
    # many bumps in 3-D: the restarts land in different basins at different speeds
    totals = {True: 0, False: 0}
    for seed in range(8):
        g = torch.Generator().manual_seed(100 + seed)
        loc, width = (
            torch.rand(12, 3, generator=g, dtype=torch.float64),
            0.05 + 0.2 * torch.rand(12, generator=g),
        )

        def f(x):
            return torch.exp(-((x[:, None, :] - loc) ** 2).sum(-1) / (2 * width.double() ** 2)).sum(
                -1
            )

        bounds = torch.tensor([[0.0] * 3, [1.0] * 3], dtype=torch.float64)
        runs = {
            p: optim.maximize(f, bounds, method=method, seed=seed, prune=p) for p in (True, False)
        }
        assert runs[True].value == runs[False].value, seed
        assert torch.equal(runs[True].x, runs[False].x), seed
        for p in totals:
            totals[p] += runs[p].n_evaluations
    # Newton's starts converge in a few calls here, before pruning has anything to cut
    assert totals[True] < totals[False] if method == "gradient" else totals[True] <= totals[False]


@pytest.mark.parametrize("method", LOCAL)
def test_local_methods_at_least_tpe_on_multimodal(bump_problems, method):
    for seed, f, _, _ in bump_problems:
        local = optim.maximize(f, UNIT_2D, method=method, seed=seed)
        tpe = optim.maximize(f, UNIT_2D, method="tpe", seed=seed)
        assert local.value >= tpe.value, seed


# ---------------------------------------------------------------- result, history, determinism


@pytest.mark.parametrize("method", METHODS)
def test_result_and_history_consistent(method):
    f, bounds, _, _ = interior_problem()
    result = optim.maximize(f, bounds, method=method, seed=3)
    assert result.method == method
    assert result.x.shape == (3,) and result.x.dtype == torch.float64
    assert isinstance(result.value, float)
    x_best, f_best = result
    assert f_best == pytest.approx(float(f(x_best[None])[0]), abs=1e-12)  # value is f at x
    history = result.history
    assert bool((history.values.diff() >= 0).all())
    assert bool((history.evaluations.diff() > 0).all())
    assert int(history.evaluations[-1]) == result.n_evaluations
    assert float(history.values[-1]) == result.value
    expected_evals = {"tpe": 100, "random": 1000}
    if method in expected_evals:
        assert result.n_evaluations == expected_evals[method]


@pytest.mark.parametrize("method", METHODS)
def test_deterministic_and_leaves_global_rng_alone(method):
    f, _ = bumps(5)
    torch.manual_seed(123)
    state = torch.random.get_rng_state()
    first = optim.maximize(f, UNIT_2D, method=method, seed=7)
    assert torch.equal(torch.random.get_rng_state(), state)
    torch.manual_seed(999)
    second = optim.maximize(f, UNIT_2D, method=method, seed=7)
    assert torch.equal(first.x, second.x) and first.value == second.value


@pytest.mark.parametrize("method", ("tpe", "random"))
def test_seed_changes_stochastic_search(method):
    f, _ = bumps(5)
    a = optim.maximize(f, UNIT_2D, method=method, seed=0)
    b = optim.maximize(f, UNIT_2D, method=method, seed=1)
    assert not torch.equal(a.x, b.x)


def test_inputs_not_mutated_and_float32_bounds_accepted():
    bounds = torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=torch.float32)
    copy = bounds.clone()
    seen = []

    def f(x):
        seen.append(x.dtype)
        return -((x - 0.25) ** 2).sum(-1)

    x_best, _ = optim.maximize(f, bounds)
    assert torch.equal(bounds, copy)
    assert set(seen) == {torch.float64} and x_best.dtype == torch.float64


def test_registered_method_plugs_in(monkeypatch):
    def grid_search(objective, bounds, *, seed, n=11):
        xs = torch.linspace(0, 1, n, dtype=torch.float64)
        unit = torch.stack(torch.meshgrid(xs, xs, indexing="ij"), -1).reshape(-1, 2)
        objective.evaluate(torch.lerp(bounds[0], bounds[1], unit))

    monkeypatch.setattr(base, "_METHODS", dict(base._METHODS))
    optim.register_method("grid")(grid_search)
    assert "grid" in optim.available_methods()
    f = quadratic(torch.tensor([0.3, 0.7], dtype=torch.float64), torch.eye(2, dtype=torch.float64))
    result = optim.maximize(f, UNIT_2D, method="grid", n=11)
    torch.testing.assert_close(result.x, torch.tensor([0.3, 0.7], dtype=torch.float64))
    assert result.n_evaluations == 121


# ---------------------------------------------------------------- bad input


def test_box_corners_enumerates_all_vertices():
    box = torch.tensor([[0.0, -1.0, 2.0], [1.0, 1.0, 3.0]], dtype=torch.float64)
    corners = optim.box_corners(box)
    expected = {(a, b, c) for a in (0.0, 1.0) for b in (-1.0, 1.0) for c in (2.0, 3.0)}
    assert {tuple(row) for row in corners.tolist()} == expected


@pytest.mark.parametrize(
    "bounds, match",
    [
        ([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]], r"bounds\.T"),  # a (3, 2) table of pairs
        (((0.35, 1.5), (-0.3, 0.3)), r"bounds\.T"),  # sim.GOAL_SPACE layout, 2-D
        ([0.0, 1.0], r"shape \(2, q\)"),
        ([[0.0, 0.0], [1.0, 0.0]], "lower < upper"),
        ([[0.0, float("nan")], [1.0, 1.0]], "finite"),
        ([[0.0, 0.0], [1.0, float("inf")]], "finite"),
        (np.zeros((2, 0)), r"shape \(2, q\)"),
    ],
)
def test_bad_bounds(bounds, match):
    with pytest.raises(ValueError, match=match):
        optim.maximize(lambda x: -(x**2).sum(-1), bounds)


def test_unknown_method_lists_valid_ones():
    with pytest.raises(ValueError, match="gradient.*botorch.*tpe.*random"):
        optim.maximize(lambda x: x.sum(-1), UNIT_2D, method="lbfgs")


def test_unknown_option_and_bad_seed():
    with pytest.raises(TypeError, match="num_restarts"):
        optim.maximize(lambda x: x.sum(-1), UNIT_2D, method="gradient", n_restarts=4)
    with pytest.raises(ValueError, match="seed"):
        optim.maximize(lambda x: x.sum(-1), UNIT_2D, seed=-1)
    with pytest.raises(ValueError, match="num_restarts"):
        optim.maximize(lambda x: x.sum(-1), UNIT_2D, num_restarts=0)


@pytest.mark.parametrize(
    "f, error, match",
    [
        (lambda x: x.sum(-1, keepdim=True), ValueError, r"\(n,\)"),
        (lambda x: x.sum(-1).numpy(), TypeError, "torch.Tensor"),
        (lambda x: x.sum(-1) * float("nan"), ValueError, "NaN"),
        (lambda x: torch.full((x.shape[0],), -float("inf"), dtype=x.dtype), ValueError, "-inf"),
    ],
)
def test_bad_objective(f, error, match):
    with pytest.raises(error, match=match):
        optim.maximize(f, UNIT_2D, method="random")


@pytest.mark.parametrize("method", LOCAL)
def test_non_differentiable_objective_is_reported(method):
    f = lambda x: torch.as_tensor(-(x.detach().numpy() ** 2).sum(-1))  # noqa: E731
    with pytest.raises(TypeError, match="differentiable"):
        optim.maximize(f, UNIT_2D, method=method)
    x_best, _ = optim.maximize(f, UNIT_2D, method="random")  # fine for derivative-free search
    assert x_best.norm() < 0.1


# ---------------------------------------------------------------- newton: stencil, Hessian, steps


def test_newton_stencil_hessian_matches_closed_form_inside_and_at_bounds():
    from torchpromp.optim.newton import _stencil, _unpack

    # f(x) = sin(x0) x1² + exp(x0 x1): Hessian in closed form; unit cube -> box [-1, 2] x [0, 3]
    bounds = torch.tensor([[-1.0, 0.0], [2.0, 3.0]], dtype=torch.float64)
    f = lambda x: torch.sin(x[:, 0]) * x[:, 1] ** 2 + torch.exp(x[:, 0] * x[:, 1])  # noqa: E731
    tracked = base.TrackedObjective(f, bounds)
    u = torch.tensor([[0.3, 0.6], [0.0, 0.2], [1.0, 1.0]], dtype=torch.float64)  # inside, on faces
    h = 1e-5 * torch.eye(2, dtype=torch.float64)
    value, grad, hess = _unpack(_stencil(tracked, bounds, u, torch.cat([h, -h])), 2)
    x = torch.lerp(bounds[0], bounds[1], u)
    a, b = x[:, 0], x[:, 1]
    e = torch.exp(a * b)
    hx = torch.stack(
        [
            torch.stack(
                [-torch.sin(a) * b**2 + b**2 * e, 2 * b * torch.cos(a) + e + a * b * e], -1
            ),
            torch.stack([2 * b * torch.cos(a) + e + a * b * e, 2 * torch.sin(a) + a**2 * e], -1),
        ],
        -2,
    )
    width = bounds[1] - bounds[0]
    expected = hx * width[:, None] * width[None, :]  # chain rule to unit coordinates
    torch.testing.assert_close(value, f(x))
    torch.testing.assert_close(hess, expected, rtol=1e-4, atol=1e-6 * float(expected.abs().max()))
    assert torch.equal(hess, hess.mT)
    # one call of 3 points × (2q + 1): each point and its four neighbours, clipped on the faces
    assert tracked.n_evaluations == 3 * 5


def test_newton_evaluates_only_inside_the_box_and_converges_in_few_calls():
    seen, calls = [], []
    bounds = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]], dtype=torch.float64)
    f, _, center, top = interior_problem()

    def recording(x):
        seen.append(x.detach().clone())
        calls.append(x.shape[0])
        return f(x)

    result = optim.maximize(recording, bounds, method="newton", seed=0)
    points = torch.cat(seen)
    assert bool(((points >= bounds[0]) & (points <= bounds[1])).all())
    assert result.value == pytest.approx(top, abs=1e-12)
    # a quadratic: one Newton step from every start; raw samples, first stencil, a step or two
    assert len(calls) <= 5, calls


@pytest.mark.parametrize(
    "option, value, match",
    [
        ("fd_step", 0.0, "fd_step.*radius"),
        ("fd_step", 0.5, "fd_step.*radius"),
        ("radius", 0.0, "fd_step.*radius"),
        ("radius", 1.5, "fd_step.*radius"),
        ("max_iter", -1, "max_iter"),
        ("xtol", 0.0, "xtol"),
        ("ftol", -1.0, "ftol"),
    ],
)
def test_newton_bad_options_are_named(option, value, match):
    with pytest.raises(ValueError, match=match):
        optim.maximize(lambda x: -(x**2).sum(-1), UNIT_2D, method="newton", **{option: value})


def test_newton_finds_a_maximum_in_a_narrow_basin_that_sparse_starts_miss():
    """A tall peak of width 0.02 beside a broad hill (the shape of Alg 2's objectives with few
    demonstrations): the default screens enough raw points to start inside the peak's basin on
    every seed; 256 raw points with 16 restarts land there on only some (about 1.3 expected)."""
    scipy_optimize = pytest.importorskip("scipy.optimize")
    hill, peak, width = np.array([0.2, 0.2]), np.array([0.71, 0.63]), 0.02

    def f(x):
        broad = 0.3 * (1 - ((x - torch.as_tensor(hill)) ** 2).sum(-1))
        return broad + torch.exp(-((x - torch.as_tensor(peak)) ** 2).sum(-1) / (2 * width**2))

    def f_np(x):
        return -(
            0.3 * (1 - ((x - hill) ** 2).sum()) + np.exp(-((x - peak) ** 2).sum() / (2 * width**2))
        )

    reference = -scipy_optimize.minimize(
        f_np, peak, method="Nelder-Mead", options={"xatol": 1e-12, "fatol": 1e-14}
    ).fun
    found = [float(optim.maximize(f, UNIT_2D, seed=seed).value) for seed in range(10)]
    assert min(found) > reference - 1e-9
    sparse = [
        float(optim.maximize(f, UNIT_2D, seed=seed, raw_samples=256, num_restarts=16).value)
        for seed in range(10)
    ]
    assert min(sparse) < reference - 0.1  # the old default's starts miss the basin on some seed
