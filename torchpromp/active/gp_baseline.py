"""Gaussian-process baseline of the paper's related work [30]: regression from goal to ProMP weights.

What a roboticist would pick instead of a Bayesian ProMP: an exact GP (BoTorch ``SingleTaskGP``,
gpytorch underneath) from the *achieved* goal of each demonstration to the weights of the commanded
block, compressed by PCA of the weights (at most ``n_pca`` independent outputs). Its policy is the
posterior mean; its active-learning rules query

- ``"variance"``: the goal of largest total posterior variance of the outputs;
- ``"nipv"``: the goal that most reduces the posterior variance integrated over the goal box
  (BoTorch's ``qNegIntegratedPosteriorVariance``, Monte Carlo points from a Sobol sequence).

Examples
--------
>>> import torch, torchpromp as tp
>>> from torchpromp.active.gp_baseline import GPGoalPolicy
>>> t = torch.linspace(0, 1, 20, dtype=torch.float64)[:, None]
>>> goals = torch.tensor([[-0.5, 0.2], [0.4, -0.3], [0.1, 0.8]], dtype=torch.float64)
>>> demos = torch.stack([torch.cat([t * g, t * g], -1) for g in goals])   # (3, 20, 4): arm, tool
>>> gp = GPGoalPolicy(tp.RBFBasis(n_basis=5, n_steps=20), blocks={"arm": 2, "tool": 2},
...                   output="arm", goal=("tool", (0, 1))).fit(demos)
>>> gp.goal_policy(torch.zeros(4, 2, dtype=torch.float64)).shape         # (n, T, arm width)
torch.Size([4, 20, 2])
"""

from __future__ import annotations

from typing import Literal, Mapping, Sequence

import torch

from .._validation import as_float_tensor, check_finite, check_int
from ..layout import Goal, Layout
from .baselines import seed_from
from .modalities import Modality, Proposal, check_optimizer

__all__ = ["GPGoalPolicy", "GPImitationModality", "gp_query_objective"]


class GPGoalPolicy:
    """Exact GP regression from the achieved goal ``(q,)`` to the ``output`` block's ProMP weights.

    Parameters
    ----------
    basis:
        The ``RBFBasis`` of the trajectories.
    blocks:
        Ordered ``name -> number of state dimensions`` of a trajectory ``(T, D)``.
    output:
        The block whose weights the GP predicts (the commanded one).
    goal:
        A :class:`~torchpromp.Goal` (read at one step), or ``(block, dims)`` at the last step.
    n_pca:
        Largest number of principal components of the weights used as GP outputs.
    seed:
        Seeds the hyper-parameter fit's restarts (same seed, same fit).

    Attributes
    ----------
    goals_: (N, q) achieved goals of the fitted trajectories.
    weights_: (N, n_out) least-squares weights of the ``output`` block.
    gp_: the fitted BoTorch ``SingleTaskGP`` over the PCA coefficients.
    """

    def __init__(
        self,
        basis,
        blocks: Mapping[str, int],
        output: str,
        goal: Goal | tuple[str, Sequence[int]],
        n_pca: int = 8,
        seed: int = 0,
    ) -> None:
        self.basis = basis
        self.layout = Layout(blocks)
        self.blocks = dict(self.layout)
        self.layout.check(output, "output")
        self.goal = Goal.of(goal).validate(self.layout)
        if self.goal.phase is not None or not isinstance(self.goal.step, int):
            raise ValueError(f"goal must be read at one step; got {self.goal!r}")
        self.output = output
        self.n_pca = check_int(n_pca, "n_pca", 1)
        self.seed = check_int(seed, "seed", 0)

    def fit(self, trajectories) -> "GPGoalPolicy":
        """Fit on demonstrations ``(N, T, D)`` (N >= 2): achieved goals -> PCA coefficients of the weights."""
        from botorch.fit import fit_gpytorch_mll
        from botorch.models import SingleTaskGP
        from botorch.models.transforms import Normalize, Standardize
        from gpytorch.mlls import ExactMarginalLogLikelihood

        traj = check_finite(
            as_float_tensor(trajectories, "trajectories", dtype=torch.float64), "trajectories"
        )
        D = self.layout.n_dims
        if traj.dim() != 3 or traj.shape[0] < 2 or traj.shape[-1] != D:
            raise ValueError(
                f"trajectories must be (N, T, {D}) with N >= 2; got shape {tuple(traj.shape)}"
            )
        dims = self.goal.dims
        goal_cols = self.layout.columns(self.goal.block)[list(dims)]
        self.goals_ = traj[:, self.goal.step, goal_cols].clone()
        self.weights_ = self.basis.fit(traj[..., self.layout.columns(self.output)])
        self.mean_ = self.weights_.mean(0)
        centred = self.weights_ - self.mean_
        _, sing, vh = torch.linalg.svd(centred, full_matrices=False)
        keep = max(1, min(self.n_pca, int((sing > 1e-10 * max(float(sing[0]), 1e-300)).sum())))
        self.components_ = vh[:keep]  # (m, n_out)
        coeffs = centred @ self.components_.T  # (N, m)
        lo, hi = self.goals_.min(0).values, self.goals_.max(0).values
        span = torch.where(hi - lo > 0, hi - lo, torch.ones_like(hi))
        with torch.random.fork_rng():
            torch.manual_seed(self.seed)
            gp = SingleTaskGP(
                self.goals_,
                coeffs,
                outcome_transform=Standardize(m=keep),
                input_transform=Normalize(d=len(dims), bounds=torch.stack([lo, lo + span])),
            )
            fit_gpytorch_mll(ExactMarginalLogLikelihood(gp.likelihood, gp))
        self.gp_ = gp.eval()
        return self

    def _check_goals(self, goals) -> torch.Tensor:
        if not hasattr(self, "gp_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError(
                "This GPGoalPolicy is not fitted yet; call fit(trajectories) first"
            )
        g = check_finite(as_float_tensor(goals, "goals", dtype=torch.float64), "goals")
        q = len(self.goal.dims)
        if g.dim() < 1 or g.shape[-1] != q:
            raise ValueError(f"goals must have shape (..., {q}); got {tuple(g.shape)}")
        return g

    def map_weights(self, goals) -> torch.Tensor:
        """Posterior-mean weights of the ``output`` block at ``goals (n, q)`` -> ``(n, n_out)``."""
        g = self._check_goals(goals)
        with torch.no_grad():
            coeffs = self.gp_.posterior(g.reshape(-1, g.shape[-1])).mean
        return (self.mean_ + coeffs @ self.components_).reshape(*g.shape[:-1], -1)

    def goal_policy(self, goals) -> torch.Tensor:
        """Posterior-mean trajectories of the ``output`` block at ``goals (n, q)`` -> ``(n, T, D_out)``."""
        return self.basis.trajectory(self.map_weights(goals))

    def posterior_variance(self, goals) -> torch.Tensor:
        """Total posterior variance of the GP outputs at ``goals (..., q)`` -> ``(...)``, differentiable."""
        g = self._check_goals(goals)
        flat = g.reshape(-1, g.shape[-1])
        return self.gp_.posterior(flat).variance.sum(-1).reshape(g.shape[:-1])


