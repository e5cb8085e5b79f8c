"""Benchmark 5: torchpromp against the peer libraries a user would pick instead (issue 15).

Side by side in one run, one thread, best of ``--repeat``:

- **conditional mean** of a K = 5 Gaussian mixture given 2 input dims:
  ``mix.condition(idx, X).mean`` vs gmr's ``GMM.predict(idx, X)``, d ∈ {60, 300}, M queries;
- **conditional density** at one output point per query: ``mix.condition(idx, X).log_prob(Y)``
  vs gmr's ``GMM.condition(idx, x).to_probability_density(y)`` in a loop over queries;
- **via-point conditioning** of a ProMP weight distribution on a position at one time:
  torchpromp's ``condition_affine`` (the Kalman form, no joint over weights and via point) vs movement_primitives'
  ``ProMP.condition_position``, with 1 and 5 components (5 ProMPs in a loop for the peer), for one
  via-point value and for a batch of them (the peer loops);
- **BGMM fitting**: ``BayesianGMM`` vs scikit-learn's ``BayesianGaussianMixture`` on the same
  data and k-means initialisation, at a few (N, d, K).

Every row gives torchpromp's time over the peer's (≤ 1: torchpromp is as fast or faster) and the
largest difference between the two results. Peers are optional: ``pip install 'torchpromp[bench]'``.

Run: ``python benchmarks/peers.py [--repeat 3] [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from _common import best_time, markdown_table, write_result
from torchpromp.distributions import GaussianMixture

F64 = torch.float64
K = 5
IDX = [0, 1]


def random_gmm(d: int, n_components: int = K, seed: int = 0):
    """``(weights (K,), means (K, d), covariances (K, d, d))``: smooth 'trajectory-like' covariances
    (low-rank smooth factors plus a ridge)."""
    g = np.random.default_rng(seed)
    t = np.linspace(0, 1, d)
    basis = np.exp(-0.5 * ((t[:, None] - np.linspace(0, 1, 20)) / 0.07) ** 2)
    covs = []
    for _ in range(n_components):
        a = basis @ g.normal(size=(20, 20)) * 0.3
        covs.append(a @ a.T + 0.01 * np.eye(d))
    w = g.uniform(0.5, 1.5, n_components)
    return w / w.sum(), g.normal(size=(n_components, d)), np.stack(covs)


def scipy_conditional_log_density(w, m, c, x, y) -> np.ndarray:
    """``log p(y | x)`` of the Gaussian mixture ``(w, m, c)`` given dims ``IDX`` = x, per query, in
    numpy / scipy (explicit inverses, Gaussian densities from ``scipy.stats``)."""
    from scipy.stats import multivariate_normal

    out = [i for i in range(m.shape[1]) if i not in IDX]
    result = []
    for xq, yq in zip(x, y):
        log_w, log_p = [], []
        for wk, mk, ck in zip(w, m, c):
            gain = ck[np.ix_(out, IDX)] @ np.linalg.inv(ck[np.ix_(IDX, IDX)])
            mean = mk[out] + gain @ (xq - mk[IDX])
            cov = ck[np.ix_(out, out)] - gain @ ck[np.ix_(IDX, out)]
            log_w.append(np.log(wk) + multivariate_normal(mk[IDX], ck[np.ix_(IDX, IDX)]).logpdf(xq))
            log_p.append(multivariate_normal(mean, cov).logpdf(yq))
        log_w = np.array(log_w) - np.logaddexp.reduce(log_w)
        result.append(np.logaddexp.reduce(log_w + np.array(log_p)))
    return np.array(result)


def conditioning_rows(sizes, queries, repeat: int):
    from gmr import GMM

    rows, ratios = [], []
    for d in sizes:
        w, m, c = random_gmm(d)
        peer = GMM(K, priors=w, means=m, covariances=c)
        mix = GaussianMixture(torch.tensor(w), torch.tensor(m), torch.tensor(c))
        mix.scale  # the model's covariances, as gmr is given them (not timed: once per model)
        g = np.random.default_rng(1)
        for n in queries:
            x = g.normal(size=(n, len(IDX))) * np.sqrt(c[:, IDX, IDX].mean(0))
            xt = torch.tensor(x)
            ours = best_time(lambda: mix.condition(IDX, xt).mean, repeat, number="auto")
            theirs = best_time(lambda: peer.predict(IDX, x), repeat, number="auto")
            diff = float(np.abs(mix.condition(IDX, xt).mean.numpy() - peer.predict(IDX, x)).max())
            rows.append(["conditional mean", d, n, ours * 1e3, theirs * 1e3, ours / theirs, diff])
            ratios.append(("mean", d, n, ours / theirs))
        for n in [q for q in queries if q <= 100]:
            x = g.normal(size=(n, len(IDX))) * np.sqrt(c[:, IDX, IDX].mean(0))
            # near the conditional mean, so that gmr's density (not its log) does not underflow
            y = peer.predict(IDX, x) + 0.05 * g.normal(size=(n, d - len(IDX)))
            xt, yt = torch.tensor(x), torch.tensor(y)

            def peer_density():
                return np.array([peer.condition(IDX, x[i]).to_probability_density(y[i:i + 1])[0]
                                 for i in range(n)])

            ours = best_time(lambda: mix.condition(IDX, xt).log_prob(yt), repeat, number="auto")
            theirs = best_time(peer_density, 1 if n > 10 else repeat, number="auto")
            # agreement with scipy's closed form (gmr's log density sits a constant apart from both)
            first = min(n, 5)
            ref = scipy_conditional_log_density(w, m, c, x[:first], y[:first])
            diff = float(np.abs(mix.condition(IDX, xt[:first]).log_prob(yt[:first]).numpy() - ref).max())
            rows.append(["conditional log density", d, n, ours * 1e3, theirs * 1e3, ours / theirs,
                         diff])
            ratios.append(("density", d, n, ours / theirs))
    return rows, ratios


def via_point_rows(configs, batches, repeat: int):
    from movement_primitives.promp import ProMP

    rows, ratios = [], []
    noise = 1e-6
    for n_dims, n_weights in configs:
        d = n_dims * n_weights
        for n_comp in (1, 5):
            w, m, c = random_gmm(d, n_comp, seed=2)
            peers = []
            for k in range(n_comp):
                p = ProMP(n_dims, n_weights)
                p.from_weight_distribution(m[k], c[k])
                peers.append(p)
            t = 0.6
            psi = peers[0]._rbfs_1d_point(t, 1.0)                       # (n_weights,)
            # movement_primitives' weight layout is dimension-major: row j of the map reads
            # weights j*n_weights ... (j+1)*n_weights - 1
            a = torch.zeros(n_dims, d, dtype=F64)
            for j in range(n_dims):
                a[j, j * n_weights:(j + 1) * n_weights] = torch.tensor(psi)
            mix = GaussianMixture(torch.tensor(w), torch.tensor(m), torch.tensor(c))
            mix.scale
            g = np.random.default_rng(3)
            for b in batches:
                y = g.normal(size=(b, n_dims)) * 0.3
                yt = torch.tensor(y)

                def ours_fn():
                    return mix.condition_affine(a, yt, noise=noise).mean

                def peer_fn():
                    return [[p.condition_position(y[i], noise * np.eye(n_dims), t=t)
                             for p in peers] for i in range(b)]

                ours = best_time(ours_fn, repeat, number="auto")
                theirs = best_time(peer_fn, repeat if b <= 10 else 1, number="auto")
                # agreement: component 0's conditional weight mean for the first via-point value
                cond = mix.condition_affine(a, yt[:1], noise=noise)
                diff = float(np.abs(cond.loc[0, 0].numpy() - peer_fn()[0][0].weight_mean).max())
                rows.append([f"via point, K = {n_comp}", d, b, ours * 1e3, theirs * 1e3,
                             ours / theirs, diff])
                ratios.append((f"via K={n_comp}", d, b, ours / theirs))
                if n_comp == 1 and b == 1:
                    # the bare Kalman update, 12 ops, no checks, no mixture object: not a target
                    # row, it shows how much of the time is the mixture layer's
                    bare = bare_kalman(mix.loc[0], mix.scale[0], a, yt[0], noise)
                    floor = best_time(lambda: bare_kalman(mix.loc[0], mix.scale[0], a, yt[0], noise), repeat,
                                      number="auto")
                    rows.append(["via point, K = 1, bare torch (floor)", d, b, floor * 1e3, theirs * 1e3,
                                 floor / theirs, float(np.abs(bare.numpy() - peer_fn()[0][0].weight_mean).max())])
    return rows, ratios


def bare_kalman(loc: torch.Tensor, cov: torch.Tensor, a: torch.Tensor, y: torch.Tensor,
                noise: float) -> torch.Tensor:
    """``m + S Aᵀ (A S Aᵀ + noise I)⁻¹ (y − A m)`` for one Gaussian, in 12 torch operations."""
    a_s = a @ cov
    tril = torch.linalg.cholesky(a_s @ a.mT + noise * torch.eye(a.shape[0], dtype=a.dtype))
    gain_t = torch.linalg.solve_triangular(tril, a_s, upper=False)
    white = torch.linalg.solve_triangular(tril, (y - a @ loc)[:, None], upper=False)
    return loc + (white.mT @ gain_t)[0]


def bgmm_rows(configs, repeat: int):
    """Same data, priors and k-means initialisation (``random_state = 0``) in both."""
    from sklearn.mixture import BayesianGaussianMixture

    from torchpromp.bgmm import BayesianGMM

    rows, ratios = [], []
    for n, d, k in configs:
        g = np.random.default_rng(4)
        X = (g.normal(size=(k, d)) * 3)[np.arange(n) % k] + g.normal(size=(n, d))
        Xt = torch.tensor(X)

        def sk_fit():
            return BayesianGaussianMixture(n_components=k, covariance_prior=0.01 * np.eye(d),
                                           mean_precision_prior=1e-4, random_state=0).fit(X)

        def ours_fit():
            return BayesianGMM(n_components=k, covariance_prior=0.01, mean_precision_prior=1e-4,
                               reg_covar=1e-6, random_state=0).fit(Xt)

        # fits of a few ms are noisy on a shared machine: take the best of more runs, alternating
        # the two so that both see the same load
        rounds = repeat if best_time(sk_fit, 1) > 0.1 else 5 * repeat
        ours = theirs = float("inf")
        for _ in range(rounds):
            ours, theirs = min(ours, best_time(ours_fit, 1)), min(theirs, best_time(sk_fit, 1))
        ref = float(sk_fit().lower_bound_)
        diff = abs(float(ours_fit().lower_bound_) - ref) / abs(ref)
        rows.append(["BGMM fit (relative lower-bound gap)", f"N={n}, d={d}, K={k}", "",
                     ours * 1e3, theirs * 1e3, ours / theirs, diff])
        ratios.append(("bgmm", d, n, ours / theirs))
    return rows, ratios


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="fewer sizes (smoke run)")
    args = parser.parse_args()
    start, load_start = time.perf_counter(), os.getloadavg()[0]
    torch.set_num_threads(1)
    sizes = [60] if args.quick else [60, 300]
    queries = [10, 1000] if args.quick else [10, 100, 1000, 10_000]
    via = [(2, 10)] if args.quick else [(2, 10), (7, 10), (7, 30)]
    batches = [1, 10] if args.quick else [1, 10, 100]
    bgmm = [(300, 10, 3)] if args.quick else [(30, 10, 2), (300, 10, 3), (3000, 10, 20), (3000, 30, 5),
                                               (300, 100, 20), (100, 300, 5), (30, 600, 5)]
    with threadpool_limits(1):
        rows, ratios = conditioning_rows(sizes, queries, args.repeat)
        more, more_ratios = via_point_rows(via, batches, args.repeat)
        rows, ratios = rows + more, ratios + more_ratios
        more, more_ratios = bgmm_rows(bgmm, args.repeat)
        rows, ratios = rows + more, ratios + more_ratios
    header = ["task", "d (or size)", "queries / via points", "torchpromp (ms)", "peer (ms)",
              "torchpromp / peer", "max |difference|"]
    # targets: ≤ 1 everywhere, except one via-point set (≤ 2, within 2× of movement_primitives)
    worst, met = {}, {}
    for task, _, n, r in ratios:
        limit = 2.0 if task.startswith("via") and n == 1 else 1.0
        worst[task] = max(worst.get(task, 0.0), r)
        met[task] = met.get(task, True) and r <= limit
    floors = {row[1]: row[5] for row in rows if row[0].startswith("via point, K = 1, bare")}
    smallest = min(floors) if floors else None
    summary = ", ".join(f"{task} {r:.3g} ({'met' if met[task] else 'NOT met'})" for task, r in worst.items())
    body = (
        "Peers: gmr (conditional mean / density), movement_primitives (via point), scikit-learn "
        "(BGMM). One thread; times per call are the best of "
        f"{args.repeat} runs (loops of the peer over many queries: 1 run), each run of as many calls as "
        "fill about 20 ms after a warm-up call (as `timeit` does). 1-minute load average "
        f"{load_start:.1f} at the start and {os.getloadavg()[0]:.1f} at the end on "
        f"{os.cpu_count()} cores — the machine was shared with other jobs, so absolute times are "
        "noisy; each ratio is measured in the same run. K = 5 components unless stated, 2 input "
        "dims for conditioning; via point at t = 0.6 with noise 1e-6 I (torchpromp: "
        "`condition_affine`, the Kalman form). The last column compares the two results, except "
        "for the conditional log density: there it is torchpromp against scipy's closed form on the "
        "first 5 queries, because gmr's log density differs from both by a constant (63.1 at d = 60, "
        "604 at d = 300 in earlier runs).\n\n"
        + markdown_table(header, rows)
        + f"\n\nLargest torchpromp / peer ratio per task, with its target (≤ 1 at every size; one "
        f"via-point set: ≤ 2): {summary}. The rows \"bare torch (floor)\" (not targets) time the "
        "Kalman update alone in 12 torch operations, without checks, weights or a mixture "
        "object: the gap between them and `condition_affine` at one small via point is what the "
        "mixture layer adds (the checks of the result, the conditional mixture and its mean: 30 "
        "torch calls of a few µs each for one component against 17 for the bare update with its "
        "indexing, counted with a TorchFunctionMode"
        + (f"; the bare update alone is {floors[smallest]:.2f}× the peer's time at d = {smallest}, "
           "where numpy's calls cost about 1 µs" if floors else "")
        + "). "
        f"Benchmark wall time {time.perf_counter() - start:.0f} s."
    )
    write_result("peers", "Against the peers: gmr, movement_primitives, scikit-learn (benchmark 5)",
                 body)


if __name__ == "__main__":
    main()
