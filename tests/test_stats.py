"""Tests of the paired statistics and the claims table (torchpromp.experiments.stats / report)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from scipy import stats as sps

from torchpromp.experiments import report, stats


def test_paired_difference_matches_scipy_t_interval():
    rng = np.random.default_rng(0)
    a, b = rng.normal(1.0, 1.0, 12), rng.normal(1.3, 1.0, 12)
    d = a - b
    low, high = sps.t.interval(0.95, d.size - 1, loc=d.mean(), scale=sps.sem(d))
    iv = stats.paired_difference(a, b)
    assert iv.estimate == pytest.approx(d.mean(), rel=1e-12)
    assert (iv.low, iv.high) == pytest.approx((low, high), rel=1e-12)
    assert iv.n == 12 and iv.method == "t"


def test_paired_interval_covers_the_truth_at_its_level():
    """Monte Carlo coverage of the paired t interval: 95 % ± 3 binomial SE over 2000 trials."""
    rng = np.random.default_rng(1)
    shared = rng.normal(0.0, 5.0, (2000, 10))  # a large per-repetition effect that pairing removes
    a = shared + rng.normal(0.2, 1.0, (2000, 10))
    b = shared + rng.normal(0.0, 1.0, (2000, 10))
    hits = [
        (iv.low <= 0.2 <= iv.high) for iv in (stats.paired_difference(x, y) for x, y in zip(a, b))
    ]
    se = np.sqrt(0.95 * 0.05 / 2000)
    assert abs(np.mean(hits) - 0.95) < 3 * se


def test_bootstrap_interval_close_to_t_for_the_mean_and_reproducible():
    rng = np.random.default_rng(2)
    d = rng.normal(0.5, 1.0, 40)
    boot = stats.bootstrap_interval(np.mean, d, n_resamples=4000, seed=3)
    t = sps.t.interval(0.95, d.size - 1, loc=d.mean(), scale=sps.sem(d))
    assert boot.estimate == pytest.approx(d.mean())
    assert boot.low == pytest.approx(t[0], abs=0.1) and boot.high == pytest.approx(t[1], abs=0.1)
    assert stats.bootstrap_interval(np.mean, d, seed=3) == stats.bootstrap_interval(
        np.mean, d, seed=3
    )


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: stats.paired_difference([1.0, 2.0], [1.0]), "pair"),
        (lambda: stats.paired_difference([1.0], [2.0]), "at least 2"),
        (lambda: stats.paired_difference([1.0, np.nan], [2.0, 1.0]), "finite"),
        (lambda: stats.paired_difference([[1.0, 2.0]], [[2.0, 1.0]]), "one-dimensional"),
        (lambda: stats.paired_difference([1.0, 2.0], [2.0, 1.0], level=1.5), "level"),
        (lambda: stats.bootstrap_interval(np.mean, [1.0, 2.0], n_resamples=5), "n_resamples"),
        (lambda: stats.bootstrap_interval(np.mean, [1.0, 2.0], [1.0]), "first"),
        (lambda: stats.read_rows("/nonexistent/fig4.csv"), "fig4.csv"),
        (lambda: report.claims_table([]), "samples"),
        (lambda: report.claims_table(["/nonexistent/folder"]), "not found"),
    ],
)
def test_bad_input_is_named(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def _write_csv(path, rows):
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _write_fig4(folder, effect: float, n_reps: int = 10, seed: int = 0):
    """Synthetic fig4.csv: active = random + effect (m) per repetition, min-likelihood = random."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for rep in range(n_reps):
        for it in (0, 5, 10, 15, 20):
            base = 0.3 / (1 + it) + rng.normal(0, 0.01)
            noise = rng.normal(0, 0.002, 3)
            for s, c in (
                ("il_active", base + (effect if it else 0.0) + noise[0]),
                ("il_random", base + noise[1]),
                ("il_min_likelihood", base + noise[2]),
            ):
                rows.append(
                    {
                        "strategy": s,
                        "n_init": 2,
                        "rep": rep,
                        "seed": 7,
                        "iteration": it,
                        "modality": "imitation" if it else "",
                        "task_cost": c,
                        "task_cost_interior": c,
                    }
                )
    _write_csv(folder / "fig4.csv", rows)


def test_better_claim_holds_only_for_a_real_effect(tmp_path):
    _write_fig4(tmp_path / "s0", effect=-0.02)
    rows = stats.read_rows(tmp_path / "s0" / "fig4.csv")
    vs_random = [c for c in stats.PAPER_CLAIMS if c.figure == "fig4" and c.b == "il_random"]
    assert all(stats.evaluate_claim(c, rows).holds for c in vs_random)
    _write_fig4(tmp_path / "s1", effect=0.0)
    rows = stats.read_rows(tmp_path / "s1" / "fig4.csv")
    results = [stats.evaluate_claim(c, rows) for c in vs_random]
    assert not any(r.holds for r in results)
    assert all(r.interval.low < 0 < r.interval.high for r in results)


