"""Black-box Bayesian optimisation with a Gaussian-process surrogate (BoTorch ``SingleTaskGP``)
and the log expected improvement acquisition — BoTorch's counterpart of hyperopt's TPE.

BoTorch and gpytorch are imported only when this method runs.
"""

from __future__ import annotations

import warnings
from types import SimpleNamespace

import torch

from .._validation import check_int
from .base import TrackedObjective, box_corners, corners_enabled, register_method

__all__ = ["gp_bo"]


def _initial_design(bounds: torch.Tensor, n_init: int, seed: int, corners: bool) -> torch.Tensor:
    """``(n_init, q)`` points in the unit cube: the box corners (if asked and they fit), then a
    seeded scrambled Sobol sequence."""
    q = bounds.shape[1]
    parts = []
    if corners and 2**q < n_init:
        parts.append(box_corners(torch.stack([torch.zeros(q), torch.ones(q)]).double()))
    n_sobol = n_init - sum(p.shape[0] for p in parts)
    sobol = torch.quasirandom.SobolEngine(q, scramble=True, seed=seed)
    parts.append(sobol.draw(n_sobol, dtype=torch.float64))
    return torch.cat(parts).to(bounds.device)


def _training_targets(values: torch.Tensor) -> torch.Tensor:
    """``(n, 1)`` GP targets: ``-inf`` (allowed by the objective contract) becomes the smallest
    finite value, so the surrogate sees "bad" there rather than a non-finite number."""
    finite = torch.isfinite(values)
    floor = values[finite].min() if finite.any() else values.new_zeros(())
    return torch.where(finite, values, floor).unsqueeze(-1)


def _botorch() -> SimpleNamespace:
    """The BoTorch and gpytorch names :func:`gp_bo` uses, imported when it runs."""
    try:
        from botorch.acquisition.analytic import LogExpectedImprovement
        from botorch.exceptions.warnings import OptimizationWarning
        from botorch.fit import fit_gpytorch_mll
        from botorch.models import SingleTaskGP
        from botorch.models.transforms.outcome import Standardize
        from botorch.optim import optimize_acqf
        from gpytorch.mlls import ExactMarginalLogLikelihood
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "method 'gp-bo' needs botorch and gpytorch: pip install 'torchpromp[bo]'"
        ) from exc
    return SimpleNamespace(
        LogExpectedImprovement=LogExpectedImprovement,
        OptimizationWarning=OptimizationWarning,
        fit_gpytorch_mll=fit_gpytorch_mll,
        SingleTaskGP=SingleTaskGP,
        Standardize=Standardize,
        optimize_acqf=optimize_acqf,
        ExactMarginalLogLikelihood=ExactMarginalLogLikelihood,
    )


def _check_budget(
    max_evals: int, n_init: int, num_restarts: int, raw_samples: int, maxiter: int
) -> tuple[int, int, int, int, int]:
    """:func:`gp_bo`'s counts, checked: each ``>= 1``, ``n_init <= max_evals`` and
    ``num_restarts <= raw_samples``."""
    max_evals = check_int(max_evals, "max_evals", minimum=1)
    n_init = check_int(n_init, "n_init", minimum=1)
    num_restarts = check_int(num_restarts, "num_restarts", minimum=1)
    raw_samples = check_int(raw_samples, "raw_samples", minimum=1)
    maxiter = check_int(maxiter, "maxiter", minimum=1)
    if n_init > max_evals:
        raise ValueError(f"n_init must be in [1, max_evals = {max_evals}]; got {n_init}")
    if num_restarts > raw_samples:
        raise ValueError(
            f"need 1 <= num_restarts <= raw_samples; "
            f"got num_restarts={num_restarts}, raw_samples={raw_samples}"
        )
    return max_evals, n_init, num_restarts, raw_samples, maxiter


