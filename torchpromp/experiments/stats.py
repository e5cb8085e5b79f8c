"""Paired statistics of the paper's claims, with criteria fixed before looking at the numbers.

Strategies of one figure share their initial demonstrations per repetition (see
:func:`torchpromp.experiments.world.initial_indices`), so a claim "A is better than B" is judged on
the per-repetition *paired* differences ``A_r - B_r``. Each claim has a criterion, written down in
:data:`PAPER_CLAIMS` before any run is looked at:

``"better"``
    The 95 % confidence interval of the mean paired difference excludes zero in the paper's
    direction (lower task cost is better).
``"on_par"``
    The 95 % interval of the mean paired difference lies within ±10 % of the baseline's mean.
``"value"``
    A share or a ratio ("≈ 36 %", "about half") whose 95 % interval contains the paper's value.
``"below"``
    A ratio of mean costs whose whole 95 % interval lies below a threshold (a target such as
    "at least 10 % lower": below 0.9; "no worse than 5 % higher": below 1.05).

Beyond the paper, :data:`BEYOND_CLAIMS` holds the targets of the look-ahead acquisition and the
comparison with the Gaussian-process baselines, with their criteria fixed the same way.

A claim counts as *reproduced* only where its criterion holds in every independent sample of
repetition seeds (:func:`verdict`); "partly" where it holds in some, "no" where it holds in none.

Examples
--------
>>> import numpy as np
>>> from torchpromp.experiments.stats import paired_difference
>>> d = paired_difference(np.array([1.0, 2.0, 3.0]), np.array([1.5, 2.5, 3.7]))
>>> round(d.estimate, 3)
-0.567
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Literal, Sequence

import numpy as np

__all__ = [
    "Interval",
    "Claim",
    "ClaimResult",
    "MissingData",
    "PAPER_CLAIMS",
    "BEYOND_CLAIMS",
    "paired_difference",
    "bootstrap_interval",
    "evaluate_claim",
    "verdict",
    "read_rows",
    "identical_queries",
]


@dataclass(frozen=True)
class Interval:
    """A point estimate with a two-sided confidence interval.

    Attributes
    ----------
    estimate: the statistic on the data.
    low, high: the interval's ends.
    n: number of independent units (repetitions) behind it.
    level: confidence level (0.95).
    method: ``"t"`` (Student t on paired differences) or ``"bootstrap"`` (percentile, over repetitions).
    """

    estimate: float
    low: float
    high: float
    n: int
    level: float
    method: str


def _as_vector(values, name: str) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1:
        raise ValueError(
            f"{name} must be one-dimensional (one value per repetition); got shape {v.shape}"
        )
    if not np.isfinite(v).all():
        raise ValueError(f"{name} must be finite; got {v.tolist()}")
    return v


def _check_level(level: float) -> float:
    if not 0.0 < float(level) < 1.0:
        raise ValueError(f"level must lie in (0, 1); got {level!r}")
    return float(level)


def paired_difference(a, b, level: float = 0.95) -> Interval:
    """Mean of the paired differences ``a - b`` with a Student-t interval.

    Parameters
    ----------
    a, b: (n,)
        One value per repetition, paired by position (the same initial demonstrations).
    level:
        Confidence level.

    Returns
    -------
    Interval
        ``mean(a - b) ± t_{n-1, (1+level)/2} · sd(a - b) / sqrt(n)``.
    """
    from scipy.stats import t as student_t

    a, b = _as_vector(a, "a"), _as_vector(b, "b")
    if a.shape != b.shape:
        raise ValueError(
            f"a and b must pair one value per repetition; got {a.size} and {b.size} values"
        )
    if a.size < 2:
        raise ValueError(f"a paired interval needs at least 2 repetitions; got {a.size}")
    level = _check_level(level)
    d = a - b
    half = (
        float(student_t.ppf(0.5 + level / 2, d.size - 1)) * float(d.std(ddof=1)) / math.sqrt(d.size)
    )
    mean = float(d.mean())
    return Interval(mean, mean - half, mean + half, int(d.size), level, "t")


def bootstrap_interval(
    statistic: Callable[..., float],
    *samples,
    level: float = 0.95,
    n_resamples: int = 4000,
    seed: int = 0,
) -> Interval:
    """Percentile bootstrap interval of ``statistic(*samples)``, resampling repetitions jointly.

    Parameters
    ----------
    statistic:
        ``(*arrays) -> float``; every array's first axis is the repetition.
    samples:
        Arrays ``(n, ...)`` of equal first length, resampled with the same indices (pairing kept).
    level, n_resamples, seed:
        Confidence level, number of resamples and the generator's seed (same seed, same interval).
    """
    arrays = [np.asarray(s, dtype=np.float64) for s in samples]
    if not arrays:
        raise ValueError("bootstrap_interval needs at least one sample")
    n = arrays[0].shape[0]
    if any(x.shape[0] != n for x in arrays):
        raise ValueError(
            f"samples must share their first (repetition) length; got {[x.shape[0] for x in arrays]}"
        )
    if n < 2:
        raise ValueError(f"a bootstrap interval needs at least 2 repetitions; got {n}")
    level = _check_level(level)
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, int) or n_resamples < 100:
        raise ValueError(f"n_resamples must be an integer >= 100; got {n_resamples!r}")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_resamples, n))
    values = np.array([statistic(*(x[i] for x in arrays)) for i in idx])
    values = values[np.isfinite(values)]
    low, high = np.quantile(values, [0.5 - level / 2, 0.5 + level / 2])
    return Interval(float(statistic(*arrays)), float(low), float(high), int(n), level, "bootstrap")


# ------------------------------------------------------------------------------------ claims

Kind = Literal["better", "on_par", "value", "below"]


class MissingData(ValueError):
    """The rows lack what a claim compares (a strategy, an iteration or a metric not measured)."""


@dataclass(frozen=True)
class Claim:
    """One statement of the paper and the criterion that decides it.

    Attributes
    ----------
    figure: ``"fig4"`` … ``"fig8"``: the experiment whose rows decide it.
    text: the statement, in words.
    kind: ``"better"``, ``"on_par"`` or ``"value"`` (see the module docstring).
    statistic: ``"difference"`` (``a - b`` of ``metric`` at ``iteration``), ``"gain_share"``
        (Fig 5's ``(c_0 - c_IM) / (c_0 - c_demos)``), ``"ratio_to_start"`` (``c_it / c_0`` of
        strategy ``a``), ``"ratio"`` (``mean c_a / mean c_b`` at ``iteration``, paired bootstrap) or
        ``"im_share"`` (fraction of IM choices over ``iterations``).
    a, b: strategies (``b`` the baseline; unused for single-strategy statistics).
    iteration: the iteration compared (``iterations`` for ``"im_share"``).
    n_init: the curve's number of initial demonstrations.
    paper_value: the value a ``"value"`` claim's interval must contain, or the threshold a
        ``"below"`` claim's interval must lie under.
    """

    figure: str
    text: str
    kind: Kind
    statistic: str
    a: str
    b: str | None = None
    iteration: int | None = None
    iterations: tuple[int, ...] | None = None
    n_init: int = 2
    paper_value: float | None = None


def _paper_claims() -> tuple[Claim, ...]:
    claims = []
    for it in (5, 10, 15, 20):
        claims.append(
            Claim(
                "fig4",
                f"active IL beats random goals at iteration {it}",
                "better",
                "difference",
                "il_active",
                "il_random",
                it,
            )
        )
        claims.append(
            Claim(
                "fig4",
                f"active IL beats minimum likelihood at iteration {it}",
                "better",
                "difference",
                "il_active",
                "il_min_likelihood",
                it,
            )
        )
    claims.append(
        Claim(
            "fig5",
            "20 IM trials give about half the gain of 20 more demonstrations",
            "value",
            "gain_share",
            "im_active",
            "random_demos",
            20,
            n_init=10,
            paper_value=0.5,
        )
    )
    for n in (5, 10):
        claims.append(
            Claim(
                "fig6",
                f"active IM cuts the cost by about 20 % after 10 trials (from {n} demos)",
                "value",
                "ratio_to_start",
                "im_active",
                None,
                10,
                n_init=n,
                paper_value=0.8,
            )
        )
        claims.append(
            Claim(
                "fig6",
                f"random IM gets worse after 10 trials (from {n} demos)",
                "better",
                "difference",
                "im_random",
                None,
                10,
                n_init=n,
            )
        )
    claims.append(
        Claim(
            "fig7",
            "IM is chosen about 36 % of the time",
            "value",
            "im_share",
            "choice",
            iterations=tuple(range(1, 21)),
            paper_value=0.36,
        )
    )
    claims.append(
        Claim(
            "fig8",
            "active choice beats random choice (p = 0.36) at iteration 5",
            "better",
            "difference",
            "choice",
            "random_choice",
            5,
        )
    )
    for it in (5, 10, 15, 20):
        claims.append(
            Claim(
                "fig8",
                f"active choice is on par with IL only at iteration {it}",
                "on_par",
                "difference",
                "choice",
                "il_active",
                it,
            )
        )
    for it in (15, 20):
        claims.append(
            Claim(
                "fig8",
                f"active choice beats IL with the same number of demos at iteration {it}",
                "better",
                "difference",
                "choice",
                "il_equal_demos",
                it,
            )
        )
    claims.append(
        Claim(
            "fig8",
            "active choice beats IM only at iteration 20",
            "better",
            "difference",
            "choice",
            "im_active",
            20,
        )
    )
    return tuple(claims)


#: The paper's claims (Section V, Figs 4–8) with their criteria, fixed before any run.
PAPER_CLAIMS: tuple[Claim, ...] = _paper_claims()


def _beyond_claims() -> tuple[Claim, ...]:
    claims = []
    for baseline, name in (("il_active", "active IL (Alg 1)"), ("il_random", "random goals")):
        claims.append(
            Claim(
                "fig4",
                f"look-ahead IL costs at least 10 % less than {name} at iteration 4",
                "below",
                "ratio",
                "il_lookahead",
                baseline,
                4,
                paper_value=0.9,
            )
        )
    claims.append(
        Claim(
            "fig4",
            "look-ahead IL is no worse than active IL (Alg 1) at iteration 12 (ratio ≤ 1.05)",
            "below",
            "ratio",
            "il_lookahead",
            "il_active",
            12,
            paper_value=1.05,
        )
    )
    for gp in ("il_gp_variance", "il_gp_nipv"):
        for it in (10, 20):
            claims.append(
                Claim(
                    "fig4",
                    f"active IL (Bayesian ProMP) beats {gp} at iteration {it}",
                    "better",
                    "difference",
                    "il_active",
                    gp,
                    it,
                )
            )
    # the look-ahead in the other modality and in the choice (Figs 6 and 8)
    for n in (5, 10):
        for baseline, name in (("im_active", "active IM (Alg 2)"), ("im_random", "random IM")):
            claims.append(
                Claim(
                    "fig6",
                    f"look-ahead IM costs at least 10 % less than {name} after 10 trials "
                    f"(from {n} demos)",
                    "below",
                    "ratio",
                    "im_lookahead",
                    baseline,
                    10,
                    n_init=n,
                    paper_value=0.9,
                )
            )
    claims.append(
        Claim(
            "fig8",
            "look-ahead choice costs at least 10 % less than Alg 3 at iteration 5",
            "below",
            "ratio",
            "choice_lookahead",
            "choice",
            5,
            paper_value=0.9,
        )
    )
    claims.append(
        Claim(
            "fig8",
            "look-ahead choice is no worse than Alg 3 at iteration 20 (ratio ≤ 1.05)",
            "below",
            "ratio",
            "choice_lookahead",
            "choice",
            20,
            paper_value=1.05,
        )
    )
    claims.append(
        Claim(
            "fig8",
            "look-ahead choice beats IL only at iteration 20",
            "better",
            "difference",
            "choice_lookahead",
            "il_active",
            20,
        )
    )
    return tuple(claims)


#: Targets beyond the paper (look-ahead acquisition, GP baselines), criteria fixed before any run.
BEYOND_CLAIMS: tuple[Claim, ...] = _beyond_claims()


@dataclass(frozen=True)
class ClaimResult:
    """A claim judged on one sample: the interval and whether the criterion holds."""

    claim: Claim
    interval: Interval
    holds: bool
    metric: str


def read_rows(path: str | Path) -> list[dict]:
    """Per-repetition rows of a ``figN.csv`` written by ``torchpromp reproduce`` (numbers parsed)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(
            f"path must be a figN.csv file written by `torchpromp reproduce`; {path} does not exist"
        )
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            if v in ("", None):
                r[k] = None
            elif k not in ("strategy", "modality"):
                try:
                    r[k] = float(v)
                except ValueError:
                    pass
    return rows


