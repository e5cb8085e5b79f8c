"""Benchmark 5: torchpromp against the peer libraries a user would pick instead (issues 15, 29).

Side by side in one run, one thread, best of ``--repeat``:

- **conditional mean** of a K = 5 Gaussian mixture given 2 input dims:
  ``mix.condition(idx, X).mean`` vs gmr's ``GMM.predict(idx, X)``, d ∈ {60, 300}, M queries;
- **conditional density** at one output point per query: ``mix.condition(idx, X).log_prob(Y)``
  vs gmr's ``GMM.condition(idx, x).to_probability_density(y)`` in a loop over queries;
- **the via point as users call it**: ``model.condition_on_via_points([ViaPoint])`` then
  ``.mean_trajectory`` at 100 phases vs movement_primitives' ``condition_position`` then
  ``mean_trajectory``, on the same Gaussian weight distribution and basis, fitted to the bundled
  2-D LASA demos at 20–210 weights, one-shot (the first call on a freshly fitted model, its set-up
  included) and repeated;
- **import + first fit** of 2-D demos with 20 basis functions, each in a fresh interpreter (median
  of ``--repeat`` processes), with the floors ``import torch`` and ``import torch, sklearn.cluster``
  (what a first fit cannot do without: the BGMM's k-means initialisation is scikit-learn's);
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
                return np.array(
                    [
                        peer.condition(IDX, x[i]).to_probability_density(y[i : i + 1])[0]
                        for i in range(n)
                    ]
                )

            ours = best_time(lambda: mix.condition(IDX, xt).log_prob(yt), repeat, number="auto")
            theirs = best_time(peer_density, 1 if n > 10 else repeat, number="auto")
            # agreement with scipy's closed form (gmr's log density sits a constant apart from both)
            first = min(n, 5)
            ref = scipy_conditional_log_density(w, m, c, x[:first], y[:first])
            diff = float(
                np.abs(mix.condition(IDX, xt[:first]).log_prob(yt[:first]).numpy() - ref).max()
            )
            rows.append(
                ["conditional log density", d, n, ours * 1e3, theirs * 1e3, ours / theirs, diff]
            )
            ratios.append(("density", d, n, ours / theirs))
    return rows, ratios


def via_point_rows(weights_per_dim, repeat: int):
    """The via point as users call it: ``condition_on_via_points([ViaPoint])`` then
    ``mean_trajectory`` at 100 phases, against movement_primitives' ``condition_position`` then
    ``mean_trajectory``, on the same Gaussian weight distribution and the same basis, fitted to
    the bundled LASA ``CShape`` demos (7 recorded 2-D pen motions, ``tp.datasets.load_lasa``) with
    ``M`` basis functions per dimension (``2 M`` weights).

    *one-shot*: the first call on a freshly fitted model (its set-up included: the model's lazily
    formed scale matrix, the via point's basis rows and its prepared observation); *repeated*:
    the same call again, at a new value each time (the observation is prepared once per
    via-point place and kept with the model)."""
    from movement_primitives.promp import ProMP

    import torchpromp as tp

    demos = tp.datasets.load_lasa("CShape")
    n_dims, T = 2, demos.trajectories[0].shape[0]
    rows, ratios = [], []
    phases = torch.linspace(0, 1, 100, dtype=F64)
    tt = np.linspace(0, 1, 100)
    for n_weights in weights_per_dim:
        # movement_primitives' basis (centres linspace(0, 1, M), its width) in torchpromp's terms
        h = -1.0 / (8.0 * n_weights**2 * np.log(0.7))
        centers = torch.linspace(0, 1, n_weights, dtype=F64) * (T - 1)

        def fitted():
            basis = tp.RBFBasis(n_weights, T, centers=centers, width=h * (T - 1) ** 2)
            return tp.BayesianProMP(basis, blocks={"pen": n_dims}, n_components=1).fit(
                demos.trajectories, demos.times
            )

        model = fitted()
        mix = model.predictive_
        # the same Gaussian for the peer: the mean and scale of the one t component (the
        # conditional mean does not depend on the scale's overall factor)
        peer = ProMP(n_dims, n_weights)
        peer.from_weight_distribution(mix.loc[0].numpy(), mix.scale[0].numpy())
        # values near the demos at phase 0.6 (a few mm off the mean)
        g = np.random.default_rng(3)
        centre = model.trajectory_moments(torch.tensor([0.6], dtype=F64)).mean[0].numpy()
        values = [centre + 3.0 * g.normal(size=n_dims) for _ in range(64)]
        state = {"i": 0}

        def next_value():
            state["i"] = (state["i"] + 1) % len(values)
            return values[state["i"]]

        def ours(m=model):
            return m.condition_on_via_points(
                [tp.ViaPoint("pen", next_value(), phase=0.6)]
            ).mean_trajectory(phases)

        def theirs():
            return peer.condition_position(next_value(), t=0.6).mean_trajectory(tt)

        # one-shot: a fresh model each time (fitting not timed), first call timed; calls of a
        # fraction of a millisecond are noisy on a shared machine: the best of many
        one_ours = one_theirs = float("inf")
        for _ in range(5 * max(repeat, 3)):
            fresh = fitted()
            start = time.perf_counter()
            ours(fresh)
            one_ours = min(one_ours, time.perf_counter() - start)
            fresh_peer = ProMP(n_dims, n_weights)
            fresh_peer.from_weight_distribution(mix.loc[0].numpy(), mix.scale[0].numpy())
            start = time.perf_counter()
            fresh_peer.condition_position(next_value(), t=0.6).mean_trajectory(tt)
            one_theirs = min(one_theirs, time.perf_counter() - start)
        # repeated: alternate the two so that both see the same load
        rep_ours = rep_theirs = float("inf")
        for _ in range(5 * repeat):
            rep_ours = min(rep_ours, best_time(ours, 1, number="auto"))
            rep_theirs = min(rep_theirs, best_time(theirs, 1, number="auto"))
        y = values[0]
        diff = float(
            np.abs(
                model.condition_on_via_points([tp.ViaPoint("pen", y, phase=0.6)])
                .mean_trajectory(phases)
                .numpy()
                - peer.condition_position(y, t=0.6).mean_trajectory(tt)
            ).max()
        )
        d = n_dims * n_weights
        for kind, a, b in (("one-shot", one_ours, one_theirs), ("repeated", rep_ours, rep_theirs)):
            rows.append(
                [
                    f"via point + mean at 100 phases, {kind}",
                    f"{d} ({n_dims} x {n_weights})",
                    1,
                    a * 1e3,
                    b * 1e3,
                    a / b,
                    diff,
                ]
            )
            ratios.append((f"via point {kind}", d, 1, a / b))
    return rows, ratios


COLD_SNIPPETS = {
    "torchpromp": (
        "import numpy as np\nimport torchpromp as tp\n{demos}"
        "tp.BayesianProMP(tp.RBFBasis(20, 101), blocks={{'q': 2}}, n_components=1).fit(D)"
    ),
    "movement_primitives": (
        "import numpy as np\nfrom movement_primitives.promp import ProMP\n{demos}"
        "ProMP(2, 20).imitate([t] * len(D), D)"
    ),
    "import torch (floor)": "import torch",
    "import torch, sklearn.cluster (floor)": "import torch\nimport sklearn.cluster",
}
DEMOS = (
    "t = np.linspace(0, 1, 101)\nrng = np.random.default_rng(0)\n"
    "D = [np.stack([np.sin(2 * t * (1 + 0.3 * a)), np.cos(3 * t) + a], -1) for a in rng.normal(size=10)]\n"
)


def cold_start_rows(repeat: int):
    """Import plus a first fit (2-D demos, 20 basis functions), each in a fresh interpreter, one
    thread; the median of ``repeat`` processes, the two libraries alternated."""
    import subprocess
    import sys

    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    code = "import time\n_s = time.perf_counter()\n{body}\nprint(time.perf_counter() - _s)"
    times = {name: [] for name in COLD_SNIPPETS}
    for _ in range(repeat):
        for name, body in COLD_SNIPPETS.items():
            out = subprocess.run(
                [sys.executable, "-c", code.format(body=body.format(demos=DEMOS))],
                capture_output=True,
                text=True,
                check=True,
                env=env,
            )
            times[name].append(float(out.stdout.strip().splitlines()[-1]))
    median = {name: float(np.median(v)) for name, v in times.items()}
    peer = median["movement_primitives"]
    rows = [
        [
            f"import + first fit: {name}",
            "2 x 20",
            "",
            median[name] * 1e3,
            peer * 1e3,
            median[name] / peer,
            "",
        ]
        for name in COLD_SNIPPETS
        if name != "movement_primitives"
    ]
    return rows, [("import + first fit", 40, 1, median["torchpromp"] / peer)]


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
            return BayesianGaussianMixture(
                n_components=k,
                covariance_prior=0.01 * np.eye(d),
                mean_precision_prior=1e-4,
                random_state=0,
            ).fit(X)

        def ours_fit():
            return BayesianGMM(
                n_components=k,
                covariance_prior=0.01,
                mean_precision_prior=1e-4,
                reg_covar=1e-6,
                random_state=0,
            ).fit(Xt)

        # fits of a few ms are noisy on a shared machine: take the best of more runs, alternating
        # the two so that both see the same load
        rounds = repeat if best_time(sk_fit, 1) > 0.1 else 5 * repeat
        ours = theirs = float("inf")
        for _ in range(rounds):
            ours, theirs = min(ours, best_time(ours_fit, 1)), min(theirs, best_time(sk_fit, 1))
        ref = float(sk_fit().lower_bound_)
        diff = abs(float(ours_fit().lower_bound_) - ref) / abs(ref)
        rows.append(
            [
                "BGMM fit (relative lower-bound gap)",
                f"N={n}, d={d}, K={k}",
                "",
                ours * 1e3,
                theirs * 1e3,
                ours / theirs,
                diff,
            ]
        )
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
    via = [10] if args.quick else [10, 20, 35, 105]  # basis functions per dim (2-D LASA demos)
    bgmm = (
        [(300, 10, 3)]
        if args.quick
        else [
            (30, 10, 2),
            (300, 10, 3),
            (3000, 10, 20),
            (3000, 30, 5),
            (300, 100, 20),
            (100, 300, 5),
            (30, 600, 5),
        ]
    )
    with threadpool_limits(1):
        rows, ratios = conditioning_rows(sizes, queries, args.repeat)
        more, more_ratios = via_point_rows(via, args.repeat)
        rows, ratios = rows + more, ratios + more_ratios
        more, more_ratios = bgmm_rows(bgmm, args.repeat)
        rows, ratios = rows + more, ratios + more_ratios
    more, more_ratios = cold_start_rows(max(args.repeat, 5))
    rows, ratios = rows + more, ratios + more_ratios
    header = [
        "task",
        "d (or size)",
        "queries / via points",
        "torchpromp (ms)",
        "peer (ms)",
        "torchpromp / peer",
        "max |difference|",
    ]
    # targets: ≤ 1 everywhere (issue 29: the user-level via point ≤ 1 at 20–210 weights),
    # except import + first fit (≤ 2)
    worst, met = {}, {}
    for task, _, _, r in ratios:
        limit = 2.0 if task == "import + first fit" else 1.0
        worst[task] = max(worst.get(task, 0.0), r)
        met[task] = met.get(task, True) and r <= limit
    summary = ", ".join(
        f"{task} {r:.3g} ({'met' if met[task] else 'NOT met'})" for task, r in worst.items()
    )
    cold = {row[0]: row[5] for row in rows if row[0].startswith("import + first fit")}
    body = (
        "Peers: gmr (conditional mean / density), movement_primitives (via point, import + first fit), "
        "scikit-learn (BGMM). One thread; times per call are the best of "
        f"{args.repeat} runs (loops of the peer over many queries: 1 run), each run of as many calls as "
        "fill about 20 ms after a warm-up call (as `timeit` does). 1-minute load average "
        f"{load_start:.1f} at the start and {os.getloadavg()[0]:.1f} at the end on "
        f"{os.cpu_count()} cores — the machine was shared with other jobs, so absolute times are "
        "noisy; each ratio is measured in the same run. K = 5 components for conditioning, 2 input "
        "dims. The via point: on the bundled LASA `CShape` demos (7 recorded 2-D pen motions) with "
        "M = 10, 20, 35, 105 basis functions per dimension (20–210 weights), a position via point of "
        "both dimensions at phase 0.6, then the mean trajectory at 100 phases, K = 1 "
        "(movement_primitives' ProMP is one Gaussian), torchpromp's "
        "`BayesianProMP.condition_on_via_points` + `TrajectoryDistribution.mean_trajectory` (the one "
        "via-point route, `StudentTMixture.observation(A).condition(y)`, prepared once per via-point "
        "place and kept with the model); one-shot is the best of 15 first calls on freshly fitted "
        "models, set-up included, repeated the best of 15 runs of the same call with a new value "
        "each time, the two libraries alternated. The last column compares the two results (for the via point: the mean "
        "trajectories; for the conditional log density: torchpromp against scipy's closed form on the "
        "first 5 queries, because gmr's log density differs from both by a constant).\n\n"
        + markdown_table(header, rows)
        + f"\n\nLargest torchpromp / peer ratio per task, with its target (≤ 1; import + first fit ≤ 2): "
        f"{summary}. Import + first fit runs in fresh interpreters (median of {max(args.repeat, 5)}); "
        "its floors are what any first fit of torchpromp imports: torch "
        f"({cold.get('import + first fit: import torch (floor)', float('nan')):.2g}× movement_primitives' "
        "whole import + fit, which needs numpy only) and scikit-learn's k-means "
        f"({cold.get('import + first fit: import torch, sklearn.cluster (floor)', float('nan')):.2g}×). "
        f"Benchmark wall time {time.perf_counter() - start:.0f} s."
    )
    write_result(
        "peers", "Against the peers: gmr, movement_primitives, scikit-learn (benchmark 5)", body
    )


if __name__ == "__main__":
    main()
