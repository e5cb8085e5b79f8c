"""Model files written by an earlier version still load and give the same model.

The fixtures in ``tests/data`` were written by ``tests/data/make_legacy_models.py`` with the code of
commit 74cbef8, before the BGMM was split into modules; a fresh fit of the stored weights with
the stored settings (deterministic from the seed) is the reference.
"""

from pathlib import Path

import pytest
import torch

import torchpromp as tp

from torchpromp import BayesianProMP

DATA = Path(__file__).resolve().parent / "data"


@pytest.mark.parametrize("name", ["legacy_low_rank", "legacy_dense"])
def test_legacy_file_loads_as_the_model_it_was_fitted_as(name):
    loaded = BayesianProMP.load(DATA / f"{name}.safetensors")
    refit = BayesianProMP(
        loaded.basis,
        blocks=loaded.blocks,
        n_components=loaded.n_components,
        # the BGMM's own settings: the defaults of covariance_prior and reg_covar have changed since
        covariance_prior=loaded.bgmm_.covariance_prior,
        mean_precision_prior=loaded.mean_precision_prior,
        random_state=loaded.random_state,
        **{**loaded.bgmm_options, "reg_covar": loaded.bgmm_.reg_covar},
    ).fit_weights(loaded.weights_)
    queries = loaded.weights_ + 0.05
    torch.testing.assert_close(
        loaded.predictive_.log_prob(queries),
        refit.predictive_.log_prob(queries),
        rtol=1e-10,
        atol=0,
    )
    for attr in ("means_", "covariances_", "weights_", "degrees_of_freedom_", "mean_precision_"):
        torch.testing.assert_close(
            getattr(loaded.bgmm_, attr), getattr(refit.bgmm_, attr), rtol=1e-10, atol=1e-13
        )
    assert loaded.bgmm_.lower_bound_ == pytest.approx(refit.bgmm_.lower_bound_, rel=1e-12)
    goals = loaded.weights_.new_tensor([[0.2, 0.5], [0.4, 0.9]])
    torch.testing.assert_close(
        loaded.map_trajectory(goals, tp.Goal("object", (0, 1)), "robot"),
        refit.map_trajectory(goals, tp.Goal("object", (0, 1)), "robot"),
        rtol=1e-8,
        atol=1e-10,
    )
