"""Writes the saved-model fixtures ``legacy_*.safetensors`` (run once, by the code of 74cbef8).

They pin the file format of :meth:`BayesianProMP.save` as written before the BGMM was split into
``torchpromp/bgmm/``: the tests load them with the current code and compare with a fresh fit of
the same weights. Small on purpose (a few kB).
"""

from pathlib import Path

import torch

import torchpromp as tp

HERE = Path(__file__).resolve().parent


def demos(n: int = 6, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    t = torch.linspace(0, 1, 20, dtype=torch.float64)
    a = torch.rand(n, 4, generator=g, dtype=torch.float64)
    return torch.stack(
        [a[:, 0:1] * t, a[:, 1:2] * t**2, torch.sin(3 * a[:, 2:3] * t), a[:, 3:4] + t], -1
    )  # (n, 20, 4)


def main() -> None:
    basis = tp.RBFBasis(n_basis=4, n_steps=20)
    blocks = {"robot": 2, "object": 2}
    # 16 weights, 6 demos, c·I prior: the low-rank representation of W⁻¹
    tp.BayesianProMP(basis, blocks=blocks, n_components=2).fit(demos()).save(
        HERE / "legacy_low_rank.safetensors"
    )
    # the empirical covariance prior: the dense representation, Dirichlet distribution weights
    tp.BayesianProMP(
        basis,
        blocks=blocks,
        n_components=2,
        covariance_prior=None,
        mean_precision_prior=1.0,
        weight_concentration_prior_type="dirichlet_distribution",
    ).fit(demos(n=20, seed=1)).save(HERE / "legacy_dense.safetensors")


if __name__ == "__main__":
    main()