def _per_rep(rows: Sequence[dict], strategy: str, n_init: int, iteration: int, metric: str) -> dict:
    return {
        int(r["rep"]): float(r[metric])
        for r in rows
        if r["strategy"] == strategy
        and int(r["n_init"]) == n_init
        and r.get("iteration") is not None
        and int(r["iteration"]) == iteration
        and r.get(metric) is not None
    }


def _paired(x: dict, y: dict, what: str) -> tuple[np.ndarray, np.ndarray]:
    reps = sorted(set(x) & set(y))
    if len(reps) < 2:
        raise MissingData(f"{what}: fewer than 2 paired repetitions in the rows (have {len(reps)})")
    return np.array([x[r] for r in reps]), np.array([y[r] for r in reps])


def _interval(claim: Claim, rows: Sequence[dict], metric: str, level: float) -> Interval:
    c = claim
    if c.statistic == "difference":
        a = _per_rep(rows, c.a, c.n_init, c.iteration, metric)
        if c.b is None:  # the same strategy at its start: did it get worse?
            b = _per_rep(rows, c.a, c.n_init, 0, metric)
            x, y = _paired(b, a, c.text)  # start - end < 0 means it got worse
            return paired_difference(x, y, level)
        x, y = _paired(a, _per_rep(rows, c.b, c.n_init, c.iteration, metric), c.text)
        return paired_difference(x, y, level)
    if c.statistic == "ratio_to_start":
        x, y = _paired(
            _per_rep(rows, c.a, c.n_init, c.iteration, metric),
            _per_rep(rows, c.a, c.n_init, 0, metric),
            c.text,
        )
        return bootstrap_interval(lambda u, v: u.mean() / v.mean(), x, y, level=level)
    if c.statistic == "ratio":
        x, y = _paired(
            _per_rep(rows, c.a, c.n_init, c.iteration, metric),
            _per_rep(rows, c.b, c.n_init, c.iteration, metric),
            c.text,
        )
        return bootstrap_interval(lambda u, v: u.mean() / v.mean(), x, y, level=level)
    if c.statistic == "gain_share":
        start = _per_rep(rows, c.a, c.n_init, 0, metric)
        im = _per_rep(rows, c.a, c.n_init, c.iteration, metric)
        demos = _per_rep(rows, c.b, c.n_init, 0, metric)
        reps = sorted(set(start) & set(im) & set(demos))
        if len(reps) < 2:
            raise MissingData(
                f"{c.text}: fewer than 2 paired repetitions in the rows (have {len(reps)})"
            )
        s, i, d = (np.array([m[r] for r in reps]) for m in (start, im, demos))
        return bootstrap_interval(
            lambda u, v, w: (u - v).mean() / (u - w).mean(), s, i, d, level=level
        )
    if c.statistic == "im_share":
        chosen: dict = defaultdict(list)
        for r in rows:
            if (
                r["strategy"] == c.a
                and int(r["n_init"]) == c.n_init
                and r.get("modality")
                and int(r["iteration"]) in c.iterations
            ):
                chosen[int(r["rep"])].append(r["modality"] != "imitation")
        if len(chosen) < 2:
            raise MissingData(f"{c.text}: fewer than 2 repetitions with choices in the rows")
        counts = np.array([[sum(v), len(v)] for _, v in sorted(chosen.items())], dtype=np.float64)
        return bootstrap_interval(lambda m: m[:, 0].sum() / m[:, 1].sum(), counts, level=level)
    raise ValueError(
        "claim statistic must be one of 'difference', 'ratio', 'ratio_to_start', 'gain_share', "
        f"'im_share'; got {c.statistic!r}"
    )


