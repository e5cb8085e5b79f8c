"""Bayesian probabilistic movement primitive: RBF basis + named state blocks + a BGMM on the weights.

Each demonstration (``T`` steps of ``D`` state dimensions, e.g. 7 robot joints then the can's xyz)
is reduced to its dimension-major ProMP weights ``w`` (``D·M``, docs/concepts.md#promp-basis); a
variational Bayesian
GMM is fitted to the weights with the paper's priors and component rule
(docs/design_choices.md#model), and its
posterior predictive (a Student-t mixture, eq 6–7) is the model. Blocks name contiguous state
dimensions: block ``"robot"`` owns the first ``7·M`` weights, ``"object"`` the next ``3·M``.

Via-point conditioning (docs/concepts.md#conditioning-a-t-mixture): the weights of the output block
and the trajectory value
``A w`` at the via-point (``A`` from :meth:`RBFBasis.via_point_map`) have the joint t-mixture
obtained by pushing the predictive through ``[I_output ; A]``; conditioning that joint on its last
``k`` dimensions is conditioning on the via-point.

Example
-------
>>> import torch, torchpromp as tp
>>> basis = tp.RBFBasis(n_basis=5, n_steps=50)
>>> t = torch.linspace(0, 1, 50, dtype=torch.float64)
>>> demos = torch.stack([torch.stack([a * t, t ** 2, a * t + 1], -1) for a in (0.5, 1.0, 1.5, 2.0)])
>>> model = BayesianProMP(basis, blocks={"robot": 1, "object": 2}).fit(demos)
>>> model.goal_policy(torch.tensor([[1.2, 1.0]])).shape
torch.Size([1, 50, 1])
"""

from __future__ import annotations

import json
import numbers
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np
import torch

from ._io import atomic_write
from ._validation import (DEFAULT_DTYPE, as_float_tensor, as_index, check_finite, check_int,
                          check_last_dim)
from .basis import RBFBasis
from .trajectory import TrajectoryDistribution, TrajectoryMoments
from .viapoints import ViaPoint, stack_via_points

if TYPE_CHECKING:  # the BGMM (a scikit-learn estimator) is imported on first use
    from .bgmm import BayesianGMM

__all__ = ["BayesianProMP", "DEFAULT_BLOCKS", "default_task", "paper_n_components", "bic_n_components"]

#: The default layout of a :class:`BayesianProMP`: the paper's Panda throw (7 joints, then can xyz).
DEFAULT_BLOCKS = {"robot": 7, "object": 3}
_DEFAULT_GOAL = ("object", (0, 1))
_DEFAULT_GOAL_BOUNDS = ((0.35, -0.3), (1.5, 0.3))  # the Panda throw's goal rectangle, (2, 2)

_FORMAT = "torchpromp.BayesianProMP"
_FORMAT_VERSION = 1


def _time_list(time: Any) -> list:
    """``time`` (a step index or a sequence of them) as a list; floats and booleans are errors."""
    if isinstance(time, torch.Tensor) and time.dim() == 0 and not time.is_floating_point():
        time = time.item()
    if isinstance(time, (bool, np.bool_)) or not isinstance(time, numbers.Integral) and isinstance(
            time, (numbers.Number, torch.Tensor)) and not (isinstance(time, torch.Tensor) and time.dim()):
        raise TypeError(f"time must be an integer step index or a sequence of them; got {time!r}")
    if isinstance(time, numbers.Integral):
        return [int(time)]
    try:
        return list(time)
    except TypeError:
        raise TypeError(f"time must be an integer step index or a sequence of them; got "
                        f"{type(time).__name__}") from None


def paper_n_components(n_demos: int, max_components: int = 5) -> int:
    """The paper's rule (docs/design_choices.md#model): at most 5 components, strictly fewer than
    the demos when < 6."""
    if n_demos < 2:
        raise ValueError(f"n_demos must be >= 2; got {n_demos}")
    return min(max_components, n_demos - 1) if n_demos < 6 else max_components


