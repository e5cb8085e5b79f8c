"""Acquisition objectives of Alg 1 (active imitation) and Alg 2 (active intrinsic motivation).

Both are differentiable maps ``(n, q) -> (n,)`` with a ``bounds (2, q)`` attribute, so that
``torchpromp.optim.maximize(obj, obj.bounds, method=...)`` maximises them. Everything that does not
depend on the query (conditioning blocks, eigen-decompositions of the entropy fast path, the PCA
plane, the density rescaling) is computed once, when the objective is built.

Examples
--------
>>> import torch, torchpromp as tp
>>> t = torch.linspace(0, 1, 20, dtype=torch.float64)[:, None]
>>> task = tp.Task(blocks={"robot": 2, "object": 2}, robot="robot", goal=("object", (0, 1)),
...                goal_bounds=torch.tensor([[-1.0, -1.0], [1.0, 1.0]]), n_steps=20,
...                demonstrate=lambda goal: torch.cat([t * goal, t * goal], -1))
>>> goals = torch.tensor([[-0.5, 0.2], [0.4, -0.3], [0.1, 0.8]], dtype=torch.float64)
>>> demos = torch.stack([task.run_demonstrate(g) for g in goals])    # (3, 20, 4)
>>> model = task.make_model(n_basis=8).fit(demos)
>>> obj = tp.active.ImitationObjective(model, task)
>>> obj(goals).shape                                 # one value per goal: (n, q) -> (n,)
torch.Size([3])
>>> goal, value = tp.optim.maximize(obj, obj.bounds)
>>> bool((obj.bounds[0] <= goal).all() and (goal <= obj.bounds[1]).all())
True
"""

from __future__ import annotations

import weakref
from typing import Literal

import torch

from .._validation import as_float_tensor, check_finite, check_last_dim, check_real
from ..entropy import EpistemicLowerBound, prepare_epistemic_lower_bound
from ..task import Task, box_grid, require_task
from ._space import PCAPlane, pca_plane

__all__ = [
    "ImitationObjective",
    "IntrinsicObjective",
    "goal_marginal",
    "check_acquisition_options",
    "check_alpha",
    "check_beta",
    "check_density",
]


def check_alpha(alpha: float) -> float:
    """``alpha`` (the Chernoff exponent) as a float in (0, 1); ``ValueError`` otherwise."""
    if not 0.0 < check_real(alpha, "alpha (Chernoff exponent)") < 1.0:
        raise ValueError(f"alpha (Chernoff exponent) must lie in (0, 1); got {alpha!r}")
    return float(alpha)


def check_beta(beta: float) -> float:
    """``beta`` (Alg 2's weight of the density term) as a finite float >= 0; ``ValueError`` otherwise."""
    beta = float(beta)
    if not 0.0 <= beta < float("inf"):
        raise ValueError(f"beta must be a finite number >= 0; got {beta!r}")
    return beta


def check_density(density: str) -> str:
    """``density``, ``"log"`` or ``"raw"`` (Alg 2's density term); ``ValueError`` otherwise."""
    if density not in ("log", "raw"):
        raise ValueError(f"density must be 'log' or 'raw'; got {density!r}")
    return density


def check_acquisition_options(alpha: float = 0.5, beta: float = 1.0, density: str = "log") -> None:
    """Raise ``ValueError`` for an ``alpha`` outside (0, 1), a ``beta`` < 0 or a ``density`` not 'log' / 'raw'.

    The checks the objectives make, for callers that validate settings before building any.
    """
    check_alpha(alpha)
    check_beta(beta)
    check_density(density)


def _as_queries(x, q: int, name: str, like: torch.Tensor) -> torch.Tensor:
    x = as_float_tensor(x, name, dtype=like.dtype, device=like.device)
    check_last_dim(x, q, name, "query dimension")
    return check_finite(x, name)