def evaluate_claim(
    claim: Claim, rows: Sequence[dict], metric: str = "task_cost", level: float = 0.95
) -> ClaimResult:
    """Judge ``claim`` on one sample's per-repetition ``rows`` (see :func:`read_rows`)."""
    iv = _interval(claim, rows, metric, level)
    if claim.kind == "better":
        holds = iv.high < 0.0
    elif claim.kind == "on_par":
        base = _per_rep(rows, claim.b, claim.n_init, claim.iteration, metric)
        tolerance = 0.1 * float(np.mean(list(base.values())))
        holds = -tolerance < iv.low and iv.high < tolerance
    elif claim.kind == "value":
        holds = iv.low <= claim.paper_value <= iv.high
    elif claim.kind == "below":
        holds = iv.high < claim.paper_value
    else:
        raise ValueError(
            f"claim kind must be 'better', 'on_par', 'value' or 'below'; got {claim.kind!r}"
        )
    return ClaimResult(claim, iv, bool(holds), metric)


def verdict(results: Sequence[ClaimResult]) -> str:
    """``"reproduced"`` if the criterion holds in every sample, ``"partly"`` in some, ``"no"`` in none."""
    if not results:
        raise ValueError("results must hold the claim's result on at least one sample")
    held = sum(r.holds for r in results)
    return "reproduced" if held == len(results) else ("partly" if held else "no")


