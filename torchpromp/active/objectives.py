"""Acquisition objectives of Alg 1 (active imitation) and Alg 2 (active intrinsic motivation).

Both are differentiable maps ``(n, q) -> (n,)`` with a ``bounds (2, q)`` attribute, so that
``torchpromp.optim.maximize(obj, obj.bounds, method=...)`` maximises them. Everything that does not
depend on the query (conditioning blocks, eigen-decompositions of the entropy fast path, the PCA
plane, the density rescaling) is computed once, when the objective is built.

Example
-------
>>> obj = ImitationObjective(model)                          # doctest: +SKIP
>>> goal, value = tp.optim.maximize(obj, obj.bounds)          # doctest: +SKIP
"""

from __future__ import annotations

import weakref
from typing import Literal

import torch

from .._validation import as_float_tensor, check_finite, check_last_dim
from ..entropy import EpistemicLowerBound
from ._space import PCAPlane, box_grid, goal_bounds, pca_plane

__all__ = ["ImitationObjective", "IntrinsicObjective", "goal_marginal"]


def _check_alpha(alpha: float) -> float:
    if not 0.0 < float(alpha) < 1.0:
        raise ValueError(f"alpha (Chernoff exponent) must lie in (0, 1); got {alpha!r}")
    return float(alpha)


def _check_beta(beta: float) -> float:
    beta = float(beta)
    if not 0.0 <= beta < float("inf"):
        raise ValueError(f"beta must be a finite number >= 0; got {beta!r}")
    return beta


def _check_density(density: str) -> str:
    if density not in ("log", "raw"):
        raise ValueError(f"density must be 'log' or 'raw'; got {density!r}")
    return density


def _as_queries(x, q: int, name: str, like: torch.Tensor) -> torch.Tensor:
    x = as_float_tensor(x, name, dtype=like.dtype, device=like.device)
    check_last_dim(x, q, name, "query dimension")
    return check_finite(x, name)


def _goal_joint(model, goal_time: int):
    """Predictive over ``[w_robot ; object (x, y) at goal_time]`` and the index ``(2,)`` of the goal dims."""
    joint = model.goal_joint(time=goal_time, block="object", dims=(0, 1), output="robot")
    d = joint.event_shape[-1]
    return joint, torch.tensor([d - 2, d - 1])


#: Alg-1 bounds per fitted predictive (weak keys: freed with the model, new on every refit), so
#: that Alg 3 builds the bound once for the Alg-1 proposal and for EE(W) (eq 20).
_GOAL_BOUNDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _goal_bound(model, goal_time, alpha: float) -> tuple[EpistemicLowerBound, torch.Tensor]:
    """``EpistemicLowerBound`` of ``p(w_robot | goal)`` and the goal index, cached per ``model.predictive_``."""
    key = (goal_time if isinstance(goal_time, int) else tuple(goal_time), alpha)
    try:
        cache = _GOAL_BOUNDS.setdefault(model.predictive_, {})
    except (AttributeError, TypeError):   # duck-typed models without a (weak-referenceable) predictive_
        cache = {}
    if key not in cache:
        joint, goal_index = _goal_joint(model, goal_time)
        cache[key] = (EpistemicLowerBound(joint, goal_index, alpha=alpha), goal_index)
    return cache[key]


def goal_marginal(model, goal_time: int = -1):
    """Marginal predictive ``StudentTMixture`` of the final object (x, y) position, event ``(2,)``."""
    joint, goal_index = _goal_joint(model, goal_time)
    return joint.marginal(goal_index.tolist())


class ImitationObjective:
    """Alg 1: ``g (n, 2) -> H_lower(p_ep(w_robot | final can xy = g))`` (eqs 8–18).

    Parameters
    ----------
    model:
        A fitted ``BayesianProMP`` (anything with ``goal_joint(time, block, dims, output)``
        returning a ``StudentTMixture`` over ``[w_robot ; goal]``, goal dims last).
    goal_space:
        ``((x_min, x_max), (y_min, y_max))``; defaults to the benchmark's goal rectangle.
    goal_time:
        Time step at which the object position is the goal (``-1`` = final step).
    alpha:
        Chernoff exponent of the Kolchinsky–Tracey lower bound (½ = Bhattacharyya).

    Attributes
    ----------
    bounds: (2, 2) the goal box, ``[[x_min, y_min], [x_max, y_max]]``.
    """

    def __init__(self, model, goal_space=None, goal_time: int = -1, alpha: float = 0.5) -> None:
        self.alpha = _check_alpha(alpha)
        self._bound, goal_index = _goal_bound(model, goal_time, self.alpha)
        self.goal_index = goal_index.clone()    # the cached one stays the cache's
        like = self._bound.loc_in
        self.bounds = goal_bounds(goal_space, dtype=like.dtype).to(like.device)

    def __call__(self, goals: torch.Tensor) -> torch.Tensor:
        """Epistemic entropy lower bound at ``goals (..., 2)`` -> ``(...)``, differentiable."""
        return self._bound(_as_queries(goals, 2, "goals", self.bounds))


class IntrinsicObjective:
    r"""Alg 2 / eq 19 in the PCA plane: ``z (n, 2) -> H_lower(p_ep(w_obj | w_robot)) + β c ρ(z)``.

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

    def __init__(self, model, beta: float = 1.0, density: Literal["log", "raw"] = "log",
                 alpha: float = 0.5, n_std: float = 3.0, min_std_ratio: float = 0.05,
                 grid_size: int = 31) -> None:
        self.beta, self.density, self.alpha = _check_beta(beta), _check_density(density), _check_alpha(alpha)
        robot = model.block_index("robot")
        mix = model.predictive_
        self.plane: PCAPlane = pca_plane(model.weights_[:, robot], n_std=n_std, min_std_ratio=min_std_ratio)
        self.bounds = self.plane.bounds
        # the bound restricted to the plane: a query costs O(K² q²), not O(K d_i² + K² d_o d_i)
        self._bound = EpistemicLowerBound(mix, robot, alpha=self.alpha).on_affine_inputs(
            self.plane.mean, self.plane.directions)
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
        """Plane coordinates ``z (..., 2)`` -> robot weights ``(..., 7 M)``."""
        return self.plane.lift(_as_queries(z, 2, "z", self.bounds))

    def entropy(self, z: torch.Tensor) -> torch.Tensor:
        """``H_lower(p_ep(w_obj | w_robot(z)))`` -> ``(...)``."""
        return self._bound(_as_queries(z, 2, "z", self.bounds))

    def density_term(self, z: torch.Tensor) -> torch.Tensor:
        """Log (or raw) density of the robot marginal in the plane at ``z (..., 2)`` -> ``(...)``."""
        log_p = self._plane_density.log_prob(_as_queries(z, 2, "z", self.bounds))
        return log_p if self.density == "log" else log_p.exp()

    def __call__(self, z: torch.Tensor) -> torch.Tensor:
        """The objective of eq 19 at ``z (..., 2)`` -> ``(...)``, differentiable."""
        value = self.entropy(z)
        if self.beta > 0:
            value = value + self.beta * self.scale * self.density_term(z)
        return value