def test_verdict_needs_every_sample(tmp_path):
    _write_fig4(tmp_path / "a", effect=-0.02)
    _write_fig4(tmp_path / "b", effect=0.0, seed=1)
    claim = next(c for c in stats.PAPER_CLAIMS if c.figure == "fig4" and c.b == "il_random")
    res = [stats.evaluate_claim(claim, stats.read_rows(tmp_path / s / "fig4.csv")) for s in "ab"]
    assert stats.verdict(res) == "partly"
    assert stats.verdict(res[:1]) == "reproduced" and stats.verdict(res[1:]) == "no"
    table = report.claims_table([tmp_path / "a", tmp_path / "b"])
    line = next(
        ln for ln in table.splitlines() if "random goals at iteration 5" in ln and "5 × 5" in ln
    )
    assert line.rstrip().endswith("partly |")
    assert "cm" in line
    assert "not run" in table  # figures without a CSV are marked, not dropped silently


def test_value_claim_for_im_share_contains_paper_value(tmp_path):
    counts = [5, 9, 7, 8, 6, 7, 8, 7, 6, 9, 7, 8, 6, 7, 8, 7, 6, 8, 7, 8]  # 144 of 400 = 36 % IM
    rows = [
        {
            "strategy": "choice",
            "n_init": 2.0,
            "rep": float(rep),
            "iteration": float(it),
            "modality": "intrinsic" if it <= k else "imitation",
        }
        for rep, k in enumerate(counts)
        for it in range(1, 21)
    ]
    claim = next(c for c in stats.PAPER_CLAIMS if c.statistic == "im_share")
    result = stats.evaluate_claim(claim, rows)
    assert result.interval.low < 0.36 < result.interval.high and result.holds
    for r in rows:
        r["modality"] = "imitation"
    assert not stats.evaluate_claim(claim, rows).holds


