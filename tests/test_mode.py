"""StudentTMixture.mode (the one mode of the package) against scipy's optimiser, and its batching."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
import torch

from torchpromp.distributions import StudentTMixture


def _mixture(seed: int, K: int = 3, d: int = 3, spread: float = 1.0, batch=()):
    g = torch.Generator().manual_seed(seed)
    loc = spread * torch.randn(*batch, K, d, generator=g, dtype=torch.float64)
    tril = 0.3 * torch.randn(*batch, K, d, d, generator=g, dtype=torch.float64).tril(-1)
    tril = tril + torch.diag_embed(0.6 + torch.rand(*batch, K, d, generator=g, dtype=torch.float64))
    weights = torch.softmax(torch.randn(*batch, K, generator=g, dtype=torch.float64), -1)
    df = 3.0 + 6.0 * torch.rand(*batch, K, generator=g, dtype=torch.float64)
    return StudentTMixture(weights, df, loc, tril)


@pytest.mark.parametrize("seed", range(5))
def test_mode_is_the_local_maximum_scipy_finds_from_the_same_start(seed):
    mix = _mixture(seed)
    start = mix.loc[mix.log_prob(mix.loc).argmax()].numpy()

    def f(x):
        xt = torch.tensor(x, requires_grad=True)
        value = -mix.log_prob(xt)
        value.backward()
        return float(value.detach()), xt.grad.numpy()

    ref = scipy.optimize.minimize(f, start, jac=True, method="BFGS", options={"gtol": 1e-11})
    mode = mix.find_mode(n_iter=500, tol=1e-14)
    np.testing.assert_allclose(mode.numpy(), ref.x, atol=1e-6)
    assert float(mix.log_prob(mode)) >= -ref.fun - 1e-10
    assert float(mix.log_prob(mode)) >= float(mix.log_prob(torch.as_tensor(start))) - 1e-12


def test_one_component_mode_is_its_location_and_far_apart_components_keep_their_mean():
    one = _mixture(0, K=1)
    torch.testing.assert_close(one.mode, one.loc[0], rtol=0, atol=1e-12)
    far = _mixture(1, K=3, spread=200.0)
    best = far.loc[far.log_prob(far.loc).argmax()]
    torch.testing.assert_close(far.mode, best, rtol=0, atol=1e-9)


def test_mode_is_batched():
    mix = _mixture(2, batch=(4,))
    modes = mix.find_mode(n_iter=200, tol=1e-14)
    assert modes.shape == (4, 3)
    for b in range(4):
        single = StudentTMixture(mix.weights[b], mix.df[b], mix.loc[b], mix.scale_tril[b])
        torch.testing.assert_close(
            modes[b], single.find_mode(n_iter=200, tol=1e-14), rtol=0, atol=1e-9
        )