def bic_n_components(weights: Any, max_components: int = 5, n_dims: int = 2,
                     random_state: int | None = 0) -> int:
    """Number of components chosen from the data: BIC of Gaussian mixtures on principal components.

    The rule (named "pca-bic" in the docs):

    1. project the ``N`` centred weight vectors on their first ``q = min(n_dims, N - 2)`` principal
       components (default ``q = 2``);
    2. fit full-covariance Gaussian mixtures there (``sklearn.mixture.GaussianMixture``, 3 k-means
       initialisations, seeded) with ``K = 1 … K_max``,
       ``K_max = min(max_components, N - 1, N // (q + 1))`` (every component keeps ``q + 1`` demos
       to estimate a covariance from), each covariance floored at 0.3 times the mean variance per
       direction of the weights (the level of structure-free scatter);
    3. return the ``K`` of lowest BIC (ties: the smaller). Fewer than 4 demos give 1.

    In the full ``D·M``-dimensional weight space a BIC is meaningless with few demos (a covariance
    has ``d(d+1)/2`` parameters); the projection keeps the directions where separate movement
    styles show, and the floor stops a few demos in a small cluster from faking a component.

    Parameters
    ----------
    weights: (N, d)
        ProMP weights of the demonstrations.
    """
    from sklearn.mixture import GaussianMixture

    W = as_float_tensor(weights, "weights", dtype=DEFAULT_DTYPE)
    if W.dim() != 2 or W.shape[0] < 2:
        raise ValueError(f"weights must have shape (N >= 2, d); got {tuple(W.shape)}")
    N = W.shape[0]
    q = min(n_dims, N - 2, W.shape[1])
    if q < 1 or N < 4:
        return 1
    X = W - W.mean(0)
    _, S, Vh = torch.linalg.svd(X, full_matrices=False)
    if float(S[0]) <= 1e-12 * max(1.0, float(W.abs().max())):
        return 1  # all demos equal
    Z = (X @ Vh[:q].T).numpy()
    floor = 0.3 * float((S**2).sum() / N / min(W.shape))
    best, best_bic = 1, float("inf")
    for K in range(1, max(1, min(max_components, N - 1, N // (q + 1))) + 1):
        gm = GaussianMixture(K, covariance_type="full", reg_covar=floor, n_init=3,
                             random_state=random_state).fit(Z)
        bic = gm.bic(Z)
        if bic < best_bic - 1e-9:
            best, best_bic = K, bic
    return best


def default_task(model: Any = None):
    """The :class:`~torchpromp.Task` that the defaults of :class:`BayesianProMP` were made for.

    The paper's Panda throw (``torchpromp.sim.panda_throw_task()`` has the same layout, with its
    limits and data sources): robot block ``"robot"``, goal the final ``(x, y)`` of block
    ``"object"`` in the goal rectangle ``[[0.35, -0.3], [1.5, 0.3]]`` (m), with the blocks and steps
    of ``model`` (a fitted or unfitted model; by default 7 + 3 dims and 639 steps). The active
    layer uses it when it is given no task; a new task should build its own
    :class:`~torchpromp.Task`.
    """
    from .task import Task

    blocks = dict(getattr(model, "blocks", DEFAULT_BLOCKS))
    basis = getattr(model, "basis", None)
    n_steps = 639 if basis is None else basis.n_steps
    if _DEFAULT_GOAL[0] not in blocks or "robot" not in blocks:
        raise ValueError(f"the model's blocks {list(blocks)} are not the default layout "
                         "(robot, object): pass task=torchpromp.Task(...) describing them")
    box = torch.tensor(_DEFAULT_GOAL_BOUNDS, dtype=DEFAULT_DTYPE)
    return Task(blocks=blocks, robot="robot", goal=_DEFAULT_GOAL, goal_bounds=box, n_steps=n_steps)


class BayesianProMP:
    r"""ProMP with a variational Bayesian GMM over its weights (paper Section III).

    Parameters
    ----------
    basis:
        The :class:`RBFBasis` shared by all state dimensions.
    blocks:
        Ordered mapping ``name -> number of state dimensions``; the state of a trajectory is the
        concatenation of the blocks in this order. Without it the paper's
        ``{"robot": 7, "object": 3}`` is assumed, and fitting data of any other width raises a
        ``ValueError`` asking for blocks.
    n_components:
        Number of BGMM components; ``None`` applies the paper's rule :func:`paper_n_components`
        (at most 5, strictly fewer than the demonstrations when there are fewer than 6);
        ``"bic"`` chooses it from the data by :func:`bic_n_components` (for your own tasks).
    covariance_prior, mean_precision_prior:
        BGMM priors; the paper's 0.1²·I (given as the float 0.01) and 1e-4.
    random_state:
        Seed of the BGMM initialisation (k-means): the same seed gives the same fit.
    **bgmm_options:
        Any other :class:`BayesianGMM` parameter (``weight_concentration_prior_type``, ``tol``, ``n_init``,
        ``warm_start``, …); sklearn's defaults otherwise.

    Attributes
    ----------
    weights_: (N, D·M)
        Least-squares ProMP weights of the demonstrations, dimension-major.
    bgmm_:
        The fitted :class:`BayesianGMM`.
    predictive_:
        Its posterior predictive :class:`~torchpromp.distributions.StudentTMixture` over all ``D·M`` weights.
    n_components_:
        Number of components used.
    """

    def __init__(self, basis: RBFBasis, blocks: Mapping[str, int] | Sequence[tuple[str, int]] | None = None,
                 n_components: int | None = None, covariance_prior: Any = 0.01, mean_precision_prior: float = 1e-4,
                 random_state: int | None = 0, **bgmm_options: Any) -> None:
        if not isinstance(basis, RBFBasis):
            raise TypeError(f"basis must be an RBFBasis; got {type(basis).__name__}")
        self._blocks_given = blocks is not None
        if blocks is not None and not isinstance(blocks, Mapping):
            names = [item[0] if isinstance(item, (tuple, list)) and len(item) == 2 else item for item in blocks]
            repeated = sorted({str(n) for n in names if names.count(n) > 1})
            if repeated:
                raise ValueError(f"blocks has repeated names {repeated}; each block name must be unique")
        blocks = dict(DEFAULT_BLOCKS) if blocks is None else dict(blocks)
        if not blocks:
            raise ValueError("blocks must name at least one block of state dimensions")
        for name, size in blocks.items():
            if not isinstance(name, str):
                raise TypeError(f"blocks must map names (str) to sizes; got the key {name!r}")
            blocks[name] = check_int(size, f"blocks[{name!r}]", 1)
        if n_components is not None and n_components != "bic":
            what = 'n_components (None for the paper\'s rule, "bic" for the data\'s)'
            n_components = check_int(n_components, what, 1)
        self.basis = basis
        self.blocks = blocks
        self.n_components = n_components
        self.covariance_prior = covariance_prior
        self.mean_precision_prior = mean_precision_prior
        self.random_state = random_state
        self.bgmm_options = dict(bgmm_options)
        from .bgmm import BayesianGMM

        BayesianGMM(**self.bgmm_options)  # unknown option names fail here, not at fit time
        self._joint_cache: dict = {}

    def __repr__(self) -> str:
        return (f"BayesianProMP({self.basis!r}, blocks={self.blocks}, n_components={self.n_components}, "
                f"covariance_prior={self.covariance_prior!r}, mean_precision_prior={self.mean_precision_prior!r}, "
                f"random_state={self.random_state!r})")

    # ------------------------------------------------------------------ layout
    @property
    def n_dims(self) -> int:
        """Total number of state dimensions ``D``."""
        return sum(self.blocks.values())

    def _check_block(self, name: str, what: str = "block") -> str:
        if name not in self.blocks:
            raise ValueError(f"{what} {name!r} does not exist; valid block names are {list(self.blocks)}")
        return name

    def block_dims(self, name: str) -> torch.LongTensor:
        """State dimensions of block ``name`` (e.g. ``robot`` -> 0 … 6)."""
        self._check_block(name)
        offset = 0
        for key, size in self.blocks.items():
            if key == name:
                return torch.arange(offset, offset + size)
            offset += size
        raise AssertionError  # unreachable

    def block_index(self, name: str) -> torch.LongTensor:
        """Weight indices of block ``name``: ``dims × M`` contiguous entries (dimension-major layout)."""
        dims = self.block_dims(name)
        M = self.basis.n_basis
        return torch.arange(int(dims[0]) * M, (int(dims[-1]) + 1) * M)

    # ------------------------------------------------------------------ fitting
    def _check_trajectories(self, trajectories: Any) -> torch.Tensor:
        if isinstance(trajectories, (list, tuple)) and trajectories and not isinstance(trajectories[0], (int, float)):
            shapes = {tuple(torch.as_tensor(t).shape) for t in trajectories}
            if len(shapes) > 1:
                raise ValueError(f"trajectories must all have the same shape (T, D) (equal lengths); got shapes "
                                 f"{sorted(shapes)}")
            trajectories = torch.stack([as_float_tensor(t, "trajectories", dtype=DEFAULT_DTYPE) for t in trajectories])
        traj = as_float_tensor(trajectories, "trajectories", dtype=self.basis.dtype, device=self.basis.device)
        if traj.dim() != 3:
            raise ValueError(f"trajectories must have shape (N, T, D); got {tuple(traj.shape)}")
        N, T, D = traj.shape
        if N < 2:
            raise ValueError(f"trajectories must hold at least 2 demonstrations; got {N}")
        if T != self.basis.n_steps:
            raise ValueError(f"trajectories must have T = basis.n_steps = {self.basis.n_steps} "
                             f"steps; "
                             f"got {T} (to fit demos of other lengths pass a list of (T_i, D) "
                             f"arrays, and times=… if stamped)")
        if D != self.n_dims:
            raise ValueError(f"trajectories must have D = {self.n_dims} state dimensions (blocks {self.blocks}); got {D}")
        return check_finite(traj, "trajectories")

    def fit(self, trajectories: Any, times: Sequence[Any] | None = None) -> "BayesianProMP":
        """Fit demonstrations: equal-length ``(N, T, D)`` on the basis's step grid, or as recorded.

        Parameters
        ----------
        trajectories:
            A tensor / array ``(N, n_steps, D)`` (fitted on the step grid, as before), or a list of
            ``N`` arrays ``(T_i, D)`` of any lengths (each spread over phase ``[0, 1]``).
        times:
            Optional list of ``N`` arrays ``(T_i,)`` of strictly increasing time stamps, in seconds
            or as phases; each demo's are normalised to ``[0, 1]`` by its own start and end
            (:meth:`RBFBasis.fit_demos`), and their spans are kept as :attr:`durations_`.

        Raises
        ------
        ValueError
            Naming the demo's index for a demo with NaN, fewer than 2 samples, the wrong width or
            non-increasing time stamps.
        """
        self._check_width(trajectories)
        if times is None and not self._is_recorded(trajectories):
            weights = self.basis.fit(self._check_trajectories(trajectories))
            durations = None
        else:
            demos = list(trajectories)
            if len(demos) < 2:
                raise ValueError(
                    f"trajectories must hold at least 2 demonstrations; got {len(demos)}")
            weights = self.basis.fit_demos(demos, times)
            spans = [as_float_tensor(t, "times") for t in times] if times is not None else None
            durations = None if spans is None else torch.tensor(
                [float(t[-1] - t[0]) for t in spans], dtype=self.basis.dtype)
        self.fit_weights(weights)
        self.durations_ = durations
        return self

    def _is_recorded(self, trajectories: Any) -> bool:
        """True for a list of demos that are not all ``(n_steps, D)`` (other or unequal lengths)."""
        if not isinstance(trajectories, (list, tuple)) or not trajectories:
            return False
        shapes = {tuple(getattr(t, "shape", None) or torch.as_tensor(t).shape)
                  for t in trajectories}
        return len(shapes) > 1 or any(len(sh) == 2 and sh[0] != self.basis.n_steps for sh in shapes)

    def _check_width(self, trajectories: Any) -> None:
        """Without blocks, only the paper's 10-wide state is assumed: ask for blocks otherwise."""
        if self._blocks_given:
            return
        listed = isinstance(trajectories, (list, tuple)) and trajectories
        first = trajectories[0] if listed else trajectories
        shape = getattr(first, "shape", None)
        if shape is not None and len(shape) >= 1 and shape[-1] != self.n_dims:
            raise ValueError(f"blocks were not given, and the default (the paper's robot 7 + "
                             f"object 3, D = 10 "
                             f"state dimensions) does not match the data's {shape[-1]}: pass "
                             f"blocks={{name: n_dims, ...}} in state order, e.g. "
                             f"blocks={{'state': {shape[-1]}}}, "
                             f"or load named columns with torchpromp.demos")

    @property
    def duration_(self) -> float | None:
        """Mean demo duration (s) when fitted with time stamps, else ``None`` (phase units)."""
        durations = getattr(self, "durations_", None)
        return None if durations is None else float(durations.mean())

    def fit_weights(self, weights: Any) -> "BayesianProMP":
        """Fit the BGMM to ProMP weights ``(N, D·M)`` directly (e.g. weights of executed movements)."""
        W = as_float_tensor(weights, "weights", dtype=self.basis.dtype, device=self.basis.device)
        n_weights = self.n_dims * self.basis.n_basis
        if W.dim() != 2 or W.shape[-1] != n_weights:
            raise ValueError(f"weights must have shape (N, {n_weights}); got {tuple(W.shape)}")
        if W.shape[0] < 2:
            raise ValueError(f"weights must hold at least 2 demonstrations; got {W.shape[0]}")
        check_finite(W, "weights")
        if self.n_components is None:
            K = paper_n_components(W.shape[0])
        elif self.n_components == "bic":
            K = bic_n_components(W, random_state=self.random_state)
        else:
            K = self.n_components
        if K > W.shape[0]:
            raise ValueError(f"n_components = {K} must be <= the number of demonstrations {W.shape[0]}")
        previous = getattr(self, "bgmm_", None)
        if self.bgmm_options.get("warm_start") and previous is not None and previous.n_components == K:
            bgmm = previous  # continue from the previous fit (Alg 3's refits)
        else:
            bgmm = self._new_bgmm(K)
        self._set_fit(W.clone(), bgmm.fit(W))
        return self

    def _new_bgmm(self, n_components: int, **options: Any) -> BayesianGMM:
        from .bgmm import BayesianGMM

        options = {**self.bgmm_options, **options}
        return BayesianGMM(n_components=n_components, covariance_prior=self.covariance_prior,
                           mean_precision_prior=self.mean_precision_prior,
                           random_state=self.random_state, **options)

    def refit_predictive(self, weights: Any):
        """Predictive of BGMMs fitted to ``weights (..., N, D·M)`` with this model's settings, seed.

        The fit :meth:`fit_weights` would make (same priors, options, seed and component rule) for
        each batch entry — in one batched fit — without changing this model: what Alg 3 needs to
        score many hypothetical data sets ``W ∪ {w_new}``. ``warm_start`` is not applied (each fit
        starts afresh).

        Returns
        -------
        StudentTMixture
            Over all ``D·M`` weights, batch ``weights.shape[:-2]``.
        """
        W = as_float_tensor(weights, "weights", dtype=self.basis.dtype, device=self.basis.device)
        n_weights = self.n_dims * self.basis.n_basis
        if W.dim() < 2 or W.shape[-1] != n_weights or W.shape[-2] < 2:
            raise ValueError(f"weights must have shape (..., N, {n_weights}) with N >= 2; "
                             f"got {tuple(W.shape)}")
        check_finite(W, "weights")
        n = W.shape[-2]
        K = paper_n_components(n) if self.n_components is None else self.n_components
        if not isinstance(K, int):
            raise ValueError(f"refit_predictive needs a fixed or the paper's component rule; "
                             f"got n_components={self.n_components!r}")
        if K > n:
            raise ValueError(f"n_components = {K} must be <= the number of data points {n}")
        return self._new_bgmm(K, warm_start=False).fit(W).predictive()

    def _set_fit(self, weights: torch.Tensor, bgmm: BayesianGMM) -> None:
        self.weights_ = weights
        self.bgmm_ = bgmm
        self.n_components_ = bgmm.n_components
        self.predictive_ = bgmm.predictive()
        self.durations_ = None
        self._joint_cache = {}

    def _check_fitted(self) -> None:
        if not hasattr(self, "predictive_"):
            from sklearn.exceptions import NotFittedError
            raise NotFittedError("This BayesianProMP is not fitted yet; call fit(trajectories) first")

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> BayesianProMP:
        """Move the basis and the fit to ``device`` and / or ``dtype``, in place (as ``torch.nn.Module.to``).

        The basis is replaced by a moved copy, the BGMM is moved (:meth:`BayesianGMM.to`) and the
        predictive rebuilt from it; conditioning caches are cleared. ``device="cuda"`` without CUDA
        raises a ``ValueError``. Returns ``self``.
        """
        self.basis = self.basis.to(device, dtype)
        if hasattr(self, "predictive_"):
            self.weights_ = self.weights_.to(device=self.basis.device, dtype=self.basis.dtype)
            self.bgmm_.to(self.basis.device, self.basis.dtype)
            self.predictive_ = self.bgmm_.predictive()
        self._joint_cache = {}
        return self

    # ------------------------------------------------------------------ distributions
    def marginal(self, name: str):
        """Predictive t-mixture over the weights of block ``name``."""
        self._check_fitted()
        return self.predictive_.marginal(self.block_index(name))

    def via_point_map(self, time: int | Sequence[int] = -1, block: str = "object",
                      dims: Sequence[int] | int = (0, 1)) -> torch.Tensor:
        """``A (len(time)·len(dims), D·M)``: values of ``dims`` of ``block`` (block-relative) at ``time``."""
        self._check_block(block)
        local = as_index(dims, self.blocks[block], "dims")
        state_dims = self.block_dims(block)[local]
        return self.basis.via_point_map(_time_list(time), state_dims, self.n_dims)

    def goal_map(self, time: int | Sequence[int] = -1, block: str = "object",
                 dims: Sequence[int] | int = (0, 1), output: str | None = "robot") -> torch.Tensor:
        """The goal-conditioning map ``[I_output ; A]`` ``(n_out + k, D·M)``.

        Rows ``I_output`` select the ``output`` block's weights (all ``D·M`` weights for
        ``output=None``), rows ``A`` (:meth:`via_point_map`) give the ``k`` via-point values of
        ``dims`` of ``block`` at ``time``. Pushing a weight distribution through it gives the joint
        whose conditioning on its last ``k`` dimensions is conditioning on the via-point.
        """
        self._check_block(block)
        A = self.via_point_map(time, block, dims)
        if output is None:
            return torch.cat([torch.eye(A.shape[-1], dtype=A.dtype, device=A.device), A], 0)
        self._check_block(output, "output")
        if block == output:
            raise ValueError(f"block and output must differ (a via-point on the output block {output!r} "
                             "makes [I ; A] rank-deficient; condition_on_via_points handles that case); "
                             f"valid blocks are {list(self.blocks)}")
        index = self.block_index(output)
        select = torch.zeros(index.numel(), A.shape[-1], dtype=A.dtype, device=A.device)
        select[torch.arange(select.shape[0]), index] = 1.0
        return torch.cat([select, A], 0)

    def goal_joint(self, time: int | Sequence[int] = -1, block: str = "object",
                   dims: Sequence[int] | int = (0, 1), output: str | None = "robot", noise: float = 0.0):
        """Joint t-mixture of ``[w_output ; A w]``: output-block weights first, the ``k`` via-point
        values last.

        The predictive pushed through :meth:`goal_map`; conditioning it on its last ``k``
        dimensions equals conditioning on the via-point. ``output=None`` keeps all weights — then
        the map is rank-deficient and needs a ``noise > 0`` variance on every output. Cached per
        argument set until the next fit.
        """
        self._check_fitted()
        if output is None and not noise > 0:
            raise ValueError("output=None (all weights) needs noise > 0 (the map [I ; A] is "
                             f"rank-deficient); got noise={noise!r}")
        times = _time_list(time)
        self._check_block(block)
        key = (output, block, tuple(as_index(times, self.basis.n_steps, "time").tolist()),
               tuple(as_index(dims, self.blocks[block], "dims").tolist()), float(noise))
        if key not in self._joint_cache:
            G = self.goal_map(time, block, dims, output)
            self._joint_cache[key] = self.predictive_.affine(G, noise=noise)
        return self._joint_cache[key]

    def condition_on_goal(self, goal: Any, time: int | Sequence[int] = -1, block: str = "object",
                          dims: Sequence[int] | int = (0, 1), output: str = "robot", part: str = "full"):
        """Conditional t-mixture of the ``output`` weights given the via-point value(s).

        :meth:`goal_joint` (cached) conditioned on its last ``k`` dimensions, as the acquisitions
        condition it: the same conditional as :meth:`condition_on_via_points` restricted to the
        ``output`` block (tested equal to 1e-9), computed in the joint's arithmetic, on which the
        experiments' numbers depend bit for bit.

        Parameters
        ----------
        goal: (..., k)
            Values of ``dims`` of ``block`` at ``time`` (``k = len(time)·len(dims)``), a batch of queries.
        part:
            ``"full"``, ``"aleatoric"`` or ``"epistemic"`` (eqs 13–15).

        Returns
        -------
        StudentTMixture
            Over the ``output`` block's weights, batch ``goal.shape[:-1]``.
        """
        joint = self.goal_joint(time, block, dims, output)
        n_out = self.block_index(output).numel()
        k = joint.event_shape[0] - n_out
        goal = as_float_tensor(goal, "goal", dtype=joint.loc.dtype, device=joint.loc.device, min_dim=1)
        if goal.shape[-1] != k:
            raise ValueError(f"goal must have shape (..., {k}) (len(time)·len(dims) via-point values); "
                             f"got {tuple(goal.shape)}")
        if goal.numel() == 0:
            raise ValueError(f"goal is an empty batch (shape {tuple(goal.shape)}); pass at least one")
        check_finite(goal, "goal")
        return joint.condition(torch.arange(n_out, n_out + k), goal, part=part)

    def condition_on_block(self, name: str, weights: Any, output: str | None = None, part: str = "full"):
        """Conditional t-mixture given the weights ``(..., n_name)`` of block ``name``.

        ``output=None`` returns the mixture over all other blocks' weights (in layout order).
        """
        self._check_fitted()
        in_idx = self.block_index(name)
        loc = self.predictive_.loc
        weights = as_float_tensor(weights, "weights", dtype=loc.dtype, device=loc.device, min_dim=1)
        check_last_dim(weights, in_idx.numel(), "weights", f"number of weights of block {name!r}")
        check_finite(weights, "weights")
        if output is None:
            return self.predictive_.condition(in_idx, weights, part=part)
        self._check_block(output, "output")
        if output == name:
            raise ValueError(f"output must differ from the conditioned block {name!r}; valid blocks are "
                             f"{list(self.blocks)}")
        out_idx = self.block_index(output)
        mix = self.predictive_.marginal(torch.cat([out_idx, in_idx]))
        return mix.condition(torch.arange(out_idx.numel(), out_idx.numel() + in_idx.numel()), weights, part=part)

    # ------------------------------------------------------------------ trajectories and via points
    def trajectory_distribution(self) -> TrajectoryDistribution:
        """The predictive over all weights as a :class:`~torchpromp.TrajectoryDistribution`.

        Its :meth:`~torchpromp.TrajectoryDistribution.moments` give mean and covariance of
        position, velocity and acceleration at any phase.
        """
        self._check_fitted()
        return TrajectoryDistribution(self.predictive_, self.basis, self.blocks)

    def trajectory_moments(self, phase: Any, derivative: int = 0, duration: float | None = None,
                           block: str | None = None, min_weight: float = 0.0) -> TrajectoryMoments:
        """Mean ``(n, D)`` and covariance ``(n, D, D)`` of ``q``, ``q̇`` or ``q̈`` at phases.

        ``phase (n,)`` in ``[0, 1]``; ``duration`` (s) makes derivatives per second; it defaults
        to :attr:`duration_` when the model was fitted with time stamps. See
        :meth:`TrajectoryDistribution.moments`.
        """
        duration = self.duration_ if duration is None else duration
        dist = self.trajectory_distribution()
        return dist.moments(phase, derivative, duration, block, min_weight)

    def condition_on_via_points(self, via_points: Sequence[ViaPoint] | ViaPoint,
                                duration: float | None = None) -> TrajectoryDistribution:
        """Condition on any list of via points at once (any blocks, exact by default), batched.

        Parameters
        ----------
        via_points:
            :class:`~torchpromp.viapoints.ViaPoint` s; their ``value`` s may carry a common leading
            batch of value sets ``(...)``.
        duration:
            Seconds for via points given by ``time`` or velocity / acceleration via points
            (default :attr:`duration_`).

        Returns
        -------
        TrajectoryDistribution
            Over all weights, batch ``(...)``; exact via points hold with probability one. Use
            ``.moments(...)``, ``.sample_trajectories(...)``, ``.mode_weights()`` or
            ``.weights_mixture(block)``.

        Examples
        --------
        >>> import torch, torchpromp as tp
        >>> basis = tp.RBFBasis(n_basis=8, n_steps=50)
        >>> t = torch.linspace(0, 1, 50, dtype=torch.float64)
        >>> demos = [torch.stack([a * t, torch.sin(3 * t) + a], -1)
        ...          for a in (0.5, 1.0, 1.5, 2.0, 2.5)]
        >>> model = tp.BayesianProMP(basis, blocks={"xy": 2}, n_components=1).fit(demos)
        >>> cond = model.condition_on_via_points([tp.ViaPoint("xy", [1.0, 2.0], phase=0.5)])
        >>> mean = cond.moments(torch.tensor([0.5])).mean
        >>> torch.allclose(mean, torch.tensor([[1.0, 2.0]], dtype=torch.float64))
        True
        """
        self._check_fitted()
        duration = self.duration_ if duration is None else duration
        mix = self.predictive_

        def rows_of(vp: ViaPoint):
            self._check_block(vp.block)
            local = vp.resolve_dims(self.blocks[vp.block])
            phase = vp.resolve_phase(self.basis.n_steps, duration)
            seconds = duration if vp.derivative else None
            # the rows depend on the via point's place only: cached (with the goal joints) until
            # the next fit, so repeated calls at one place build them once
            key = ("via point rows", vp.block, local, phase, vp.derivative, seconds)
            if key not in self._joint_cache:
                sizes = list(self.blocks.values())
                start = sum(sizes[:list(self.blocks).index(vp.block)])
                self._joint_cache[key] = self.basis.phase_map(
                    phase, [start + j for j in local], self.n_dims, vp.derivative, seconds)
            return self._joint_cache[key], len(local)

        # checked here once: the rows come from the basis at checked phases, the values and
        # variances from stack_via_points
        A, y, var = stack_via_points(via_points, rows_of, mix.loc.dtype, mix.loc.device)
        exact = A if var is None else A[var == 0]
        if exact.shape[0] >= A.shape[1]:
            raise ValueError(
                f"{exact.shape[0]} exact via-point values determine all {A.shape[1]} weights (no "
                f"freedom is left); use fewer via points or give them a variance")
        noise = 0.0 if exact.shape[0] == A.shape[0] else var
        cond = mix.condition_affine(A, y, noise=noise, validate_args=False)
        return TrajectoryDistribution(cond, self.basis, self.blocks,
                                      constraint=exact if exact.shape[0] else None)

    # ------------------------------------------------------------------ MAP movements
    def map_weights(self, goal: Any, time: int | Sequence[int] = -1, block: str = "object",
                    dims: Sequence[int] | int = (0, 1), output: str = "robot", n_iter: int = 20) -> torch.Tensor:
        """Most probable ``output`` weights ``(..., n_out)`` given the via-point: the mode of the conditional
        mixture, from the best component mean refined by monotone (MM / mean-shift) ascent steps."""
        n_iter = check_int(n_iter, "n_iter", 1)
        return self.condition_on_goal(goal, time, block, dims, output).mode(n_iter=n_iter)

    def map_trajectory(self, goal: Any, time: int | Sequence[int] = -1, block: str = "object",
                       dims: Sequence[int] | int = (0, 1), output: str = "robot", n_iter: int = 20) -> torch.Tensor:
        """Most probable trajectory of the ``output`` block ``(..., T, D_output)`` given the via-point.

        The mode of the conditional weight mixture (:meth:`map_weights`) mapped through the basis; only
        the ``output`` block's state dimensions are returned (7 joints for ``output="robot"``).
        """
        return self.basis.trajectory(self.map_weights(goal, time, block, dims, output, n_iter))

    def goal_policy(self, goals: Any, time: int | Sequence[int] = -1, block: str = "object",
                    dims: Sequence[int] | int = (0, 1), output: str = "robot") -> torch.Tensor:
        """MAP ``output`` trajectories ``(n, T, D_output)`` for goals ``(n, q)``, ``q = len(dims)``.

        The goal is the value of ``dims`` of ``block`` at ``time``; the defaults are the Panda
        throw's final object (x, y) and its 7 joints (a :class:`~torchpromp.Task` gives its own:
        ``model.goal_policy(goals, **task.via_point())``).
        """
        g = as_float_tensor(goals, "goals", dtype=self.basis.dtype, device=self.basis.device)
        q = len(as_index(dims, self.blocks[self._check_block(block)], "dims"))
        if g.dim() != 2 or g.shape[-1] != q:
            raise ValueError(f"goals must have shape (n, {q}) (dims {dims} of block {block!r}); "
                             f"got {tuple(g.shape)}")
        return self.map_trajectory(g, time, block, dims, output)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Write the fitted model to a safetensors file (plain tensors + JSON config), atomically."""
        from safetensors.torch import save

        self._check_fitted()
        bgmm_config, bgmm_tensors = self.bgmm_.get_state()
        tensors = {f"bgmm.{k}": v.detach().cpu().contiguous() for k, v in bgmm_tensors.items()}
        tensors["weights"] = self.weights_.detach().cpu().contiguous()
        if getattr(self, "durations_", None) is not None:
            tensors["durations"] = self.durations_.detach().cpu().contiguous()
        tensors["basis.centers"] = self.basis.centers.detach().cpu().contiguous()
        if not isinstance(self.covariance_prior, (float, int, type(None))):
            tensors["covariance_prior"] = as_float_tensor(self.covariance_prior, "covariance_prior").contiguous()
        config = {
            "format": _FORMAT, "version": _FORMAT_VERSION,
            "blocks": list(self.blocks.items()),
            "basis": {"n_basis": self.basis.n_basis, "n_steps": self.basis.n_steps, "width": self.basis.width,
                      "ridge": self.basis.ridge, "centers_kind": self.basis.centers_kind},
            "n_components": self.n_components,
            "covariance_prior": self.covariance_prior if "covariance_prior" not in tensors else "tensor",
            "mean_precision_prior": self.mean_precision_prior, "random_state": self.random_state,
            "bgmm_options": self.bgmm_options, "bgmm": bgmm_config,
        }
        path = Path(path)
        config_text = json.dumps(config)
        integrity = json.dumps(_integrity_record(config_text, tensors))
        with atomic_write(path, "wb") as handle:
            handle.write(save(tensors, metadata={"config": config_text, "integrity": integrity}))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "BayesianProMP":
        """Read a model written by :meth:`save` (no pickle: safetensors + JSON), verified.

        The file's content hash (per config field and per tensor) is checked before anything is
        built, and the config's sizes are bounded and checked against the tensors; a mismatch
        raises a ``ValueError`` naming the file and the field. Files written before content
        hashes existed load with a ``UserWarning`` (save them again to add one).
        """
        if not isinstance(path, (str, os.PathLike)):
            raise TypeError(f"path must be a str or os.PathLike; got {type(path).__name__}")
        config, tensors = _read_model_file(Path(path))
        _check_model_file(Path(path), config, tensors)
        b = config["basis"]
        basis = RBFBasis(b["n_basis"], b["n_steps"], centers=tensors["basis.centers"], width=b["width"],
                         ridge=b["ridge"])
        basis.centers_kind = b.get("centers_kind", "custom")
        try:
            cov_prior = (tensors["covariance_prior"] if config["covariance_prior"] == "tensor"
                         else config["covariance_prior"])
            model = cls(basis, blocks=dict(config["blocks"]), n_components=config["n_components"],
                        covariance_prior=cov_prior, mean_precision_prior=config["mean_precision_prior"],
                        random_state=config["random_state"], **config["bgmm_options"])
            from .bgmm import BayesianGMM

            bgmm = BayesianGMM.from_state(config["bgmm"],
                                          {k[5:]: v for k, v in tensors.items() if k.startswith("bgmm.")})
        except KeyError as exc:
            raise ValueError(f"{path}: the tensor or config field {exc} is missing") from exc
        model._set_fit(tensors["weights"], bgmm)
        model.durations_ = tensors.get("durations")
        return model


# ---------------------------------------------------------------------- model-file integrity
_MAX_HEADER_BYTES = 16 * 2**20
_MAX_STEPS, _MAX_BASIS = 10**6, 10**4


def _sha256(*chunks: bytes) -> str:
    import hashlib

    digest = hashlib.sha256()
    for chunk in chunks:
        digest.update(chunk)
    return digest.hexdigest()


def _tensor_hash(tensor: torch.Tensor) -> str:
    tensor = tensor.detach().cpu().contiguous()
    raw = tensor.reshape(-1).view(torch.uint8) if tensor.numel() else torch.empty(0, dtype=torch.uint8)
    return _sha256(f"{tensor.dtype}:{tuple(tensor.shape)}:".encode(), raw.numpy().tobytes())


def _config_fields(config: dict) -> dict[str, str]:
    """Hashes of every config field, one level deep (``"basis.width"``), so a mismatch is named."""
    out = {}
    for key, value in config.items():
        items = value.items() if isinstance(value, dict) else [(None, value)]
        for sub, item in items:
            out[key if sub is None else f"{key}.{sub}"] = _sha256(json.dumps(item, sort_keys=True).encode())
    return out


def _integrity_record(config_text: str, tensors: Mapping[str, torch.Tensor]) -> dict:
    return {"algorithm": "sha256", "config": _config_fields(json.loads(config_text)),
            "tensors": {name: _tensor_hash(t) for name, t in sorted(tensors.items())}}


def _read_model_file(path: Path) -> tuple[dict, dict[str, torch.Tensor]]:
    """Header bounds, safetensors parse, config JSON and the content hash; errors name the file."""
    import warnings

    from safetensors import safe_open

    try:
        size = path.stat().st_size
        with open(path, "rb") as handle:
            head = handle.read(8)
    except FileNotFoundError:
        raise FileNotFoundError(f"no model file at {path}") from None
    except IsADirectoryError:
        raise ValueError(f"path {path} is a folder, not a model file") from None
    header_bytes = int.from_bytes(head, "little") if len(head) == 8 else -1
    if header_bytes < 2 or header_bytes > min(_MAX_HEADER_BYTES, size - 8):
        raise ValueError(f"{path} is not a saved BayesianProMP: truncated or not a safetensors file "
                         f"(header of {header_bytes} bytes in a file of {size})")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            names = list(f.keys())  # a safetensors handle, not a dict
            tensors = {name: f.get_tensor(name) for name in names}
    except Exception as exc:  # safetensors raises its own SafetensorError / OSError types
        raise ValueError(f"{path} is not a readable safetensors model file (truncated or corrupt: "
                         f"{exc})") from exc
    if "config" not in meta:
        raise ValueError(f"{path} is not a saved BayesianProMP (no config metadata)")
    try:
        config = json.loads(meta["config"])
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: the config metadata is not valid JSON ({exc.msg} at character "
                         f"{exc.pos})") from exc
    if not isinstance(config, dict):
        raise ValueError(f"{path}: the config metadata must be a JSON object")  # noqa: TRY004
    if config.get("format") != _FORMAT or config.get("version") != _FORMAT_VERSION:
        raise ValueError(f"{path} has format {config.get('format')!r} v{config.get('version')}; "
                         f"expected {_FORMAT!r} v{_FORMAT_VERSION}")
    if "integrity" not in meta:
        warnings.warn(f"{path} carries no content hash (written by an older torchpromp); loaded "
                      "without an integrity check — save it again to add one", UserWarning, stacklevel=3)
        return config, tensors
    try:
        record = json.loads(meta["integrity"])
        stored_config, stored_tensors = dict(record["config"]), dict(record["tensors"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: the integrity record is unreadable ({exc})") from exc
    actual = _integrity_record(meta["config"], tensors)
    for kind, stored, now in (("config field", stored_config, actual["config"]),
                              ("tensor", stored_tensors, actual["tensors"])):
        for name in sorted(set(stored) | set(now)):
            if stored.get(name) != now.get(name):
                what = "is missing" if name not in now else ("was added" if name not in stored
                                                             else "fails its content hash")
                raise ValueError(f"{path}: {kind} {name!r} {what}; the file was damaged or edited "
                                 "after it was saved")
    return config, tensors


def _check_model_file(path: Path, config: dict, tensors: dict[str, torch.Tensor]) -> None:
    """Config sizes bounded and consistent with the tensors, before anything is allocated."""
    def fail(field: str, problem: str):
        raise ValueError(f"{path}: {field} {problem}")

    for name in ("weights", "basis.centers", "bgmm.means_"):
        if name not in tensors:
            fail(f"tensor {name!r}", "is missing")
    for key in ("blocks", "basis", "n_components", "covariance_prior", "mean_precision_prior",
                "random_state", "bgmm_options", "bgmm"):
        if key not in config:
            fail(f"config field {key!r}", "is missing")
    b = config["basis"]
    if not isinstance(b, dict):
        fail("config field 'basis'", "must be an object")
    for key, top in (("n_basis", _MAX_BASIS), ("n_steps", _MAX_STEPS)):
        value = b.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= top:
            fail(f"config field 'basis.{key}'", f"must be an integer in [1, {top}]; got {value!r}")
    for key in ("width", "ridge"):
        if isinstance(b.get(key), bool) or not isinstance(b.get(key), (int, float)):
            fail(f"config field 'basis.{key}'", f"must be a number; got {b.get(key)!r}")
    blocks = config["blocks"]
    if (not isinstance(blocks, list) or not blocks
            or not all(isinstance(x, list) and len(x) == 2 and isinstance(x[0], str)
                       and isinstance(x[1], int) and not isinstance(x[1], bool) and x[1] >= 1
                       for x in blocks)):
        fail("config field 'blocks'", f"must be a list of [name, size >= 1] pairs; got {blocks!r}")
    n_weights = b["n_basis"] * sum(x[1] for x in blocks)
    if tuple(tensors["basis.centers"].shape) != (b["n_basis"],):
        fail("tensor 'basis.centers'", f"has shape {tuple(tensors['basis.centers'].shape)}; config "
                                       f"basis.n_basis = {b['n_basis']}")
    weights = tensors["weights"]
    if weights.dim() != 2 or weights.shape[1] != n_weights:
        fail("tensor 'weights'", f"has shape {tuple(weights.shape)}; expected (N, {n_weights}) from the "
                                 "config's blocks and basis.n_basis")
    means = tensors["bgmm.means_"]
    if means.dim() < 2 or means.shape[-1] != n_weights:
        fail("tensor 'bgmm.means_'", f"has shape {tuple(means.shape)}; expected (K, {n_weights})")
    for name, tensor in tensors.items():
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            fail(f"tensor {name!r}", "holds NaN or infinite values")
