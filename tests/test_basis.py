import math

import numpy as np
import pytest
import torch

import torchpromp as tp


def smooth_signal(T, D=2):
    t = torch.linspace(0, 1, T, dtype=torch.float64)
    return torch.stack([torch.sin(2 * math.pi * t * (j + 1)) * (1 + t) for j in range(D)], -1)


def test_matrix_is_normalised_and_full_rank():
    basis = tp.RBFBasis(30, 639)
    assert basis.matrix.shape == (639, 30)
    torch.testing.assert_close(basis.matrix.sum(-1), torch.ones(639, dtype=torch.float64))
    assert basis.rank() == 30
    assert torch.linalg.cond(basis.matrix) < 1e3


def test_paper_centres_are_degenerate():
    # DESIGN §3.1: the literal paper centres give a rank-deficient normalised basis
    basis = tp.RBFBasis(30, 639, centers="paper")
    assert basis.rank() < 20
    traj = smooth_signal(639, 1)
    err = (basis.trajectory(basis.fit(traj)) - traj).abs().max()
    assert err > 0.1


def test_margin_centres_reconstruct_smooth_signal():
    basis = tp.RBFBasis(30, 639)
    traj = smooth_signal(639, 3)
    rec = basis.trajectory(basis.fit(traj))
    assert (rec - traj).abs().max() < 1e-3


def test_fit_matches_numpy_lstsq_and_is_dimension_major():
    basis = tp.RBFBasis(8, 50, ridge=0.0)
    gen = torch.Generator().manual_seed(0)
    traj = torch.randn(4, 50, 3, generator=gen, dtype=torch.float64)
    w = basis.fit(traj)
    assert w.shape == (4, 24)
    Phi = basis.matrix.numpy()
    for n in range(4):
        for d in range(3):
            ref = np.linalg.lstsq(Phi, traj[n, :, d].numpy(), rcond=None)[0]
            np.testing.assert_allclose(w[n, d * 8 : (d + 1) * 8].numpy(), ref, atol=1e-8)
    # the Kronecker form I_D ⊗ Phi1d maps the weights to the stacked dimensions
    big = torch.kron(torch.eye(3, dtype=torch.float64), basis.matrix)
    torch.testing.assert_close((big @ w[0]).reshape(3, 50).T, basis.trajectory(w[0]))


def test_fit_does_not_mutate_and_is_differentiable():
    basis = tp.RBFBasis(6, 20)
    traj = torch.randn(20, 2, dtype=torch.float64, requires_grad=True)
    before = traj.detach().clone()
    torch.autograd.gradcheck(lambda x: basis.fit(x), (traj,))
    assert torch.equal(traj.detach(), before)


def test_via_point_map_matches_trajectory():
    basis = tp.RBFBasis(10, 100)
    w = torch.randn(5, 4 * 10, dtype=torch.float64)
    times, dims = [0, 37, -1], [3, 1]
    A = basis.via_point_map(times, dims, n_dims=4)
    assert A.shape == (6, 40)
    traj = basis.trajectory(w)
    expected = traj[:, [0, 37, 99]][:, :, [3, 1]].reshape(5, -1)
    torch.testing.assert_close(w @ A.T, expected)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_basis=0), "n_basis"),
        (dict(n_steps=1), "n_steps"),
        (dict(ridge=-1.0), "ridge"),
        (dict(centers="middle"), "centers"),
        (dict(width=0.0), "width"),
        (dict(width=float("inf")), "width"),
        (dict(width=float("nan")), "width"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        tp.RBFBasis(**kwargs)


def test_bad_inputs_name_the_argument():
    basis = tp.RBFBasis(5, 20)
    with pytest.raises(ValueError, match="trajectories"):
        basis.fit(torch.zeros(19, 2))
    bad = torch.zeros(20, 2)
    bad[3, 1] = float("nan")
    with pytest.raises(ValueError, match="trajectories"):
        basis.fit(bad)
    with pytest.raises(ValueError, match="times"):
        basis.via_point_map([20], [0], 2)
    with pytest.raises(ValueError, match="dims"):
        basis.via_point_map([0], [0, 0], 2)
    with pytest.raises(ValueError, match="weights"):
        basis.trajectory(torch.zeros(7))
    with pytest.raises(ValueError, match="weights contains"):
        basis.trajectory(torch.full((10,), float("inf")))