def gp_query_objective(
    model: GPGoalPolicy,
    bounds: torch.Tensor,
    rule: Literal["variance", "nipv"] = "variance",
    n_mc: int = 256,
):
    """The acquisition ``goals (n, q) -> (n,)`` of a GP query rule, for ``torchpromp.optim.maximize``.

    Parameters
    ----------
    model:
        A fitted :class:`GPGoalPolicy`.
    bounds: (2, q)
        The goal box (row 0 lower, row 1 upper).
    rule:
        ``"variance"`` (largest total posterior variance) or ``"nipv"`` (BoTorch's
        ``qNegIntegratedPosteriorVariance`` over ``n_mc`` Sobol points of the box, outputs summed).
    """
    if rule == "variance":
        return model.posterior_variance
    if rule != "nipv":
        raise ValueError(f"rule must be 'variance' or 'nipv'; got {rule!r}")
    from botorch.acquisition.active_learning import qNegIntegratedPosteriorVariance
    from botorch.acquisition.objective import ScalarizedPosteriorTransform
    from torch.quasirandom import SobolEngine

    n_mc = check_int(n_mc, "n_mc", 2)
    q = bounds.shape[-1]
    unit = SobolEngine(q, scramble=True, seed=model.seed).draw(n_mc, dtype=torch.float64)
    points = bounds[0] + unit * (bounds[1] - bounds[0])
    m = model.components_.shape[0]
    transform = ScalarizedPosteriorTransform(weights=torch.ones(m, dtype=torch.float64))
    acq = qNegIntegratedPosteriorVariance(
        model.gp_, mc_points=points, posterior_transform=transform
    )

    def objective(goals: torch.Tensor) -> torch.Tensor:
        return acq(goals.reshape(-1, 1, q)).reshape(goals.shape[:-1])

    return objective


class GPImitationModality(Modality):
    """Ask a demonstrator for the goal a GP query rule picks (the paper's related work [30]).

    The model handed to :meth:`propose` must be a fitted :class:`GPGoalPolicy` (the session's
    ``make_model`` builds one instead of a ``BayesianProMP``). Not meant for Alg 3: the proposal
    carries no most probable ProMP data point (``w_new`` is empty).

    Parameters
    ----------
    oracle:
        Anything with ``demonstrate(goal (q,)) -> (T, D)``.
    bounds: (2, q)
        The goal box.
    rule:
        ``"variance"`` or ``"nipv"`` (see :func:`gp_query_objective`).
    optimizer:
        Method of ``torchpromp.optim.maximize``.
    """

    name = "imitation"
    is_demonstration = True

    def __init__(
        self,
        oracle,
        bounds,
        rule: Literal["variance", "nipv"] = "variance",
        optimizer: str = "newton",
    ) -> None:
        from ..optim import validate_bounds

        if rule not in ("variance", "nipv"):
            raise ValueError(f"rule must be 'variance' or 'nipv'; got {rule!r}")
        self.oracle, self.rule, self.optimizer = oracle, rule, check_optimizer(optimizer)
        self.bounds = validate_bounds(bounds)

    def propose(self, model, generator: torch.Generator) -> Proposal:
        from ..optim import maximize

        if not isinstance(model, GPGoalPolicy):
            raise TypeError(f"model must be a fitted GPGoalPolicy; got {type(model).__name__}")
        goal, value = maximize(
            gp_query_objective(model, self.bounds, self.rule),
            self.bounds,
            method=self.optimizer,
            seed=seed_from(generator),
        )
        return Proposal(self.name, goal.detach(), float(value), self.bounds.new_empty(0))

    def execute(self, proposal: Proposal) -> torch.Tensor:
        return torch.as_tensor(self.oracle.demonstrate(proposal.query))
