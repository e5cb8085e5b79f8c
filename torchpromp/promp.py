"""Bayesian probabilistic movement primitive: RBF basis + named state blocks + a BGMM on the weights.

Each demonstration (``T`` steps of ``D`` state dimensions, e.g. a robot's joints then an object's xyz)
is reduced to its dimension-major ProMP weights ``w`` (``D·M``, docs/concepts.md#promp-basis); a
variational Bayesian
GMM is fitted to the weights with priors taken from the data and a number of components chosen
from them (docs/concepts.md#priors-and-units; the paper's settings: :data:`PAPER_MODEL`), and its
posterior predictive (a Student-t mixture, eq 6–7) is the model. Blocks name contiguous state
dimensions (a :class:`~torchpromp.layout.Layout`): with blocks ``{"arm": 7, "ball": 3}``, block
``"arm"`` owns the first ``7·M`` weights, ``"ball"`` the next ``3·M``.

Via-point conditioning (docs/concepts.md#conditioning-a-t-mixture): the weights of the output block
and the trajectory value
``A w`` at the via-point (``A`` from :meth:`RBFBasis.via_point_map`) have the joint t-mixture
obtained by pushing the predictive through ``[I_output ; A]``; conditioning that joint on its last
``k`` dimensions is conditioning on the via-point.

Examples
--------
>>> import torch, torchpromp as tp
>>> basis = tp.RBFBasis(n_basis=5, n_steps=50)
>>> t = torch.linspace(0, 1, 50, dtype=torch.float64)
>>> demos = torch.stack([torch.stack([a * t, t ** 2, a * t + 1], -1) for a in (0.5, 1.0, 1.5, 2.0)])
>>> model = tp.BayesianProMP(basis, blocks={"arm": 1, "ball": 2}).fit(demos)
>>> goal = tp.Goal("ball", dims=(0, 1), step=-1)      # the ball's final position
>>> model.goal_policy(torch.tensor([[1.2, 1.0]]), goal, output="arm").shape
torch.Size([1, 50, 1])
"""

from __future__ import annotations

import math
import numbers
import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np
import torch

from ._validation import (
    DEFAULT_DTYPE,
    as_float_tensor,
    as_index,
    check_finite,
    check_int,
    check_last_dim,
)
from .basis import RBFBasis, normalised_phases
from .layout import Goal, Layout
from .trajectory import TrajectoryDistribution, TrajectoryMoments
from .viapoints import ViaPoint, check_via_points, stack_values, stack_variances

if TYPE_CHECKING:  # the BGMM (a scikit-learn estimator) is imported on first use
    from .bgmm import BayesianGMM

__all__ = [
    "BayesianProMP",
    "COMPONENT_RULES",
    "PAPER_MODEL",
    "STATE_BLOCK",
    "bic_labels",
    "bic_n_components",
    "paper_n_components",
]

#: The one block of a :class:`BayesianProMP` given no blocks: all ``D`` state dims of its data.
STATE_BLOCK = "state"

#: Most via-point places (sets of via points) whose conditioning is kept prepared per model.
_VIA_CACHE_SIZE = 64

#: Default of ``output=`` in the goal methods: the task's robot block (given with a Task).
_NO_OUTPUT: Any = type("TaskRobot", (), {"__repr__": lambda self: "<the task's robot block>"})()


def _warn_phase_units() -> None:
    warnings.warn(
        "derivatives are per unit of phase (the whole movement = 1), not per second: the "
        "model was fitted without time stamps; fit with times=… or pass a duration",
        UserWarning,
        stacklevel=3,
    )


def _warn_if_milliseconds(times: Sequence[torch.Tensor]) -> None:
    """Warn where time stamps look like milliseconds: a span over 1000 in integer steps."""
    for i, t in enumerate(times):
        span = float(t[-1] - t[0])
        if span > 1000 and bool((t == t.round()).all()):
            warnings.warn(
                f"times[{i}] spans {span:g} in integer steps: it looks like milliseconds, "
                f"but durations_ and derivatives take the stamps as seconds (velocities "
                f"would be 1000x too small); pass times / 1000",
                UserWarning,
                stacklevel=3,
            )
            return


#: The paper's model, as :class:`BayesianProMP` keywords: its component rule
#: (:func:`paper_n_components`) and priors — ``W₀⁻¹ = 0.1²·I`` and an absolute ``reg_covar`` in
#: squared data units (made for metres and radians), ``β₀ = 1e-4``. The experiments use it:
#: ``BayesianProMP(basis, blocks, **PAPER_MODEL)``.
PAPER_MODEL = {
    "n_components": "paper",
    "covariance_prior": 0.01,
    "mean_precision_prior": 1e-4,
    "reg_covar": 1e-6,
}
#: The component rules ``n_components`` takes by name (``None`` means ``"bic"``).
COMPONENT_RULES = ("bic", "paper")


def paper_n_components(n_demos: int, max_components: int = 5) -> int:
    """The paper's rule (docs/design_choices.md#model): at most 5 components, strictly fewer than
    the demos when < 6.

    It can give a component a single demo (5 components for 6 demos), whose predictive then has
    ``df = 2`` and infinite variance: the default rule is :func:`bic_n_components`.
    """
    if n_demos < 2:
        raise ValueError(f"n_demos must be >= 2; got {n_demos}")
    return min(max_components, n_demos - 1) if n_demos < 6 else max_components