def _goal_joint(model, task: Task):
    """Predictive over ``[w_robot ; goal at its step]`` and the index ``(q,)`` of the goal dims (last)."""
    joint = model.goal_joint(task)
    d = joint.event_shape[-1]
    return joint, torch.arange(d - task.goal_size, d)


#: Goal joints per fitted predictive (weak keys: freed with the model, new on every refit), so
#: that every Alg-1 objective of a fit (Alg 3's proposal, EE(W) of eq 20, modalities) reads the
#: same joint mixture and so shares its bound from ``prepare_epistemic_lower_bound``'s cache.
_GOAL_JOINTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _goal_bound(model, task: Task, alpha: float) -> tuple[EpistemicLowerBound, torch.Tensor]:
    """``EpistemicLowerBound`` of ``p(w_robot | goal)`` and the goal index; one joint per
    ``model.predictive_`` and task layout, its bound prepared once (cached with the joint)."""
    key = (task.goal, task.robot)
    try:
        cache = _GOAL_JOINTS.setdefault(model.predictive_, {})
    except (
        AttributeError,
        TypeError,
    ):  # duck-typed models without a (weak-referenceable) predictive_
        cache = {}
    if key not in cache:
        cache[key] = _goal_joint(model, task)
    joint, goal_index = cache[key]
    return prepare_epistemic_lower_bound(joint, goal_index, alpha=alpha), goal_index


def goal_marginal(model, task: Task):
    """Marginal predictive ``StudentTMixture`` of the goal (the task's goal dims at its goal step), event ``(q,)``."""
    joint, goal_index = _goal_joint(model, require_task(task, "goal_marginal"))
    return joint.marginal(goal_index.tolist())


class ImitationObjective:
    """Alg 1: ``g (n, q) -> H_lower(p_ep(w_robot | goal = g))`` (eqs 8–18).

    Parameters
    ----------
    model:
        A fitted ``BayesianProMP`` (anything with ``goal_joint(task)``
        returning a ``StudentTMixture`` over ``[w_robot ; goal]``, goal dims last).
    task:
        The :class:`~torchpromp.Task`: robot block, goal (block, dims, step) and goal box.
    alpha:
        Chernoff exponent of the Kolchinsky–Tracey lower bound (½ = Bhattacharyya).

    Attributes
    ----------
    bounds: (2, q) the goal box, row 0 lower, row 1 upper.
    task: the task.
    """

    def __init__(
        self,
        model,
        task: Task,
        alpha: float = 0.5,
    ) -> None:
        self.alpha = check_alpha(alpha)
        self.task = require_task(task, "ImitationObjective")
        self._bound, goal_index = _goal_bound(model, self.task, self.alpha)
        self.goal_index = goal_index.clone()  # the cached one stays the cache's
        like = self._bound.loc_in
        self.bounds = self.task.goal_bounds.to(dtype=like.dtype, device=like.device).clone()

    def __call__(self, goals: torch.Tensor) -> torch.Tensor:
        """Epistemic entropy lower bound at ``goals (..., q)`` -> ``(...)``, differentiable."""
        return self._bound(_as_queries(goals, self.task.goal_size, "goals", self.bounds))


