"""The learning loop shared by every experiment: choose a modality, query, refit, evaluate."""

from __future__ import annotations

from typing import Callable, Mapping

import torch

from .._validation import as_float_tensor, check_finite, check_int
from .modalities import Modality, choose_modality

__all__ = ["STRATEGIES", "run_session"]

#: Strategy names; any modality name also works and means "always that modality".
STRATEGIES = ("active", "random")


def _check_strategy(strategy: str, modalities: Mapping[str, Modality]) -> None:
    valid = STRATEGIES + tuple(modalities)
    if strategy not in valid:
        raise ValueError(f"strategy must be one of {', '.join(map(repr, valid))}; got {strategy!r}")
    if strategy == "random" and not {"imitation", "intrinsic"} <= set(modalities):
        raise ValueError("strategy 'random' needs modalities named 'imitation' and 'intrinsic'")


def run_session(make_model: Callable[[torch.Tensor], object], trajectories: torch.Tensor,
                modalities: Mapping[str, Modality], strategy: str, n_iterations: int,
                evaluate: Callable[[object], dict] | None = None, seed: int = 0,
                p_intrinsic: float = 0.36, goal_grid: torch.Tensor | None = None, goal_space=None,
                min_demos: int = 2, callback: Callable[[dict], None] | None = None,
                evaluate_every: int = 1) -> list[dict]:
    """Run ``n_iterations`` of a learning strategy from initial ``trajectories (N0, T, 10)``.

    Parameters
    ----------
    make_model:
        ``trajectories (N, T, 10) -> fitted model`` (fixed settings and seed: deterministic refits).
    modalities:
        Name -> ``Modality``.
    strategy:
        ``"active"`` (Alg 3 over all modalities), ``"random"`` (``"intrinsic"`` with probability
        ``p_intrinsic``, else ``"imitation"``; the paper's 0.36 baseline) or a modality name (always
        that modality: IL only, IM only, …).
    evaluate:
        ``model -> dict`` of metrics (e.g. task cost), recorded at iteration 0, at every
        ``evaluate_every``-th iteration and at the last one.
    seed:
        Seeds the generator of the random choices and of the optimisers.
    min_demos:
        Fewer initial trajectories raise ``ValueError``.
    callback:
        Called with each iteration's record (progress bars).
    evaluate_every:
        Evaluate every this many iterations (1 = all); the task cost dominates an iteration's time.

    Returns
    -------
    One record (dict of plain Python values) per iteration ``0 … n_iterations``: ``iteration``,
    ``n_demos``, ``n_trials``, ``modality``, ``query``, ``value``, EERs and margin (``active``
    only), and the metrics of ``evaluate``.
    """
    _check_strategy(strategy, modalities)
    if not 0.0 <= p_intrinsic <= 1.0:
        raise ValueError(f"p_intrinsic must lie in [0, 1]; got {p_intrinsic!r}")
    n_iterations = check_int(n_iterations, "n_iterations", 0)
    evaluate_every = check_int(evaluate_every, "evaluate_every", 1)
    trajs = check_finite(as_float_tensor(trajectories, "trajectories", dtype=torch.float64), "trajectories")
    if trajs.dim() != 3 or trajs.shape[0] < min_demos:
        raise ValueError(f"trajectories must be (N, T, D) with N >= {min_demos} initial demonstrations for "
                         f"strategy {strategy!r}; got shape {tuple(trajs.shape)}")
    generator = torch.Generator().manual_seed(int(seed))
    data = list(trajs)
    n_demos, n_trials = len(data), 0
    model = make_model(trajs)
    records = []

    def record(iteration: int, extra: dict) -> None:
        rec = {"iteration": iteration, "n_demos": n_demos, "n_trials": n_trials, **extra}
        if evaluate is not None and (iteration % evaluate_every == 0 or iteration == n_iterations):
            rec.update(evaluate(model))
        records.append(rec)
        if callback is not None:
            callback(rec)

    record(0, {"modality": None})
    names = list(modalities)
    for it in range(1, n_iterations + 1):
        extra: dict = {}
        if strategy == "active":
            choice = choose_modality([modalities[n] for n in names], model, generator, goal_grid, goal_space)
            name, proposal = choice.name, choice.proposals[choice.index]
            extra.update({f"eer_{n}": e for n, e in zip(names, choice.eers)},
                         margin=choice.margin, expected_entropy=choice.expected_entropy)
        else:
            if strategy == "random":
                name = "intrinsic" if float(torch.rand((), generator=generator)) < p_intrinsic else "imitation"
            else:
                name = strategy
            proposal = modalities[name].propose(model, generator)
        modality = modalities[name]
        new = modality.execute(proposal)
        data.append(torch.as_tensor(new, dtype=torch.float64))
        n_demos += int(modality.is_demonstration)
        n_trials += int(not modality.is_demonstration)
        model = make_model(torch.stack(data))
        extra.update(modality=name, query=proposal.query.tolist(), value=proposal.value,
                     outcome=data[-1][-1, -3:].tolist())
        record(it, extra)
    return records