def bic_labels(
    weights: Any, max_components: int | None = None, n_dims: int = 2, random_state: int | None = 0
) -> tuple[int, np.ndarray]:
    """The number of components chosen by :func:`bic_n_components`, and each demo's component.

    Returns
    -------
    K:
        The number of components, ``1 <= K <= N // 2``.
    labels: (N,)
        ``0 … K − 1``, every label held by at least 2 demos.
    """
    from sklearn.mixture import GaussianMixture
    from threadpoolctl import threadpool_limits

    W = as_float_tensor(weights, "weights", dtype=DEFAULT_DTYPE)
    if W.dim() != 2 or W.shape[0] < 2:
        raise ValueError(f"weights must have shape (N >= 2, d); got {tuple(W.shape)}")
    N = W.shape[0]
    k_max = (
        N // 2
        if max_components is None
        else min(check_int(max_components, "max_components", 1), N // 2)
    )
    n_dims = check_int(n_dims, "n_dims", 1)
    best: tuple[int, np.ndarray] = (1, np.zeros(N, dtype=np.int64))
    if N < 4 or min(n_dims, N - 2, W.shape[1]) < 1:
        return best
    X = W - W.mean(0)
    _, S, Vh = torch.linalg.svd(X, full_matrices=False)
    if float(S[0]) <= 1e-12 * float(W.abs().max()):
        return best  # all demos equal
    scores = (X @ Vh.T).cpu().numpy()
    variances = (S**2 / N).cpu().numpy()[: min(N - 1, W.shape[1])]  # per principal direction
    fits: dict = {}

    def mixture(K: int, q: int, floor: float) -> tuple[float, np.ndarray]:
        if (K, q, floor) not in fits:
            Z = scores[:, :q]
            gm = GaussianMixture(
                K, covariance_type="full", reg_covar=floor, n_init=3, random_state=random_state
            ).fit(Z)
            fits[K, q, floor] = (gm.bic(Z), gm.predict(Z))
        return fits[K, q, floor]

    worse = 0
    with threadpool_limits(1):  # tiny problems: threads only contend (10x slower on 2 busy cores)
        for K in range(2, k_max + 1):
            q = min(max(n_dims, K - 1), N - 2, scores.shape[1])
            # the scatter that the best model so far calls noise: beyond its K_best − 1 directions
            floor = 0.3 * float(variances[min(best[0] - 1, len(variances) - 1) :].mean())
            bic, labels = mixture(K, q, floor)
            if (
                bic < mixture(best[0], q, floor)[0] - 1e-9
                and np.bincount(labels, minlength=K).min() >= 2
            ):
                best, worse = (K, labels), 0
            else:
                worse += 1
                if worse == 2:  # rejected twice in a row: larger K only fit noise
                    break
    return best


def bic_n_components(
    weights: Any, max_components: int | None = None, n_dims: int = 2, random_state: int | None = 0
) -> int:
    """Number of components chosen from the data: BIC of Gaussian mixtures on principal components.

    The default rule of :class:`BayesianProMP` (``n_components=None`` or ``"bic"``):

    1. project the ``N`` centred weight vectors on their principal components;
    2. for ``K = 2, 3, …`` up to ``min(max_components, N // 2)`` (default ``N // 2``), fit
       full-covariance Gaussian mixtures (``sklearn.mixture.GaussianMixture``, 3 k-means
       initialisations, seeded) of ``K`` and of the best ``K`` so far on the first
       ``q = min(max(n_dims, K − 1), N − 2)`` components (``K`` separate styles span ``K − 1``
       directions; default ``n_dims = 2``), each covariance floored at 0.3 times the mean variance
       of the weights along the principal directions beyond the best model's first
       ``K_best − 1`` (the scatter that it calls noise: for ``K_best = 1`` all of them); ``K``
       becomes the best if its BIC is lower there and every one of its components holds at
       least 2 demos;
    3. stop after two ``K`` in a row that were not better, and return the best (from 1). Fewer than
       4 demos give 1.

    So no component holds a single demo (whose predictive would have infinite variance), and the
    rule depends on the weights' units only through their ratios: ``c·weights`` give the same ``K``.
    In the full ``D·M``-dimensional weight space a BIC is meaningless with few demos (a covariance
    has ``d(d+1)/2`` parameters); the projection keeps the directions where separate movement
    styles show, and the floor stops a few demos in a small cluster from faking a component.
    :func:`bic_labels` also returns the demos' components, from which :class:`BayesianProMP`
    starts its fit.

    Parameters
    ----------
    weights: (N, d)
        ProMP weights of the demonstrations.
    max_components:
        Largest ``K`` tried (``None``: ``N // 2``).
    n_dims:
        Principal components kept, ``q``.
    random_state:
        Seed of the mixtures' k-means initialisations.
    """
    return bic_labels(weights, max_components, n_dims, random_state)[0]


class BayesianProMP:
    r"""ProMP with a variational Bayesian GMM over its weights (paper Section III).

    Parameters
    ----------
    basis:
        The :class:`RBFBasis` shared by all state dimensions.
    blocks:
        Ordered mapping ``name -> number of state dimensions`` (or a list of ``(name, size)``
        pairs, or a list of names, one dim each: ``["x", "y"]``); the state of a trajectory is the
        concatenation of the blocks in this order. Without it the layout comes from the data:
        :meth:`fit` on ``D``-wide demos makes one block :data:`STATE_BLOCK` (``"state"``) of
        width ``D`` (:meth:`fit_weights` on ``(N, D·M)`` weights likewise).
    n_components:
        Number of BGMM components, or a rule: ``None`` or ``"bic"`` (default) chooses it from the
        data by :func:`bic_n_components` (1 to ``N // 2``, at least 2 demos per component; the fit
        starts from the demos' components found there); ``"paper"`` applies the paper's rule
        :func:`paper_n_components` (at most 5, strictly fewer than the demos when fewer than 6).
    covariance_prior:
        W₀⁻¹ of the BGMM, in squared weight units (the trajectories' units squared):
        ``None`` (default) takes it from the data, ``v̄·I`` with ``v̄`` the mean per-dimension
        variance of the demos' weights, so that the fit does not depend on the units; also
        ``"diagonal"``, ``"empirical"``, a float ``c`` (``c·I``) or a matrix
        (:class:`BayesianGMM`). The paper's 0.1²·I is in :data:`PAPER_MODEL`.
    mean_precision_prior:
        β₀ (unitless): how many demos' worth of weight the prior mean (the demos' mean) has;
        the paper's 1e-4 (default) leaves each component's mean at its demos' mean.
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
    durations_: (N,) or None
        Each demo's duration (the span of its time stamps) when fitted with ``times``.
    residual_variance_: float or None
        Mean squared residual of the demos' least-squares fits (squared data units), per sample
        and dim; the default observation noise of :meth:`log_likelihood`. ``None`` after
        :meth:`fit_weights`.
    """

    def __init__(
        self,
        basis: RBFBasis,
        blocks: Mapping[str, int] | Sequence[tuple[str, int]] | None = None,
        n_components: int | str | None = None,
        covariance_prior: Any = None,
        mean_precision_prior: float = 1e-4,
        random_state: int | None = 0,
        **bgmm_options: Any,
    ) -> None:
        if not isinstance(basis, RBFBasis):
            raise TypeError(f"basis must be an RBFBasis; got {type(basis).__name__}")
        self.layout: Layout | None = None if blocks is None else Layout(blocks)
        if n_components is not None and n_components not in COMPONENT_RULES:
            what = f"n_components (a number, None or one of the rules {COMPONENT_RULES})"
            n_components = check_int(n_components, what, 1)
        self.basis = basis
        self.n_components = n_components
        self.covariance_prior = covariance_prior
        self.mean_precision_prior = mean_precision_prior
        self.random_state = random_state
        self.bgmm_options = dict(bgmm_options)
        from .bgmm import BayesianGMM

        BayesianGMM(**self.bgmm_options)  # unknown option names fail here, not at fit time
        self._clear_caches()

    def __repr__(self) -> str:
        return (
            f"BayesianProMP({self.basis!r}, blocks={self.blocks}, n_components={self.n_components}, "
            f"covariance_prior={self.covariance_prior!r}, mean_precision_prior={self.mean_precision_prior!r}, "
            f"random_state={self.random_state!r})"
        )

    # ------------------------------------------------------------------ layout
    @property
    def blocks(self) -> dict[str, int] | None:
        """The blocks ``name -> width`` in state order (a copy of :attr:`layout`; None before a
        model given no blocks is fitted)."""
        return None if self.layout is None else dict(self.layout)

    @property
    def n_dims(self) -> int:
        """Total number of state dimensions ``D``."""
        return self._layout().n_dims

    def _layout(self) -> Layout:
        """The layout, or ``ValueError`` for a model given no blocks and not fitted yet."""
        if self.layout is None:
            raise ValueError(
                "this model was given no blocks: its layout comes from the data it is "
                "fitted to; fit it first, or pass blocks={name: width, ...}"
            )
        return self.layout

    def _infer_layout(self, width: int) -> None:
        """Given no blocks: one block :data:`STATE_BLOCK` of the data's ``width`` state dims."""
        if self.layout is None:
            self.layout = Layout({STATE_BLOCK: check_int(width, "state width", 1)})

    def _check_block(self, name: str, what: str = "block") -> str:
        return self._layout().check(name, what)

    def block_dims(self, name: str) -> torch.LongTensor:
        """State dimensions of block ``name`` (its columns in a trajectory, :meth:`Layout.columns`)."""
        return self._layout().columns(name)

    def block_index(self, name: str) -> torch.LongTensor:
        """Weight indices of block ``name``: ``dims × M`` contiguous entries (dimension-major layout)."""
        return self._layout().weight_index(name, self.basis.n_basis)

    # ------------------------------------------------------------------ fitting
    def _check_trajectories(self, trajectories: Any) -> torch.Tensor:
        if (
            isinstance(trajectories, (list, tuple))
            and trajectories
            and not isinstance(trajectories[0], (int, float))
        ):
            shapes = {tuple(torch.as_tensor(t).shape) for t in trajectories}
            if len(shapes) > 1:
                raise ValueError(
                    f"trajectories must all have the same shape (T, D) (equal lengths); got shapes "
                    f"{sorted(shapes)}"
                )
            trajectories = torch.stack(
                [as_float_tensor(t, "trajectories", dtype=DEFAULT_DTYPE) for t in trajectories]
            )
        traj = as_float_tensor(
            trajectories, "trajectories", dtype=self.basis.dtype, device=self.basis.device
        )
        if traj.dim() != 3:
            raise ValueError(f"trajectories must have shape (N, T, D); got {tuple(traj.shape)}")
        N, T, D = traj.shape
        if N < 2:
            raise ValueError(f"trajectories must hold at least 2 demonstrations; got {N}")
        if T != self.basis.n_steps:
            raise ValueError(
                f"trajectories must have T = basis.n_steps = {self.basis.n_steps} "
                f"steps; "
                f"got {T} (to fit demos of other lengths pass a list of (T_i, D) "
                f"arrays, and times=… if stamped)"
            )
        if D != self.n_dims:
            raise ValueError(
                f"trajectories must have D = {self.n_dims} state dimensions (blocks {self.blocks}); got {D}"
            )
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
            Naming the demo's index for a demo with NaN, fewer than 2 samples, the wrong width
            (a demo in ``(D, T)`` layout is named as such) or non-increasing time stamps.

        Warns
        -----
        UserWarning
            Where time stamps look like milliseconds (a span over 1000 in integer steps): the
            durations and derivatives take them as seconds.
        """
        self._check_layout(trajectories, times)
        if times is None and not self._is_recorded(trajectories):
            weights = self.basis.fit(self._check_trajectories(trajectories))
            durations = None
        else:
            demos = list(trajectories)
            if len(demos) < 2:
                raise ValueError(
                    f"trajectories must hold at least 2 demonstrations; got {len(demos)}"
                )
            weights = self.basis.fit_demos(demos, times)
            spans = [as_float_tensor(t, "times") for t in times] if times is not None else None
            durations = (
                None
                if spans is None
                else torch.tensor([float(t[-1] - t[0]) for t in spans], dtype=self.basis.dtype)
            )
            if spans is not None:
                _warn_if_milliseconds(spans)
        self.fit_weights(weights)
        self.durations_ = durations
        squares = [
            (self.basis.trajectory_at(w, p) - v).square()
            for w, (v, p, _) in zip(weights, self._recorded(trajectories, times))
        ]
        self.residual_variance_ = float(
            sum(q.sum() for q in squares) / sum(q.numel() for q in squares)
        )
        return self

    def _is_recorded(self, trajectories: Any) -> bool:
        """True for a list of demos that are not all ``(n_steps, D)`` (other or unequal lengths)."""
        if not isinstance(trajectories, (list, tuple)) or not trajectories:
            return False
        shapes = {
            tuple(getattr(t, "shape", None) or torch.as_tensor(t).shape) for t in trajectories
        }
        return len(shapes) > 1 or any(len(sh) == 2 and sh[0] != self.basis.n_steps for sh in shapes)

    def _check_layout(self, trajectories: Any, times: Sequence[Any] | None = None) -> None:
        """Each demo ``(T_i, D)`` with ``D = n_dims``: a transposed ``(D, T_i)`` demo gets a hint,
        and a model given no blocks takes its layout from the first demo."""
        if isinstance(trajectories, (list, tuple)):
            shapes = [tuple(getattr(t, "shape", None) or np.shape(t)) for t in trajectories]
        else:
            shape = tuple(getattr(trajectories, "shape", None) or np.shape(trajectories))
            shapes = [shape[1:]] * shape[0] if len(shape) == 3 else []
        if self.layout is None and shapes and len(shapes[0]) == 2:
            self._infer_layout(shapes[0][1])
        D = self.n_dims
        for i, shape in enumerate(shapes):
            if len(shape) != 2 or shape[1] == D:
                continue
            n_stamps = None if times is None or i >= len(times) else len(times[i])
            if shape[0] == D and n_stamps in (None, shape[1]):
                raise ValueError(
                    f"demos[{i}] has shape {shape}: it looks like (D, T) layout, {D} state "
                    f"dims in rows and {shape[1]} samples in columns; pass each demo as (T, D), "
                    f"e.g. [demo.T for demo in demos]"
                )
            raise ValueError(
                f"demos[{i}] has {shape[1]} columns, but the blocks "
                f"{self.blocks} have D = {D} state dims; every demo needs shape "
                f"(T_i, {D})"
            )

    @property
    def duration_(self) -> float | None:
        """Mean demo duration (s) when fitted with time stamps, else ``None`` (phase units)."""
        durations = getattr(self, "durations_", None)
        return None if durations is None else float(durations.mean())

    def fit_weights(self, weights: Any) -> "BayesianProMP":
        """Fit the BGMM to ProMP weights ``(N, D·M)`` directly (e.g. weights of executed movements)."""
        W = as_float_tensor(weights, "weights", dtype=self.basis.dtype, device=self.basis.device)
        M = self.basis.n_basis
        if self.layout is None and W.dim() == 2 and W.shape[-1] % M == 0 and W.shape[-1]:
            self._infer_layout(W.shape[-1] // M)
        n_weights = self.n_dims * M
        if W.dim() != 2 or W.shape[-1] != n_weights:
            raise ValueError(f"weights must have shape (N, {n_weights}); got {tuple(W.shape)}")
        if W.shape[0] < 2:
            raise ValueError(f"weights must hold at least 2 demonstrations; got {W.shape[0]}")
        check_finite(W, "weights")
        resp = None
        if self.n_components in (None, "bic"):
            K, labels = bic_labels(W, random_state=self.random_state)
            resp = torch.nn.functional.one_hot(torch.as_tensor(labels), K).to(W)
        elif self.n_components == "paper":
            K = paper_n_components(W.shape[0])
        else:
            K = self.n_components
        if K > W.shape[0]:
            raise ValueError(
                f"n_components = {K} must be <= the number of demonstrations {W.shape[0]}"
            )
        previous = getattr(self, "bgmm_", None)
        if (
            self.bgmm_options.get("warm_start")
            and previous is not None
            and previous.n_components == K
        ):
            bgmm, resp = previous, None  # continue from the previous fit (Alg 3's refits)
        else:
            bgmm = self._new_bgmm(K)
        self._set_fit(W.clone(), bgmm.fit(W, init_resp=resp))
        return self

    def _new_bgmm(self, n_components: int, **options: Any) -> BayesianGMM:
        from .bgmm import BayesianGMM

        options = {**self.bgmm_options, **options}
        return BayesianGMM(
            n_components=n_components,
            covariance_prior=self.covariance_prior,
            mean_precision_prior=self.mean_precision_prior,
            random_state=self.random_state,
            **options,
        )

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
            raise ValueError(
                f"weights must have shape (..., N, {n_weights}) with N >= 2; got {tuple(W.shape)}"
            )
        check_finite(W, "weights")
        n = W.shape[-2]
        if self.n_components in (None, "bic"):
            raise ValueError(
                f"refit_predictive needs a fixed number or the paper's component rule "
                f"(each data set would choose its own K); got n_components={self.n_components!r}"
            )
        K = paper_n_components(n) if self.n_components == "paper" else self.n_components
        if K > n:
            raise ValueError(f"n_components = {K} must be <= the number of data points {n}")
        return self._new_bgmm(K, warm_start=False).fit(W).predictive()

    def _set_fit(self, weights: torch.Tensor, bgmm: BayesianGMM) -> None:
        self.weights_ = weights
        self.bgmm_ = bgmm
        self.n_components_ = bgmm.n_components
        self.predictive_ = bgmm.predictive()
        self.durations_ = None
        self.residual_variance_ = None
        self._clear_caches()

    def _clear_caches(self) -> None:
        """Forget what was prepared from the predictive (goal joints, via-point observations):
        a new fit, a move to another device or dtype, or construction."""
        self._joint_cache: dict = {}
        self._via_cache: dict = {}

    def _check_fitted(self) -> None:
        if not hasattr(self, "predictive_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError(
                "This BayesianProMP is not fitted yet; call fit(trajectories) first"
            )

    def to(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> BayesianProMP:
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
        self._clear_caches()
        return self

    # ------------------------------------------------------------------ distributions
    def marginal(self, name: str):
        """Predictive t-mixture over the weights of block ``name``."""
        self._check_fitted()
        return self.predictive_.marginal(self.block_index(name))

    def _goal_spec(
        self, goal: Any, output: Any = None, need_output: bool = True
    ) -> tuple[Goal, Any]:
        """``(goal validated against the layout, output block)`` from a :class:`Goal` (or a
        ``(block, dims)`` pair) or a :class:`~torchpromp.Task` (its ``goal`` and, by default, its
        ``robot`` block)."""
        task_output = _NO_OUTPUT
        if not isinstance(goal, (Goal, tuple, list)):
            spec = getattr(goal, "goal", None)
            if not isinstance(spec, Goal):
                raise TypeError(
                    f"goal must be a torchpromp.Goal, a (block, dims) pair or a "
                    f"torchpromp.Task; got {type(goal).__name__}"
                )
            goal, task_output = spec, goal.robot
        goal = Goal.of(goal).validate(self._layout())
        if output is _NO_OUTPUT:
            output = task_output
        if need_output and output is _NO_OUTPUT:
            raise TypeError(
                "output (the block whose weights are returned) must be given with a "
                "Goal; a Task gives its robot block"
            )
        if output is not None and output is not _NO_OUTPUT:
            self.layout.check(output, "output")
            if output == goal.block:
                raise ValueError(
                    f"the goal block and output must differ (a via-point on the "
                    f"output block {output!r} makes [I ; A] rank-deficient; "
                    f"condition_on_via_points handles that case); valid blocks are "
                    f"{list(self.blocks)}"
                )
        return goal, output

    def _goal_key(self, goal: Goal) -> tuple:
        """The goal's place, steps resolved (``-1`` and ``T − 1`` are one key)."""
        phases = goal.phases()
        where = (
            ("phase", tuple(phases))
            if phases is not None
            else ("step", tuple(as_index(goal.steps(), self.basis.n_steps, "goal step").tolist()))
        )
        return goal.block, goal.dims, where

    def via_point_map(self, goal: Any) -> torch.Tensor:
        """``A (k, D·M)``: the goal's values from the weights, ``k = goal.size`` (step- or phase-major).

        ``goal`` is a :class:`~torchpromp.Goal` (or a ``(block, dims)`` pair, at the last step) or
        a :class:`~torchpromp.Task` (its goal).
        """
        goal, _ = self._goal_spec(goal, need_output=False)
        state_dims = self.layout.columns(goal.block)[list(goal.dims)]
        phases = goal.phases()
        if phases is not None:
            return self.basis.phase_map(
                torch.tensor(phases, dtype=self.basis.dtype), state_dims, self.n_dims
            )
        return self.basis.via_point_map(goal.steps(), state_dims, self.n_dims)

    def goal_map(self, goal: Any, output: str | None = _NO_OUTPUT) -> torch.Tensor:
        """The goal-conditioning map ``[I_output ; A]`` ``(n_out + k, D·M)``.

        Rows ``I_output`` select the ``output`` block's weights (all ``D·M`` weights for
        ``output=None``), rows ``A`` (:meth:`via_point_map`) give the ``k`` values of the goal.
        Pushing a weight distribution through it gives the joint whose conditioning on its last
        ``k`` dimensions is conditioning on the goal.

        Parameters
        ----------
        goal:
            A :class:`~torchpromp.Goal` or a :class:`~torchpromp.Task` (its goal).
        output:
            A block name, or ``None`` for all weights; by default the task's robot block (it must
            be given with a :class:`~torchpromp.Goal`).
        """
        goal, output = self._goal_spec(goal, output)
        A = self.via_point_map(goal)
        if output is None:
            return torch.cat([torch.eye(A.shape[-1], dtype=A.dtype, device=A.device), A], 0)
        index = self.block_index(output)
        select = torch.zeros(index.numel(), A.shape[-1], dtype=A.dtype, device=A.device)
        select[torch.arange(select.shape[0]), index] = 1.0
        return torch.cat([select, A], 0)

    def goal_joint(self, goal: Any, output: str | None = _NO_OUTPUT, noise: float = 0.0):
        """Joint t-mixture of ``[w_output ; A w]``: output-block weights first, the ``k`` goal
        values last.

        The predictive pushed through :meth:`goal_map` (``goal``, ``output`` as there);
        conditioning it on its last ``k`` dimensions equals conditioning on the goal.
        ``output=None`` keeps all weights — then the map is rank-deficient and needs a
        ``noise > 0`` variance on every output. Cached per argument set until the next fit.
        """
        self._check_fitted()
        goal, output = self._goal_spec(goal, output)
        if output is None and not noise > 0:
            raise ValueError(
                "output=None (all weights) needs noise > 0 (the map [I ; A] is "
                f"rank-deficient); got noise={noise!r}"
            )
        key = (output, *self._goal_key(goal), float(noise))
        if key not in self._joint_cache:
            G = self.goal_map(goal, output)
            self._joint_cache[key] = self.predictive_.affine(G, noise=noise)
        return self._joint_cache[key]

    def condition_on_goal(
        self, values: Any, goal: Any, output: str = _NO_OUTPUT, part: str = "full"
    ):
        """Conditional t-mixture of the ``output`` weights given the goal's values.

        :meth:`goal_joint` (cached) conditioned on its last ``k`` dimensions, as the acquisitions
        condition it: the same conditional as :meth:`condition_on_via_points` restricted to the
        ``output`` block (tested equal to 1e-9), computed in the joint's arithmetic, on which the
        experiments' numbers depend bit for bit.

        Parameters
        ----------
        values: (..., k)
            The goal's values (``k = goal.size``), a batch of queries.
        goal:
            A :class:`~torchpromp.Goal` or a :class:`~torchpromp.Task` (its goal).
        output:
            The block whose weights are returned; by default the task's robot block (it must be
            given with a :class:`~torchpromp.Goal`).
        part:
            ``"full"``, ``"aleatoric"`` or ``"epistemic"`` (eqs 13–15).

        Returns
        -------
        StudentTMixture
            Over the ``output`` block's weights, batch ``values.shape[:-1]``.
        """
        goal, output = self._goal_spec(goal, output)
        if output is None:
            raise ValueError("output must name a block here (None, all weights, is for goal_joint)")
        joint = self.goal_joint(goal, output)
        n_out = self.block_index(output).numel()
        k = joint.event_shape[0] - n_out
        values = as_float_tensor(
            values, "values", dtype=joint.loc.dtype, device=joint.loc.device, min_dim=1
        )
        if values.shape[-1] != k:
            raise ValueError(
                f"values must have shape (..., {k}) (the goal's {k} values: "
                f"{len(goal.dims)} dims of block {goal.block!r} per step); "
                f"got {tuple(values.shape)}"
            )
        if values.numel() == 0:
            raise ValueError(
                f"values is an empty batch (shape {tuple(values.shape)}); pass at least one"
            )
        check_finite(values, "values")
        return joint.condition(torch.arange(n_out, n_out + k), values, part=part)

    def condition_on_block(
        self, name: str, weights: Any, output: str | None = None, part: str = "full"
    ):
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
            raise ValueError(
                f"output must differ from the conditioned block {name!r}; valid blocks are "
                f"{list(self.blocks)}"
            )
        out_idx = self.block_index(output)
        mix = self.predictive_.marginal(torch.cat([out_idx, in_idx]))
        return mix.condition(
            torch.arange(out_idx.numel(), out_idx.numel() + in_idx.numel()), weights, part=part
        )

    # ------------------------------------------------------------------ trajectories and via points
    def trajectory_distribution(self) -> TrajectoryDistribution:
        """The predictive over all weights as a :class:`~torchpromp.TrajectoryDistribution`.

        Its :meth:`~torchpromp.TrajectoryDistribution.moments` give mean and covariance of
        position, velocity and acceleration at any phase.
        """
        self._check_fitted()
        return TrajectoryDistribution(self.predictive_, self.basis, self.layout)

    def trajectory_moments(
        self,
        phase: Any,
        derivative: int = 0,
        duration: float | None = None,
        block: str | None = None,
        min_weight: float = 0.0,
    ) -> TrajectoryMoments:
        """Mean ``(n, D)`` and covariance ``(n, D, D)`` of ``q``, ``q̇`` or ``q̈`` at phases.

        ``phase (n,)`` in ``[0, 1]``; ``duration`` (s) makes derivatives per second; it defaults
        to :attr:`duration_` when the model was fitted with time stamps. A model fitted without
        time stamps and given no ``duration`` gives derivatives per unit of phase (the whole
        movement is one unit): a ``UserWarning`` says so, and the result's ``units`` reads
        ``"data units per unit phase"``. See :meth:`TrajectoryDistribution.moments`.
        """
        duration = self.duration_ if duration is None else duration
        if derivative and duration is None:
            _warn_phase_units()
        dist = self.trajectory_distribution()
        return dist.moments(phase, derivative, duration, block, min_weight)

    def condition_on_via_points(
        self, via_points: Sequence[ViaPoint] | ViaPoint, duration: float | None = None
    ) -> TrajectoryDistribution:
        """Condition on any list of via points at once (any blocks, exact by default), batched.

        What does not depend on the values (the basis rows at the via points, ``A S Aᵀ`` and its
        Cholesky factor per component: :meth:`StudentTMixture.observation`) is prepared once per
        set of via-point places and kept with the model (the 64 most recent, until the next fit),
        so conditioning again at the same places on other values only whitens the values.

        Parameters
        ----------
        via_points:
            :class:`~torchpromp.viapoints.ViaPoint` s; their ``value`` s may carry a common leading
            batch of value sets ``(...)``.
        duration:
            Duration (s) of the movement being conditioned: via points given by ``time`` are in
            its own clock (``phase = time / duration``), velocity / acceleration via points are
            per second of it. Default :attr:`duration_` (the mean of the demos' durations); to
            condition on a particular demo's own times, pass that demo's duration.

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
        via_points = check_via_points(via_points)
        mix = self.predictive_
        dtype, device = mix.loc.dtype, mix.loc.device
        places = tuple(self._via_point_place(vp, duration) for vp in via_points)
        sizes = [len(place[1]) for place in places]
        var = stack_variances(via_points, sizes, dtype, device)
        # everything but the values depends on the via points' places (and variances) only:
        # prepared once per place until the next fit, so repeated calls at one place only whiten
        # their values
        key = (places, None if var is None else tuple(var.tolist()))
        prepared = self._via_cache.pop(key, None)  # re-inserted below: the newest entry
        if prepared is None or prepared[0].mixture is not mix:  # (a predictive set by hand)
            prepared = self._prepare_via_points(places, var)
            while len(self._via_cache) >= _VIA_CACHE_SIZE:
                del self._via_cache[next(iter(self._via_cache))]  # the least recently used
        self._via_cache[key] = prepared
        observation, constraint = prepared
        y = stack_values(via_points, sizes, dtype, device)
        cond = observation.condition(y, validate_args=False)
        return TrajectoryDistribution(cond, self.basis, self.layout, constraint=constraint)

    def _via_point_place(self, vp: ViaPoint, duration: float | None) -> tuple:
        """``(block, block-relative dims, phase, derivative, seconds or None)`` of a via point,
        checked against the layout and the basis (``duration`` None: :attr:`duration_`, read only
        where a time or a derivative needs it)."""
        self._check_block(vp.block)
        local = vp.resolve_dims(self.layout[vp.block])
        if duration is None and (vp.time is not None or vp.derivative):
            duration = self.duration_
        phase = vp.resolve_phase(self.basis.n_steps, duration)
        return vp.block, local, phase, vp.derivative, duration if vp.derivative else None

    def _prepare_via_points(self, places: tuple, var: torch.Tensor | None):
        """``(AffineObservation of the predictive, exact rows or None)`` for via points at
        ``places`` with variances ``var (k,)`` (None: all exact)."""
        rows = []
        for block, local, phase, derivative, seconds in places:
            start = self.layout.offset(block)
            rows.append(
                self.basis.phase_map(
                    phase, [start + j for j in local], self.n_dims, derivative, seconds
                )
            )
        A = rows[0] if len(rows) == 1 else torch.cat(rows, 0)
        exact = A if var is None else A[var == 0]
        if exact.shape[0] >= A.shape[1]:
            raise ValueError(
                f"{exact.shape[0]} exact via-point values determine all {A.shape[1]} weights (no "
                f"freedom is left); use fewer via points or give them a variance"
            )
        noise = 0.0 if exact.shape[0] == A.shape[0] else var
        # the rows come from the basis at checked phases, the variances are checked
        observation = self.predictive_.observation(A, noise=noise, validate_args=False)
        return observation, exact if exact.shape[0] else None

    # ------------------------------------------------------------------ MAP movements
    def map_weights(
        self, values: Any, goal: Any, output: str = _NO_OUTPUT, n_iter: int = 20
    ) -> torch.Tensor:
        """Most probable ``output`` weights ``(..., n_out)`` given the goal's ``values (..., k)``: the
        mode of :meth:`condition_on_goal`, from the best component mean refined by monotone
        (MM / mean-shift) ascent steps."""
        n_iter = check_int(n_iter, "n_iter", 1)
        return self.condition_on_goal(values, goal, output).find_mode(n_iter=n_iter)

    def map_trajectory(
        self, values: Any, goal: Any, output: str = _NO_OUTPUT, n_iter: int = 20
    ) -> torch.Tensor:
        """Most probable trajectory of the ``output`` block ``(..., T, D_output)`` given the goal's
        ``values (..., k)``.

        The mode of the conditional weight mixture (:meth:`map_weights`) mapped through the basis; only
        the ``output`` block's state dimensions are returned (a task's robot block by default).
        """
        return self.basis.trajectory(self.map_weights(values, goal, output, n_iter))

    def goal_policy(self, goals: Any, goal: Any, output: str = _NO_OUTPUT) -> torch.Tensor:
        """MAP ``output`` trajectories ``(n, T, D_output)`` for goal values ``goals (n, k)``.

        ``goal`` says where they are read (a :class:`~torchpromp.Goal` or a
        :class:`~torchpromp.Task`: ``model.goal_policy(goals, task)`` gives the task's robot
        movements).
        """
        spec, _ = self._goal_spec(goal, output, need_output=False)
        g = as_float_tensor(goals, "goals", dtype=self.basis.dtype, device=self.basis.device)
        if g.dim() != 2 or g.shape[-1] != spec.size:
            raise ValueError(
                f"goals must have shape (n, {spec.size}) (dims {spec.dims} of block "
                f"{spec.block!r}); got {tuple(g.shape)}"
            )
        if g.shape[0] == 0:
            raise ValueError("goals must hold n >= 1 goals; got an empty batch")
        return self.map_trajectory(check_finite(g, "goals"), goal, output)

    # ------------------------------------------------------------------ recorded trajectories
    def _recorded(
        self,
        trajectories: Any,
        times: Sequence[Any] | None,
    ) -> list[tuple[torch.Tensor, torch.Tensor, float | None]]:
        """Each demo as ``(values (T_i, D), phases (T_i,), duration or None)``, by the rule of :meth:`fit`."""
        if isinstance(trajectories, (torch.Tensor, np.ndarray)) and trajectories.ndim == 2:
            trajectories = [trajectories]
            times = None if times is None else [times]
        self._check_layout(trajectories, times)
        demos = list(trajectories)
        if times is not None and len(times) != len(demos):
            raise ValueError(
                f"times must be None or hold one array per demo ({len(demos)}); got {len(times)}"
            )
        out = []
        for i, (values, phase) in enumerate(self.basis.demo_phases(demos, times, "trajectories")):
            if values.shape[-1] != self.n_dims:
                raise ValueError(
                    f"trajectories[{i}] must have shape (T_i >= 2, D = {self.n_dims}); "
                    f"got {tuple(values.shape)}"
                )
            duration = None
            if times is not None:
                stamps = as_float_tensor(times[i], f"times[{i}]", dtype=DEFAULT_DTYPE)
                duration = float(stamps[-1] - stamps[0])
            out.append((values, phase, duration))
        return out

    def _noise(self, noise: float | None) -> float:
        if noise is None:
            noise = getattr(self, "residual_variance_", None)
            if noise is None:
                raise ValueError(
                    "noise=None uses residual_variance_, which only a fit(trajectories) "
                    "sets; pass noise=<observation variance in squared data units>"
                )
        if not (isinstance(noise, numbers.Real) and math.isfinite(noise) and noise >= 0):
            raise ValueError(
                f"noise must be a finite variance >= 0 (squared data units) or None; got {noise!r}"
            )
        return float(noise)

    def log_likelihood(
        self,
        trajectories: Any,
        times: Sequence[Any] | None = None,
        noise: float | None = None,
        per_step: bool = False,
    ) -> torch.Tensor:
        r"""Log density of recorded trajectories under the model, one value per demo.

        Demo ``i`` (``T_i`` samples of ``D`` dims, flattened step-major to ``y_i (T_i·D,)``) is
        placed at its phases ``s_i`` by the rule of :meth:`fit` (its own time stamps normalised
        by its start and end; without ``times``, ``T_i`` phases spread evenly over ``[0, 1]``).
        With ``Ψ_i = basis.phase_map(s_i, all dims)`` ``(T_i·D, D·M)`` the density is the
        posterior predictive Student-t mixture over the weights pushed through the basis, plus
        observation noise in each component's scale:

        ``p(y_i) = Σ_k π_k t(y_i | Ψ_i m_k, Ψ_i S_k Ψ_iᵀ + noise·I, ν_k)``

        (``π_k, m_k, S_k, ν_k`` of :attr:`predictive_`; the noise shares the component's t mixing
        variable, as in :meth:`StudentTMixture.affine`). It is a density in data units (a model
        whose fit scales with the data shifts it by ``-T_i·D·log c`` when the data are scaled by
        ``c``): compare values only in the same units.

        Parameters
        ----------
        trajectories:
            ``N`` demos ``(T_i, D)`` (a list, or an array ``(N, T, D)``), or one ``(T, D)``.
        times:
            ``None`` or ``N`` arrays ``(T_i,)`` of strictly increasing time stamps.
        noise:
            Observation variance (squared data units) added to every sample and dim; ``None``
            (default) uses :attr:`residual_variance_`, the least-squares residual of the demos
            the model was fitted to. ``0`` is allowed only where ``Ψ_i S_k Ψ_iᵀ`` is full rank
            (``T_i <= M`` samples).
        per_step:
            Divide each demo's value by its number of samples ``T_i`` (nats per time step).

        Returns
        -------
        torch.Tensor: (N,)
        """
        self._check_fitted()
        noise = self._noise(noise)
        dist, out = self.trajectory_distribution(), []
        for i, (values, phase, _) in enumerate(self._recorded(trajectories, times)):
            if noise == 0 and values.shape[0] > self.basis.n_basis:
                raise ValueError(
                    f"trajectories[{i}] has {values.shape[0]} samples, more than the "
                    f"{self.basis.n_basis} basis functions: without noise its density "
                    f"is singular; pass noise > 0 (or None for residual_variance_)"
                )
            value = dist.log_prob_trajectory(values, phase, noise)
            out.append(value / values.shape[0] if per_step else value)
        return torch.stack(out)

    def score(
        self, trajectories: Any, times: Sequence[Any] | None = None, noise: float | None = None
    ) -> float:
        """Mean over the demos of :meth:`log_likelihood` (scikit-learn's ``score`` convention)."""
        return float(self.log_likelihood(trajectories, times, noise).mean())

    def reconstruct(
        self, trajectories: Any, times: Sequence[Any] | None = None, derivative: int = 0
    ) -> list[torch.Tensor]:
        """Each demo's least-squares ProMP fit evaluated at its own samples.

        The weights are those :meth:`fit` computes (:meth:`RBFBasis.fit_demos`, phases by the
        same rule); a demo that lies in the span of the basis is returned unchanged.

        Parameters
        ----------
        trajectories, times:
            As in :meth:`log_likelihood`.
        derivative:
            0 (positions), 1 or 2: per second of the demo's own duration with ``times``, per unit
            phase without (a ``UserWarning`` says so).

        Returns
        -------
        list of torch.Tensor: (T_i, D)
        """
        demos = self._recorded(trajectories, times)
        if derivative and times is None:
            _warn_phase_units()
        weights = self.basis.fit_demos([v for v, _, _ in demos], [s for _, s, _ in demos])
        return [
            self.basis.trajectory_at(w, s, derivative, d) for w, (_, s, d) in zip(weights, demos)
        ]

    def sample_trajectories(
        self,
        n: int,
        times: Any = None,
        derivative: int = 0,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Trajectories ``(n, T, D)`` drawn from the predictive, at the given time stamps.

        ``times (T,)`` are the stamps of the movement to draw, by the rule of :meth:`fit`: phases
        from its own start and end, derivatives per second of its duration
        ``times[-1] - times[0]``. ``None`` gives the basis's ``n_steps`` evenly spaced phases and
        derivatives per second of :attr:`duration_` (per unit phase, with a ``UserWarning``, for
        a model fitted without times). Reproducible with ``generator``.
        """
        self._check_fitted()
        if times is None:
            phase = torch.linspace(0.0, 1.0, self.basis.n_steps, dtype=self.basis.dtype)
            duration = self.duration_
            if derivative and duration is None:
                _warn_phase_units()
        else:
            stamps = as_float_tensor(times, "times", dtype=DEFAULT_DTYPE)
            phase = normalised_phases(stamps, "times").to(self.basis.dtype)
            duration = float(stamps[-1] - stamps[0])
        return self.trajectory_distribution().sample_trajectories(
            n, phase, derivative, duration, generator
        )

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Write the fitted model to a safetensors file (plain tensors + JSON config), atomically.

        The format and its checks are described in :mod:`torchpromp.model_file`; a failed write
        (a full disk) raises an ``OSError`` naming the file and leaves any previous file intact.
        """
        from . import model_file

        return model_file.save(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "BayesianProMP":
        """Read a model written by :meth:`save` (no pickle: safetensors + JSON), verified.

        Before anything is built, the file's size, its content hash (per config field and per
        tensor), the type and range of every config field, products that size later allocations
        (``n_basis · n_steps``, ``K · d²``), and every tensor's dtype, shape and values (finite,
        positive where needed) are checked (:mod:`torchpromp.model_file`); a bad file raises a
        ``ValueError`` naming the file and the entry. Files written before content hashes existed
        load with a ``UserWarning`` (save them again to add one).
        """
        from . import model_file

        return model_file.load(path, cls)