def _propose(
    bt: SimpleNamespace,
    unit_x: torch.Tensor,
    values: torch.Tensor,
    hyper: dict[str, torch.Tensor] | None,
    unit_box: torch.Tensor,
    acqf_options: dict,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """One step of :func:`gp_bo`: fit the GP to the evaluations ``unit_x (n, q)``, ``values (n,)``
    (warm-started from the previous step's ``hyper``-parameters) and maximise the log expected
    improvement over ``unit_box`` with ``optimize_acqf(**acqf_options)``.

    Returns the next point ``(1, q)`` and the fitted hyper-parameters for the next step.
    """
    targets = _training_targets(values)
    model = bt.SingleTaskGP(unit_x, targets, outcome_transform=bt.Standardize(m=1))
    if hyper is not None:  # warm start: the previous step's hyper-parameters
        model.load_state_dict(hyper, strict=False)
    bt.fit_gpytorch_mll(bt.ExactMarginalLogLikelihood(model.likelihood, model))
    hyper = {
        k: v.detach().clone()
        for k, v in model.state_dict().items()
        if not k.startswith("outcome_transform")
    }
    acquisition = bt.LogExpectedImprovement(model, best_f=targets.max())
    candidate, _ = bt.optimize_acqf(acquisition, bounds=unit_box, q=1, **acqf_options)
    return candidate.detach().reshape(1, unit_x.shape[1]), hyper


@register_method("gp-bo")
def gp_bo(
    objective: TrackedObjective,
    bounds: torch.Tensor,
    *,
    seed: int,
    max_evals: int = 100,
    n_init: int = 10,
    num_restarts: int = 2,
    raw_samples: int = 64,
    maxiter: int = 50,
    corners: bool | None = None,
) -> None:
    """Sequential GP-based Bayesian optimisation: ``SingleTaskGP`` + ``LogExpectedImprovement``.

    ``f`` is treated as a black box: only its values are used, never its gradients, so any
    objective that returns finite values (or ``-inf``) works. The box is mapped to the unit cube;
    after an initial design of ``n_init`` points, each step fits a GP (Matérn-5/2 ARD kernel,
    BoTorch's default priors, standardised targets) by maximum marginal likelihood to all
    evaluations so far and evaluates the maximiser of the log expected improvement over the best
    value seen (``optimize_acqf``, multi-start L-BFGS-B on the acquisition, which is cheap and
    differentiable), one point per step, until ``max_evals`` points were evaluated.

    Parameters
    ----------
    max_evals:
        Total number of objective evaluations, initial design included (default 100, TPE-100's
        budget).
    n_init:
        Points of the initial design: the ``2^q`` box corners when ``corners`` is on and
        ``2^q < n_init``, the rest from a scrambled Sobol sequence seeded with ``seed``.
    num_restarts, raw_samples:
        ``optimize_acqf``'s multi-start settings for maximising the acquisition each step.
    maxiter:
        L-BFGS-B iterations per acquisition restart.
    corners:
        Put the box corners into the initial design (default when ``q <= 4``), where the
        epistemic objectives often have their maxima.

    Notes
    -----
    Deterministic for a seed: the global torch RNG, from which BoTorch draws its raw samples, is
    seeded with ``seed`` inside a ``fork_rng`` block, so the caller's random state is left
    untouched. A step costs a GP fit (``O(n^3)`` in the evaluations so far, ~0.1–0.3 s on a CPU
    core at ``n <= 100``), so this method pays off only when ``f`` itself is expensive.

    Raises
    ------
    ValueError
        If ``max_evals < 1``, ``n_init`` is not in ``[1, max_evals]`` or
        ``1 <= num_restarts <= raw_samples`` is violated.
    """
    bt = _botorch()
    max_evals, n_init, num_restarts, raw_samples, maxiter = _check_budget(
        max_evals, n_init, num_restarts, raw_samples, maxiter
    )
    lower, width = bounds[0], bounds[1] - bounds[0]
    q = bounds.shape[1]

    def evaluate(unit: torch.Tensor) -> torch.Tensor:
        x = torch.clamp(torch.addcmul(lower, unit, width), bounds[0], bounds[1])
        return objective.evaluate(x).detach()

    unit_x = _initial_design(bounds, n_init, seed, corners_enabled(corners, q))
    values = evaluate(unit_x)
    unit_box = torch.stack([torch.zeros(q), torch.ones(q)]).to(bounds)
    devices = [bounds.device] if bounds.device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices), warnings.catch_warnings():
        # hyper-parameter fits and acquisition restarts that stop at their iteration limit are
        # normal here; the tracker keeps the best evaluated point anyway
        warnings.simplefilter("ignore", bt.OptimizationWarning)
        warnings.filterwarnings("ignore", message=".*[Ii]nput data is not.*")
        warnings.filterwarnings(
            "ignore", message="Optimization failed in `gen_candidates", category=RuntimeWarning
        )  # BoTorch retries by itself
        torch.manual_seed(seed)
        hyper: dict[str, torch.Tensor] | None = None
        while unit_x.shape[0] < max_evals:
            candidate, hyper = _propose(
                bt,
                unit_x,
                values,
                hyper,
                unit_box,
                {
                    "num_restarts": num_restarts,
                    "raw_samples": raw_samples,
                    "options": {"maxiter": maxiter},
                },
            )
            unit_x = torch.cat([unit_x, candidate])
            values = torch.cat([values, evaluate(candidate)])