def identical_queries(
    rows: Sequence[dict], a: str, b: str, n_init: int = 2, atol: float = 1e-6
) -> list[dict]:
    """Per iteration, how many repetitions had strategies ``a`` and ``b`` ask for the same query.

    Two strategies that start from the same demonstrations and make the same requests see the
    same data (the oracle answers a goal deterministically), so their costs tie by construction
    until the first differing request; this counts it. Queries are compared coordinate-wise to
    ``atol`` (``query_0``, ``query_1``, … of the rows).

    Returns
    -------
    ``[{"iteration": i, "same": s, "n": n, "same_so_far": t}]``: ``s`` of the ``n`` repetitions
    measured at iteration ``i`` asked for the same query there, and ``t`` asked for the same
    queries at every iteration up to ``i``.
    """

    def queries(strategy: str) -> dict:
        out: dict = {}
        for r in rows:
            if (
                r["strategy"] == strategy
                and int(r["n_init"]) == n_init
                and r.get("query_0") is not None
            ):
                keys = sorted(
                    (int(k[6:]), k) for k in r if str(k).startswith("query_") and r[k] is not None
                )
                q = [float(r[k]) for _, k in keys]
                out[(int(r["rep"]), int(r["iteration"]))] = np.array(q)
        return out

    qa, qb = queries(a), queries(b)
    common = sorted(set(qa) & set(qb))
    if not common:
        raise MissingData(f"no repetition has queries of both {a!r} and {b!r} (n_init={n_init})")
    reps = sorted({rep for rep, _ in common})
    iterations = sorted({it for _, it in common})
    together = {rep: True for rep in reps}
    table = []
    for it in iterations:
        same = n = 0
        for rep in reps:
            if (rep, it) not in qa or (rep, it) not in qb:
                together[rep] = False
                continue
            x, y = qa[(rep, it)], qb[(rep, it)]
            equal = x.shape == y.shape and bool(np.all(np.abs(x - y) <= atol))
            same, n = same + equal, n + 1
            together[rep] = together[rep] and equal
        table.append({"iteration": it, "same": same, "n": n, "same_so_far": sum(together.values())})
    return table