def _write_lookahead(
    folder, ratio_at_4: float, ratio_at_12: float, n_reps: int = 12, seed: int = 0
):
    """Synthetic fig4.csv for the look-ahead targets: look-ahead = ratio × Alg 1 (± 1 % noise)."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for rep in range(n_reps):
        for it, ratio in ((0, 1.0), (4, ratio_at_4), (12, ratio_at_12)):
            base = 0.2 / (1 + it) * rng.uniform(0.8, 1.2)
            for s, c in (
                ("il_active", base),
                ("il_random", base * 1.05),
                ("il_lookahead", base * ratio * rng.uniform(0.99, 1.01)),
            ):
                rows.append(
                    {
                        "strategy": s,
                        "n_init": 2,
                        "rep": rep,
                        "seed": 7,
                        "iteration": it,
                        "modality": "imitation" if it else "",
                        "task_cost": c,
                        "task_cost_interior": c,
                    }
                )
    _write_csv(folder / "fig4.csv", rows)


def test_ratio_targets_hold_only_below_their_thresholds(tmp_path):
    by_text = {c.text: c for c in stats.BEYOND_CLAIMS}
    at4 = by_text["look-ahead IL costs at least 10 % less than active IL (Alg 1) at iteration 4"]
    at12 = by_text[
        "look-ahead IL is no worse than active IL (Alg 1) at iteration 12 (ratio ≤ 1.05)"
    ]
    _write_lookahead(tmp_path / "good", 0.8, 1.0)
    rows = stats.read_rows(tmp_path / "good" / "fig4.csv")
    r4, r12 = stats.evaluate_claim(at4, rows), stats.evaluate_claim(at12, rows)
    a = np.array(
        [r["task_cost"] for r in rows if r["strategy"] == "il_lookahead" and r["iteration"] == 4]
    )
    b = np.array(
        [r["task_cost"] for r in rows if r["strategy"] == "il_active" and r["iteration"] == 4]
    )
    assert r4.interval.estimate == pytest.approx(a.mean() / b.mean(), rel=1e-12)
    assert r4.interval.low < r4.interval.estimate < r4.interval.high
    assert r4.holds and r12.holds
    _write_lookahead(tmp_path / "bad", 0.95, 1.2)
    rows = stats.read_rows(tmp_path / "bad" / "fig4.csv")
    assert not stats.evaluate_claim(at4, rows).holds and not stats.evaluate_claim(at12, rows).holds


def test_claims_table_marks_unmeasured_iterations_and_strategies(tmp_path):
    _write_lookahead(tmp_path / "s", 0.8, 1.0)
    with pytest.raises(stats.MissingData, match="fewer than 2 paired"):
        stats.evaluate_claim(
            next(c for c in stats.PAPER_CLAIMS if c.figure == "fig4"),
            stats.read_rows(tmp_path / "s" / "fig4.csv"),
        )  # iteration 5 not measured
    table = report.claims_table([tmp_path / "s"], stats.BEYOND_CLAIMS)
    line = next(
        ln
        for ln in table.splitlines()
        if "than active IL (Alg 1) at iteration 4" in ln and "5 × 5" in ln
    )
    assert line.rstrip().endswith("reproduced |") and "CI < 0.9" in line
    gp = next(ln for ln in table.splitlines() if "il_gp_variance at iteration 10" in ln)
    assert gp.rstrip().endswith("not run |")  # no GP strategy in this sample
    assert "held-out" not in table  # a goal set no sample measured has no row


def test_forest_plot_draws_each_sample_with_the_criterion_line(tmp_path):
    import matplotlib.image

    _write_lookahead(tmp_path / "s0", 0.8, 1.0)
    _write_lookahead(tmp_path / "s1", 0.95, 1.2, seed=1)
    png = report.forest_plot(
        [tmp_path / "s0", tmp_path / "s1"],
        stats.PAPER_CLAIMS + stats.BEYOND_CLAIMS,
        tmp_path / "claims.png",
        title="two samples",
    )
    assert matplotlib.image.imread(png).shape[0] > 100
    with pytest.raises(ValueError, match="nothing to plot"):
        report.forest_plot(
            [tmp_path / "s0"],
            [c for c in stats.PAPER_CLAIMS if c.figure == "fig6"],
            tmp_path / "none.png",
        )


def test_forest_plot_draws_shares_against_the_paper_value(tmp_path):
    """A "value" claim (Fig 7's share of IM choices) gets its own panel, one row (no goal set)."""
    import matplotlib.image

    rng = np.random.default_rng(0)
    (tmp_path / "s").mkdir()
    with open(tmp_path / "s" / "fig7.csv", "w", newline="") as f:
        writer = csv.DictWriter(
            f, ["strategy", "n_init", "rep", "iteration", "modality", "task_cost"]
        )
        writer.writeheader()
        for rep in range(6):
            for it in range(1, 21):
                writer.writerow(
                    dict(
                        strategy="choice",
                        n_init=2,
                        rep=rep,
                        iteration=it,
                        task_cost="",
                        modality="intrinsic" if rng.random() < 0.36 else "imitation",
                    )
                )
    claims = [c for c in stats.PAPER_CLAIMS if c.figure == "fig7"]
    png = report.forest_plot([tmp_path / "s"], claims, tmp_path / "share.png")
    image = matplotlib.image.imread(png)
    assert image.shape[0] < 300  # one panel with one row, not one row per goal set
    assert "IM is chosen about 36 %" in report.claims_table([tmp_path / "s"], claims)


def test_identical_queries_counts_shared_requests_until_the_first_difference():
    rows = []
    for rep in range(3):
        for it in (1, 2, 3):
            q = (0.1 * it, 0.2)
            other = q if (rep == 0 or it == 1 or (rep == 1 and it == 3)) else (0.9, 0.2)
            for s, query in (("il_active", q), ("il_min_likelihood", other)):
                rows.append(
                    {
                        "strategy": s,
                        "n_init": 2.0,
                        "rep": float(rep),
                        "iteration": float(it),
                        "query_0": query[0],
                        "query_1": query[1],
                    }
                )
    table = stats.identical_queries(rows, "il_active", "il_min_likelihood")
    assert [(t["iteration"], t["same"], t["n"], t["same_so_far"]) for t in table] == [
        (1, 3, 3, 3),
        (2, 1, 3, 1),
        (3, 2, 3, 1),
    ]
    with pytest.raises(stats.MissingData, match="no repetition"):
        stats.identical_queries(rows, "il_active", "il_random")


def test_identical_requests_table_from_a_sample_folder(tmp_path):
    folder = tmp_path / "seed0"
    folder.mkdir()
    rows = [
        {
            "strategy": s,
            "n_init": 2,
            "rep": rep,
            "iteration": it,
            "query_1": 0.0,
            "query_0": 0.5 if (s == "il_active" or it == 1 or rep == 0) else 0.7,
        }
        for rep in range(2)
        for it in (1, 2)
        for s in ("il_active", "il_min_likelihood")
    ]
    _write_csv(folder / "fig4.csv", rows)
    table = report.identical_requests_table([folder, tmp_path / "missing"])
    assert "| 1 | 2 / 2 / 2 |" in table and "| 2 | 1 / 1 / 2 |" in table
    assert report.identical_requests_table([tmp_path / "missing"]) == ""
