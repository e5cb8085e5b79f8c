"""The default model size follows the data: distinct movement styles are found, each component holds
at least 2 demos and the predictive moments stay finite (the paper's rule is kept by name)."""

import numpy as np
import pytest
import torch
from sklearn.metrics import adjusted_rand_score

import torchpromp as tp
from torchpromp.promp import PAPER_MODEL, bic_labels, bic_n_components

N_STEPS = 30
#: Distinct 2-D shapes of phase t in [0, 1]: arch, dip, sideways arch, wave.
SHAPES = [
    lambda t: np.stack([t, np.sin(np.pi * t)], -1),
    lambda t: np.stack([t, -np.sin(np.pi * t)], -1),
    lambda t: np.stack([np.sin(np.pi * t), t], -1),
    lambda t: np.stack([t, np.sin(2 * np.pi * t)], -1),
]


def styles(counts, seed=1, noise=0.02):
    """``counts[s]`` demos of style ``s``, each with its own amplitude, offset and wobble (2 %)."""
    rng = np.random.RandomState(seed)
    t = np.linspace(0, 1, N_STEPS)
    demos, labels = [], []
    for s, n in enumerate(counts):
        for _ in range(n):
            wobble = noise * rng.randn(2) * np.sin(np.pi * t)[:, None]
            demos.append((1 + noise * rng.randn()) * SHAPES[s](t) + noise * rng.randn(2) + wobble)
            labels.append(s)
    return torch.as_tensor(np.stack(demos)), np.array(labels)


@pytest.mark.parametrize(
    "counts",
    [(6,), (3, 3), (4, 3), (3, 3, 3), (4, 4, 4), (5, 5, 5, 5), (8, 8, 7, 7), (15, 15), (30,)],
)
def test_default_model_finds_the_movement_styles(counts):
    demos, labels = styles(counts)
    model = tp.BayesianProMP(tp.RBFBasis(n_basis=6, n_steps=N_STEPS), blocks={"xy": 2}).fit(demos)
    assert model.n_components_ == len(counts)
    found = model.bgmm_.predict(model.weights_).numpy()
    assert adjusted_rand_score(labels, found) == 1.0
    assert np.bincount(found).min() >= 2
    moments = model.trajectory_moments(torch.linspace(0, 1, 5, dtype=torch.float64))
    assert torch.isfinite(moments.std).all() and (model.predictive_.df > 2).all()


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8])
def test_default_fit_of_few_demos_has_finite_moments_where_the_papers_rule_does_not(n):
    demos, _ = styles((n,), seed=n)
    basis = tp.RBFBasis(n_basis=6, n_steps=N_STEPS)
    phase = torch.linspace(0, 1, 5, dtype=torch.float64)
    model = tp.BayesianProMP(basis, blocks={"xy": 2}).fit(demos)
    assert torch.isfinite(model.trajectory_moments(phase).std).all()
    paper = tp.BayesianProMP(basis, blocks={"xy": 2}, **PAPER_MODEL).fit(demos)
    assert paper.n_components_ == min(n - 1, 5)
    if n >= 6:  # 5 components on 6-8 demos: some hold one demo, df = 2, infinite variance
        assert not torch.isfinite(paper.trajectory_moments(phase).std).all()


def test_bic_rule_finds_three_styles_in_seven_demos():
    """Beyond the earlier limit N // 3 = 2: components of 2 demos are allowed."""
    demos, labels = styles((3, 2, 2))
    W = tp.RBFBasis(n_basis=6, n_steps=N_STEPS).fit(demos)
    K, found = bic_labels(W)
    assert K == 3 == bic_n_components(W) and adjusted_rand_score(labels, found) == 1.0
    assert bic_n_components(W, max_components=2) <= 2
    assert bic_n_components(W[:3]) == 1  # fewer than 4 demos


def test_bic_rule_ignores_the_units():
    demos, _ = styles((4, 4, 4), seed=2)
    W = tp.RBFBasis(n_basis=6, n_steps=N_STEPS).fit(demos)
    K, found = bic_labels(W)
    for c in (1e-3, 1e3):
        Kc, found_c = bic_labels(c * W)
        assert Kc == K and np.array_equal(found_c, found)
