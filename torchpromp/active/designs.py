"""Goals that do not come from the model's entropy: space-filling designs and a greedy oracle.

Space-filling designs are the non-adaptive baseline an engineer would use to place demonstrations
over a goal box: the points of a scrambled Sobol sequence (:func:`sobol_goals`), or maximin
(:func:`maximin_goals`: greedy farthest-point from a large Sobol candidate set, taking the goals
already demonstrated into account), or support points (:func:`energy_goals`: greedy minimisation
of the energy distance between the demonstrated goals and the uniform distribution of the box,
taking the goals already demonstrated into account). :class:`DesignModality` asks a demonstrator for them, one goal
per iteration, as a drop-in ``"imitation"`` modality.

:class:`OracleModality` is an **analysis tool**, not a strategy for users: at each iteration it
tries every candidate goal — asks for its demonstration, refits, measures a held-out task cost —
and keeps the best. It peeks at the held-out cost by design; the gap between it and random goals
is the most a one-step acquisition of goals can win on a task (docs/reproduction.md, "Does
choosing the goals pay?").

Examples
--------
>>> import torch
>>> from torchpromp.active import energy_goals, maximin_goals, sobol_goals
>>> box = torch.tensor([[0.0, 0.0], [1.0, 2.0]], dtype=torch.float64)
>>> sobol_goals(box, 5, seed=0).shape
torch.Size([5, 2])
>>> maximin_goals(box, 3, existing=torch.tensor([[0.5, 1.0]]), seed=0).shape
torch.Size([3, 2])
>>> energy_goals(box, 3, existing=torch.tensor([[0.5, 1.0]]), seed=0).shape
torch.Size([3, 2])
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Literal

import torch

from .._validation import DEFAULT_DTYPE, as_float_tensor, check_int
from ..task import Task, as_box
from .baselines import seed_from
from .eer import refit_with
from .modalities import ImitationModality

__all__ = [
    "DESIGNS",
    "DesignModality",
    "OracleModality",
    "data_goals",
    "energy_goals",
    "maximin_goals",
    "sobol_goals",
]

#: Space-filling designs of :class:`DesignModality`.
DESIGNS = ("sobol", "maximin", "energy")


def _unit_sobol(q: int, n: int, seed: int) -> torch.Tensor:
    """The first ``n`` points ``(n, q)`` of a scrambled Sobol sequence in ``[0, 1)^q`` (seeded)."""
    from scipy.stats import qmc

    engine = qmc.Sobol(q, scramble=True, seed=seed)
    # a power of 2 keeps scipy's balance warning quiet; the first n points are the same sequence
    points = engine.random_base2(max(0, math.ceil(math.log2(max(n, 1)))))
    return torch.from_numpy(points[:n]).to(DEFAULT_DTYPE)


def sobol_goals(bounds: Any, n: int, seed: int = 0) -> torch.Tensor:
    """The first ``n`` points of a scrambled Sobol sequence over ``bounds (2, q)`` -> ``(n, q)``.

    ``scipy.stats.qmc.Sobol(q, scramble=True, seed=seed)``: the same seed gives the same points,
    and the first ``n`` points of a longer draw are these.
    """
    box = as_box(bounds, "bounds")
    n = check_int(n, "n", 1)
    u = _unit_sobol(box.shape[1], n, check_int(seed, "seed"))
    return box[0] + u * (box[1] - box[0])


def maximin_goals(
    bounds: Any, n: int, existing: Any = None, n_candidates: int = 1024, seed: int = 0
) -> torch.Tensor:
    """``n`` goals over ``bounds (2, q)`` chosen greedily to be far from each other and ``existing`` -> ``(n, q)``.

    Greedy farthest-point selection from ``n_candidates`` scrambled Sobol points of the box:
    each new goal is the candidate whose distance to the nearest goal chosen or given so far is
    largest. Distances are measured in box-normalised coordinates (each axis scaled to
    ``[0, 1]``), so axes of different units weigh alike. Without ``existing`` goals the first goal
    is the candidate nearest the box centre.

    Parameters
    ----------
    bounds: (2, q)
        The goal box.
    n:
        Goals to choose (at most ``n_candidates``).
    existing: (E, q) or None
        Goals already demonstrated; they are kept away from but not returned.
    n_candidates, seed:
        Size and seed of the Sobol candidate set.
    """
    box, n, candidates = _design_candidates(bounds, n, n_candidates, seed)
    if existing is None:
        first = int((candidates - 0.5).norm(dim=-1).argmin())
        chosen = [first]
        near = (candidates - candidates[first]).norm(dim=-1)
    else:
        near = torch.cdist(candidates, _unit_existing(existing, box)).min(dim=-1).values
        chosen = []
    while len(chosen) < n:
        best = int(near.argmax())
        chosen.append(best)
        near = torch.minimum(near, (candidates - candidates[best]).norm(dim=-1))
    return box[0] + candidates[chosen] * (box[1] - box[0])


def _design_candidates(bounds: Any, n: int, n_candidates: int, seed: int):
    """The validated box ``(2, q)``, ``n`` and ``n_candidates`` scrambled Sobol candidates in
    box-normalised coordinates ``(n_candidates, q)`` of a greedy design."""
    box = as_box(bounds, "bounds")
    n = check_int(n, "n", 1)
    n_candidates = check_int(n_candidates, "n_candidates", n)
    return box, n, _unit_sobol(box.shape[1], n_candidates, check_int(seed, "seed"))


def _unit_existing(existing: Any, box: torch.Tensor) -> torch.Tensor:
    """``existing (E, q)`` goals in box-normalised coordinates, validated."""
    given = as_float_tensor(existing, "existing", dtype=DEFAULT_DTYPE)
    if given.dim() != 2 or given.shape[-1] != box.shape[1]:
        raise ValueError(
            f"existing must be goals (E, {box.shape[1]}) of the box's dimension; got "
            f"{tuple(given.shape)}"
        )
    if not len(given):
        raise ValueError("existing must hold at least one goal (or be None)")
    return (given - box[0]) / (box[1] - box[0])


def energy_goals(
    bounds: Any, n: int, existing: Any = None, n_candidates: int = 1024, seed: int = 0
) -> torch.Tensor:
    """``n`` goals over ``bounds (2, q)`` that make the goals demonstrated look uniform on the box -> ``(n, q)``.

    Greedy support points (Mak & Joseph, *Support points*, Ann. Statist. 2018): each new goal
    ``c`` is the candidate that minimises the energy distance between the empirical distribution
    of ``existing`` and the goals chosen so far plus ``c`` and the uniform distribution of the
    box, represented by ``n_candidates`` scrambled Sobol points ``t``. With ``D`` the ``m`` goals
    so far, that is the candidate minimising ``mean_t |c - t| - Σ_{x ∈ D} |c - x| / (m + 1)``:
    near where the box's mass is, far from the goals already there. Where a model's error is
    dominated by its bias (a few-component mixture over a non-linear goal -> movement map), a
    design whose goals are distributed like the goals asked for later is the one that minimises
    the integrated bias (Box & Draper, JASA 1959); unlike a Sobol sequence it accounts for
    goals already demonstrated (say, random initial ones), and unlike maximin it does not favour
    the box's edges. Distances are measured in box-normalised coordinates (each axis scaled to
    ``[0, 1]``).

    Parameters
    ----------
    bounds: (2, q)
        The goal box.
    n:
        Goals to choose (at most ``n_candidates``).
    existing: (E, q) or None
        Goals already demonstrated; counted in the distribution, not returned.
    n_candidates, seed:
        Size and seed of the Sobol candidate set (also the box's uniform sample).
    """
    box, n, candidates = _design_candidates(bounds, n, n_candidates, seed)
    attraction = torch.cdist(candidates, candidates).mean(dim=-1)  # mean_t |c - t|
    if existing is None:
        repulsion, m = torch.zeros_like(attraction), 0
    else:
        unit = _unit_existing(existing, box)
        repulsion, m = torch.cdist(candidates, unit).sum(dim=-1), len(unit)
    chosen = []
    while len(chosen) < n:
        best = int((attraction - repulsion / (m + 1)).argmin())
        chosen.append(best)
        repulsion = repulsion + (candidates - candidates[best]).norm(dim=-1)
        m += 1
    return box[0] + candidates[chosen] * (box[1] - box[0])


def data_goals(model, task: Task) -> torch.Tensor:
    """The goals ``(N, q)`` of the trajectories ``model`` was fitted to (their fitted weights).

    The task's goal dims at its goal step of each demonstration's basis fit
    (``model.via_point_map``); equal to the demonstrated goals up to the fit's residual.
    """
    A = model.via_point_map(task)
    return model.weights_ @ A.T


class DesignModality(ImitationModality):
    """Ask a demonstrator for the goals of a space-filling design, one per iteration.

    A drop-in ``"imitation"`` modality (``learn(task, demos, "imitation",
    modalities={"imitation": DesignModality(task, "energy")})``). It reads the model only for
    the goals already demonstrated (maximin and energy), never its uncertainty or a cost.

    Parameters
    ----------
    task:
        The :class:`~torchpromp.Task` (goal box, demonstrator).
    design:
        ``"sobol"``: the next point of a scrambled Sobol sequence over the box (the initial
        demonstrations ignored); ``"maximin"``: the Sobol candidate farthest from every goal of
        the data (:func:`maximin_goals` with ``existing`` = :func:`data_goals`).
    seed:
        Seed of the Sobol sequence / candidates; None: drawn once from the session's generator
        at the first proposal (so a session's seed fixes it).
    n_candidates:
        Size of maximin's and energy's candidate set.
    oracle, price:
        As for :class:`~torchpromp.active.ImitationModality`.
    """

    def __init__(
        self,
        task: Task,
        design: Literal["sobol", "maximin", "energy"] = "sobol",
        seed: int | None = None,
        n_candidates: int = 1024,
        *,
        oracle=None,
        price: float = 0.0,
    ) -> None:
        if not isinstance(task, Task):
            raise TypeError(f"task must be a torchpromp.Task; got {type(task).__name__}")
        super().__init__(oracle, selection="random", price=price, task=task)
        if design not in DESIGNS:
            raise ValueError(
                f"design must be one of {', '.join(map(repr, DESIGNS))}; got {design!r}"
            )
        self.design = self.selection = design
        self.seed = None if seed is None else check_int(seed, "seed")
        self.n_candidates = check_int(n_candidates, "n_candidates", 1)
        self.n_done = 0

    def _goal(self, model, task, generator) -> tuple[torch.Tensor, float]:
        if self.seed is None:
            self.seed = seed_from(generator)
        if self.design == "sobol":
            goal = sobol_goals(task.goal_bounds, self.n_done + 1, self.seed)[-1]
        else:
            design = maximin_goals if self.design == "maximin" else energy_goals
            goal = design(
                task.goal_bounds, 1, data_goals(model, task), self.n_candidates, self.seed
            )[0]
        return goal, float("nan")

    def execute(self, proposal) -> torch.Tensor:
        out = super().execute(proposal)
        self.n_done += 1
        return out


class OracleModality(ImitationModality):
    """Greedy oracle (an analysis tool): the candidate goal whose demonstration lowers a held-out cost most.

    At each proposal every candidate goal is demonstrated (the task's demonstrator), the model is
    refitted on its data plus that demonstration (:func:`~torchpromp.active.refit_with`: same
    settings, same seed) and ``cost`` is measured; the candidate of lowest cost is proposed (its
    ``value`` is that cost) and its demonstration, already made, is what :meth:`execute` returns.
    It **peeks at the held-out cost by design** — it bounds what any one-step choice of goals
    can win and is no strategy for a user, who has no held-out cost to peek at. It asks the
    demonstrator once per candidate per iteration (the chosen demonstration is reused), so a
    demonstrator with state (one that alternates styles, say) sees every candidate's call.

    Parameters
    ----------
    task:
        The :class:`~torchpromp.Task`: its demonstrator (``task.run_demonstrate``) and goal box.
    cost:
        ``model -> float`` held-out cost (lower is better), or a key of ``task.run_cost(model)``
        (e.g. ``"task_cost"``): the task's own cost, on goals that should not be candidates.
    candidates: int or (C, q)
        Candidate goals, or how many scrambled Sobol points of the box (seeded with ``seed``).
    seed:
        Seed of the Sobol candidates.
    """

    def __init__(
        self,
        task: Task,
        cost: str | Callable[[Any], float] = "task_cost",
        candidates: int | Any = 25,
        seed: int = 0,
    ) -> None:
        if not isinstance(task, Task):
            raise TypeError(f"task must be a torchpromp.Task; got {type(task).__name__}")
        super().__init__(None, selection="random", task=task)
        self.selection = "oracle"
        if isinstance(cost, str):
            if task.cost is None:
                raise ValueError(
                    f"cost {cost!r} names a metric of task.cost, but task {task.name!r} "
                    "has no cost; pass a callable model -> float"
                )
            key = cost

            def cost(model, key=key):
                metrics = task.run_cost(model)
                if key not in metrics:
                    raise ValueError(
                        f"cost must be a key of task.cost's metrics "
                        f"({', '.join(map(repr, metrics))}); got {key!r}"
                    )
                return float(metrics[key])
        elif not callable(cost):
            raise TypeError(
                f"cost must be a metric name or a callable model -> float; got "
                f"{type(cost).__name__}"
            )
        self.cost = cost
        if isinstance(candidates, int) and not isinstance(candidates, bool):
            candidates = sobol_goals(
                task.goal_bounds, check_int(candidates, "candidates", 1), check_int(seed, "seed")
            )
        cand = as_float_tensor(candidates, "candidates", dtype=DEFAULT_DTYPE)
        if cand.dim() != 2 or cand.shape[-1] != task.goal_size:
            raise ValueError(
                f"candidates must be a count or goals (C, {task.goal_size}); got "
                f"shape {tuple(cand.shape)}"
            )
        self.candidates = cand
        self.last_costs: torch.Tensor | None = None
        self._chosen: tuple[torch.Tensor, torch.Tensor] | None = None

    def _goal(self, model, task, generator) -> tuple[torch.Tensor, float]:
        costs, demos = [], []
        for goal in self.candidates:
            demo = task.run_demonstrate(goal)
            refit = refit_with(model, model.basis.fit(demo))
            costs.append(float(self.cost(refit)))
            demos.append(demo)
        self.last_costs = torch.tensor(costs, dtype=DEFAULT_DTYPE)
        best = int(self.last_costs.argmin())
        self._chosen = (self.candidates[best].clone(), demos[best])
        return self.candidates[best].clone(), costs[best]

    def execute(self, proposal) -> torch.Tensor:
        if self._chosen is not None and torch.equal(self._chosen[0], proposal.query):
            return self._chosen[1].clone()
        return super().execute(proposal)
