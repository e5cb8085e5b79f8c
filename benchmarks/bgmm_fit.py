"""BGMM fitting: torchpromp.BayesianGMM vs scikit-learn's BayesianGaussianMixture (issue 3 / issue 6 §2).

The paper's setting: N = 30 demonstrations of d = 300 ProMP weights, K = 5 components, covariance
prior 0.1²·I, mean precision prior 1e-4, Dirichlet process, k-means init. Both libraries get the
same data and the same initial responsibilities (sklearn's ``KMeans(5, n_init=1, random_state=0)``
on each data set — the lower bounds are checked to agree) and run single-threaded
(``torch.set_num_threads(1)``, ``threadpoolctl.threadpool_limits(1)``).

Targets: one fit no slower than sklearn; 20 fits batched at least 5× faster than 20 sklearn fits.
"""

from __future__ import annotations

import os

import numpy as np
import torch
from sklearn.mixture import BayesianGaussianMixture
from threadpoolctl import threadpool_limits

from _common import best_time, markdown_table, write_result
from torchpromp.bgmm import BayesianGMM

N, D, K, B = 30, 300, 5, 20
PRIORS = dict(n_components=K, mean_precision_prior=1e-4, reg_covar=1e-6, random_state=0)


def data_set(seed: int) -> np.ndarray:
    """30 points around 5 modes with correlated within-mode spread, like ProMP weights of demos."""
    rng = np.random.RandomState(seed)
    modes = rng.randn(K, D) * 2.0
    mixing = rng.randn(8, D) * 0.3
    labels = np.arange(N) % K
    return modes[labels] + rng.randn(N, 8) @ mixing + 0.05 * rng.randn(N, D)


def main() -> None:
    torch.set_num_threads(1)
    data = np.stack([data_set(s) for s in range(B)])
    data_t = torch.as_tensor(data)

    def sk_fit(X):
        return BayesianGaussianMixture(covariance_prior=0.01 * np.eye(D), **PRIORS).fit(X)

    def ours_fit(X, prior=0.01):
        return BayesianGMM(covariance_prior=prior, **PRIORS).fit(X)

    with threadpool_limits(1):
        sk_models = [sk_fit(x) for x in data]
        ours_batched = ours_fit(data_t)
        lb_gap = max(
            abs(float(ours_batched.lower_bound_[b]) - m.lower_bound_) / abs(m.lower_bound_)
            for b, m in enumerate(sk_models)
        )
        held_out = torch.as_tensor(data_set(99))
        pred_gap = max(
            float(
                (
                    (
                        BayesianGMM.from_sklearn(m).predictive().log_prob(held_out)
                        - ours_batched.predictive().log_prob(held_out[:, None])[:, b]
                    ).abs()
                    / BayesianGMM.from_sklearn(m).predictive().log_prob(held_out).abs()
                ).max()
            )
            for b, m in enumerate(sk_models[:3])
        )

        t_sk1 = best_time(lambda: sk_fit(data[0]))
        t_ours1 = best_time(lambda: ours_fit(data_t[0]))
        t_ours1_pred = best_time(lambda: ours_fit(data_t[0]).predictive())
        t_dense1 = best_time(lambda: ours_fit(data_t[0], prior=0.01 * np.eye(D)))
        t_sk20 = best_time(lambda: [sk_fit(x) for x in data], repeat=2)
        t_ours20 = best_time(lambda: ours_fit(data_t), repeat=2)
        t_ours20_pred = best_time(lambda: ours_fit(data_t).predictive(), repeat=2)
        t_loop20 = best_time(lambda: [ours_fit(x) for x in data_t], repeat=2)

    rows = [
        ["1 fit", "sklearn BayesianGaussianMixture", t_sk1, 1.0],
        ["1 fit", "BayesianGMM (c·I prior, low-rank path)", t_ours1, t_sk1 / t_ours1],
        ["1 fit", "BayesianGMM + predictive()", t_ours1_pred, t_sk1 / t_ours1_pred],
        ["1 fit", "BayesianGMM (dense (d, d) prior)", t_dense1, t_sk1 / t_dense1],
        [f"{B} fits", f"sklearn, {B} fits in a loop", t_sk20, 1.0],
        [f"{B} fits", "BayesianGMM batched (B = 20)", t_ours20, t_sk20 / t_ours20],
        [f"{B} fits", "BayesianGMM batched + predictive()", t_ours20_pred, t_sk20 / t_ours20_pred],
        [f"{B} fits", f"BayesianGMM, {B} fits in a loop", t_loop20, t_sk20 / t_loop20],
    ]
    n_iter = sorted({int(i) for i in ours_batched.n_iter_})
    load = os.getloadavg()[
        0
    ]  # the machine may be shared: ratios are only comparable at similar load
    body = (
        markdown_table(["task", "implementation", "seconds", "speed-up vs sklearn"], rows)
        + f"\n\nN = {N}, d = {D}, K = {K}, Dirichlet process, covariance prior 0.01·I, mean precision prior 1e-4, "
        f"k-means init (random_state = 0) for both; both single-threaded. VB-EM iterations: {n_iter} "
        f"(docs/design_choices.md: the initialisation decides the fit). Agreement with sklearn on the same inits: "
        f"lower bound relative gap {lb_gap:.1e}, predictive log density of held-out points relative gap "
        f"{pred_gap:.1e}. Times include the k-means init (≈2 ms per data set, sklearn's KMeans in both). "
        "`predictive()` forms the dense (d, d) scale factors, which the low-rank fit defers; "
        "sklearn forms its precision factors inside every iteration.\n"
        "Targets: 1 fit no slower than sklearn; 20 batched fits ≥ 5× faster than 20 sklearn fits.\n"
        f"Load average (1 min) at the end of the run: {load:.1f} on {os.cpu_count()} cores."
    )
    write_result("bgmm_fit", "BGMM fitting vs scikit-learn (N = 30, d = 300, K = 5)", body)


if __name__ == "__main__":
    main()