class IntrinsicObjective:
    r"""Alg 2 / eq 19 in the PCA plane: ``z (n, 2) -> H_lower(p_ep(w_rest | w_robot)) + β c ρ(z)``.

    ``w_robot = mean + U₂ z`` with ``U₂`` the first two principal directions of the robot weights
    of the fitted data; the search box is ``±n_std`` standard deviations of the projected weights.
    The density term ``ρ`` is (docs/design_choices.md#active-learning, the paper is silent) the
    **log** density of the marginal
    robot mixture pushed to the plane (``density="log"``, default) or that density itself
    (``density="raw"``, the paper's literal eq 19 — its peaks are ≈0.07 std wide and the optimum
    jumps between a box corner and a data point: unstable, kept for fidelity). It is rescaled by
    ``c = range(H_lower) / range(ρ)`` over a ``grid_size × grid_size`` grid of the box, so that
    ``β`` weighs two terms of comparable range.

    Parameters
    ----------
    model:
        A fitted ``BayesianProMP`` (``predictive_``, ``weights_``, ``block_index``).
    task:
        The :class:`~torchpromp.Task` (its robot block is searched; keyword-only, required).
    beta:
        Weight ``β >= 0`` of the density term (1 is the measured sweet spot; 0 = pure entropy).
    density:
        ``"log"`` or ``"raw"``.
    alpha:
        Chernoff exponent of the lower bound.
    n_std, min_std_ratio:
        Half-width of the box in projected std; floor of the second std relative to the first.
    grid_size:
        Resolution of the grid that sets ``c``.

    Attributes
    ----------
    bounds: (2, 2) the PCA search box.
    plane: the ``PCAPlane``.
    scale: the rescaling ``c`` (float).
    """

    def __init__(
        self,
        model,
        beta: float = 1.0,
        density: Literal["log", "raw"] = "log",
        alpha: float = 0.5,
        n_std: float = 3.0,
        min_std_ratio: float = 0.05,
        grid_size: int = 31,
        *,
        task: Task,
    ) -> None:
        self.beta, self.density, self.alpha = (
            check_beta(beta),
            check_density(density),
            check_alpha(alpha),
        )
        self.task = require_task(task, "IntrinsicObjective")
        robot = model.block_index(self.task.robot)
        mix = model.predictive_
        self.plane: PCAPlane = pca_plane(
            model.weights_[:, robot], n_std=n_std, min_std_ratio=min_std_ratio
        )
        self.bounds = self.plane.bounds
        # the bound restricted to the plane: a query costs O(K² q²), not O(K d_i² + K² d_o d_i)
        self._bound = prepare_epistemic_lower_bound(mix, robot, alpha=self.alpha).on_affine_inputs(
            self.plane.mean, self.plane.directions
        )
        u = self.plane.directions
        self._plane_density = mix.marginal(robot).affine(u.T, b=-(self.plane.mean @ u))
        self.scale = self._range_ratio(box_grid(self.bounds, grid_size)) if beta > 0 else 0.0

    def _range_ratio(self, grid: torch.Tensor) -> float:
        """``c = range(H_lower) / range(ρ)`` over ``grid (G, 2)`` (0 for a flat density)."""
        with torch.no_grad():
            h_range = self.entropy(grid).aminmax()
            r_range = self.density_term(grid).aminmax()
        spread = float(r_range.max - r_range.min)
        return float(h_range.max - h_range.min) / spread if spread > 0 else 0.0

    def robot_weights(self, z: torch.Tensor) -> torch.Tensor:
        """Plane coordinates ``z (..., 2)`` -> robot weights ``(..., n_robot · M)``."""
        return self.plane.lift(_as_queries(z, 2, "z", self.bounds))

    def entropy(self, z: torch.Tensor) -> torch.Tensor:
        """``H_lower(p_ep(w_obj | w_robot(z)))`` -> ``(...)``."""
        return self._bound(_as_queries(z, 2, "z", self.bounds))

    def density_term(self, z: torch.Tensor) -> torch.Tensor:
        """Log (or raw) density of the robot marginal in the plane at ``z (..., 2)`` -> ``(...)``."""
        return self._density_term(_as_queries(z, 2, "z", self.bounds))

    def _density_term(self, z: torch.Tensor) -> torch.Tensor:
        log_p = self._plane_density.log_prob(z)
        return log_p if self.density == "log" else log_p.exp()

    def __call__(self, z: torch.Tensor) -> torch.Tensor:
        """The objective of eq 19 at ``z (..., 2)`` -> ``(...)``, differentiable."""
        z = _as_queries(z, 2, "z", self.bounds)  # checked once for both terms
        value = self._bound(z)
        if self.beta > 0:
            value = value + self.beta * self.scale * self._density_term(z)
        return value
