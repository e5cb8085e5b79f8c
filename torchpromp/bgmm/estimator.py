"""The :class:`BayesianGMM` estimator: scikit-learn's API over the batched VB updates."""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any, ClassVar

import numpy as np
import torch
from sklearn.base import BaseEstimator, DensityMixin
from sklearn.exceptions import ConvergenceWarning, NotFittedError
from sklearn.utils._param_validation import Interval, StrOptions, validate_parameter_constraints

from .._validation import (
    DEFAULT_DTYPE,
    as_float_tensor,
    check_device,
    check_finite,
    check_float_dtype,
    check_int,
)
from . import state as _state
from . import vb
from .covariance import per_data_set
from .initialisation import INIT_PARAMS, initial_resp, random_states

__all__ = ["BayesianGMM"]

# Above this many components' worth of rank (rows of V per dimension), W⁻¹ is stored dense.
_LOW_RANK_RATIO = 0.5
_PRIOR_KEYS = ("mean_prior_", "covariance_prior_")
_POSITIVE = Interval(Real, 0.0, None, closed="neither")
# integer parameters and their minimum: declared here once, for the constraints and the bool check
_COUNTS = {"n_components": 1, "max_iter": 0, "n_init": 1, "verbose_interval": 1}
_VALIDATED: set = set()  # hyper-parameter settings (scalars only) that passed the checks


#: The string choices of ``covariance_prior`` (``None`` means ``"spherical"``).
COVARIANCE_PRIORS = ("spherical", "diagonal", "empirical")
#: ``reg_covar=None`` adds this times the data's scale (:func:`data_scale`) to the diagonal.
RELATIVE_REG_COVAR = 1e-6
#: ``covariance_prior="diagonal"`` floors each variance at this times the data's scale.
DIAGONAL_FLOOR = 1e-3


def data_scale(X: torch.Tensor, variances: torch.Tensor) -> torch.Tensor:
    """The scale ``(B,)`` of each data set ``X (B, N, d)``: the mean of its per-dimension
    ``variances (B, d)`` (unbiased), in squared data units.

    Where all points are equal (no spread) it is the mean square of the data, and for all-zero data
    1; so it is positive and ``data_scale(c·X) = c²·data_scale(X)`` for every ``c != 0``.
    """
    scale = variances.mean(-1)
    scale = torch.where(scale > 0, scale, X.square().mean((-2, -1)))
    return torch.where(scale > 0, scale, torch.ones_like(scale))


def _check_raw(X: Any) -> None:
    """Clear errors, naming ``X``, for a string, an empty or ragged list and an empty batch."""
    shapes = "(N, d) or (B, N, d)"
    if isinstance(X, (str, bytes)):
        raise TypeError(f"X must be an array {shapes} of numbers; got a {type(X).__name__}")
    if isinstance(X, (list, tuple)):
        if len(X) == 0:
            raise ValueError(
                f"X is an empty {type(X).__name__}; it must hold N >= 2 samples "
                f"of d >= 1 features, shape {shapes}"
            )
        try:
            np.asarray(X, dtype=np.float64)
        except ValueError as exc:
            if "inhomogeneous" not in str(exc):
                raise TypeError(f"X must hold numbers only ({exc})") from None
            lengths = sorted({len(row) if hasattr(row, "__len__") else 1 for row in X})
            raise ValueError(
                f"X must be a rectangular array {shapes}: its rows have different "
                f"lengths {lengths} (pad or resample them to one length)"
            ) from None
        except TypeError as exc:
            raise TypeError(f"X must hold numbers only ({exc})") from None
    shape = getattr(X, "shape", None)
    if shape is not None and len(shape) == 3 and shape[0] == 0:
        raise ValueError(
            f"X is an empty batch (shape {tuple(shape)}); a batch (B, N, d) must "
            "hold B >= 1 data sets"
        )


def _select(entries: dict, idx: torch.Tensor) -> dict:
    """The data sets ``idx`` of a dict of fitted parameters or priors: every entry indexed along
    its batch axis but ``None`` and Python numbers (priors shared by the batch)."""
    return {
        k: (v if v is None or isinstance(v, numbers.Real) else v[idx]) for k, v in entries.items()
    }


def _scatter(target: dict, idx: torch.Tensor, source: dict) -> None:
    for k, v in source.items():
        if v is not None:
            target[k][idx] = v


@dataclass
class _Run:
    """A VB-EM run over a batch of ``B`` data sets: its parameters and, on the CPU, its lower
    bounds ``(B,)``, iteration counts, convergence flags and bound histories."""

    params: dict | None
    lower_bound: torch.Tensor
    n_iter: torch.Tensor
    converged: torch.Tensor
    history: list[list[float]]

    @classmethod
    def start(cls, params: dict | None, lower_bound: torch.Tensor) -> _Run:
        """A run from ``params`` with bounds ``lower_bound`` and no iterations yet."""
        B = lower_bound.shape[0]
        return cls(
            params,
            lower_bound,
            torch.zeros(B, dtype=torch.long),
            torch.zeros(B, dtype=torch.bool),
            [[] for _ in range(B)],
        )

    def record(
        self, active: torch.Tensor, params: dict, lower_bound: torch.Tensor, it: int, tol: float
    ) -> None:
        """Iteration ``it`` of the data sets ``active``: their new ``params`` and ``lower_bound``;
        those whose bound changed by less than ``tol`` have converged."""
        change = lower_bound - self.lower_bound[active]
        if active.numel() == self.lower_bound.shape[0]:
            self.params = params
        else:
            _scatter(self.params, active, params)
        self.lower_bound[active] = lower_bound
        self.n_iter[active] = it
        for j, b in enumerate(active.tolist()):
            self.history[b].append(float(lower_bound[j]))
        self.converged[active] = change.abs() < tol

    def keep_better(self, other: _Run) -> None:
        """Take ``other``'s fit for each data set where its bound is larger (or ours infinite)."""
        better = (other.lower_bound > self.lower_bound) | torch.isinf(self.lower_bound)
        if self.params is None:
            self.params = other.params
        else:
            chosen = better.nonzero().flatten()
            _scatter(self.params, chosen, _select(other.params, chosen))
        self.lower_bound = torch.where(better, other.lower_bound, self.lower_bound)
        self.n_iter = torch.where(better, other.n_iter, self.n_iter)
        self.converged = torch.where(better, other.converged, self.converged)
        self.history = [
            h if bool(better[b]) else self.history[b] for b, h in enumerate(other.history)
        ]


class BayesianGMM(DensityMixin, BaseEstimator):
    r"""Variational Bayesian Gaussian mixture with full covariances (Bishop §10.2), in torch.

    A scikit-learn estimator (``clone``, ``Pipeline``, ``GridSearchCV`` and
    ``sklearn.utils.estimator_checks.check_estimator`` work) with the parameters of
    :class:`sklearn.mixture.BayesianGaussianMixture` and its defaults but two, which make the fit
    independent of the data's units (below: ``covariance_prior``, ``reg_covar``); only
    ``covariance_type="full"`` is implemented.
    Results of :meth:`predict`, :meth:`predict_proba`, :meth:`score_samples`, :meth:`score`,
    :meth:`fit_predict` are numpy arrays for numpy (or list / DataFrame) input and tensors for
    tensor input; :meth:`sample` follows the type of the data of the last fit. Fitted attributes are
    tensors.

    Parameters
    ----------
    n_components:
        Maximum number of components ``K``.
    covariance_type:
        Must be ``"full"``.
    tol:
        Convergence threshold on the change of the lower bound between iterations.
    reg_covar:
        Added to the diagonal of each component's empirical covariance, in squared data units;
        ``None`` (default) means ``1e-6`` times the data's scale (the mean of the per-dimension
        variances), so that it follows the units. sklearn's default is the absolute ``1e-6``.
    max_iter:
        Maximum number of VB-EM iterations per initialisation.
    n_init:
        Number of initialisations; the one with the largest lower bound is kept.
    init_params:
        ``"kmeans"`` (sklearn's ``KMeans(n_clusters=K, n_init=1, random_state=...)``),
        ``"k-means++"``, ``"random"`` or ``"random_from_data"`` — the same draws as sklearn.
    weight_concentration_prior_type:
        ``"dirichlet_process"`` (stick-breaking, default) or ``"dirichlet_distribution"``.
    weight_concentration_prior:
        Dirichlet (process) concentration; ``None`` means ``1 / n_components``.
    mean_precision_prior:
        β₀; ``None`` means 1.
    mean_prior:
        m₀ ``(d,)`` (or ``(B, d)`` for batched data), in data units; ``None`` means the data mean.
    degrees_of_freedom_prior:
        ν₀ > d − 1 (unitless); ``None`` means ``d``.
    covariance_prior:
        W₀⁻¹, in squared data units: a ``(d, d)`` (or ``(B, d, d)``) matrix, a positive float ``c``
        meaning ``c·I`` (the paper: 0.1² = 0.01, for metres and radians), or taken from the data:
        ``"spherical"`` (``None``, the default): ``v̄·I`` with ``v̄`` the mean of the
        per-dimension variances (docs/concepts.md#priors-and-units says why not more);
        ``"diagonal"``: the per-dimension variances, each floored at
        ``1e-3·v̄``; ``"empirical"``: the data's covariance matrix (sklearn's default; singular
        when ``N <= d``, then only ``reg_covar`` keeps the fit defined). The three follow the
        data's units: fitting ``c·X`` gives means ``× c`` and log densities ``− d log |c|``;
        ``"diagonal"`` also follows a separate change of units per dimension.
    random_state:
        Seed (int), ``numpy.random.RandomState`` or ``None``. With an int every data set of a batch
        gets its own ``RandomState(seed)``, so a batched fit equals fits one by one.
    warm_start:
        If true, a second ``fit`` starts from the previous solution (one initialisation).
    verbose, verbose_interval:
        Progress printing as in sklearn (every ``verbose_interval >= 1`` iterations).

    Attributes
    ----------
    weights_: (..., K)
        E[π_k] (stick-breaking expectation for the Dirichlet process).
    weight_concentration_: (..., K) or tuple of two (..., K)
        α_k, or the Beta parameters of the sticks.
    mean_precision_: (..., K)
        β_k.
    means_: (..., K, d)
        m_k.
    degrees_of_freedom_: (..., K)
        ν_k.
    covariances_, precisions_, precisions_cholesky_: (..., K, d, d)
        (ν_k W_k)⁻¹, ν_k W_k and its upper-triangular factor ``U`` with ``precisions_ = U Uᵀ``
        (sklearn's convention); computed on first access where the fit stored a low-rank form.
    weight_concentration_prior_, mean_precision_prior_, mean_prior_, degrees_of_freedom_prior_,
    covariance_prior_:
        The priors actually used.
    lower_bound_, lower_bounds_, converged_, n_iter_:
        Final lower bound (sklearn's, without the terms that depend on the priors and on
        ``n_components``), its history over the iterations of the best initialisation, convergence
        flag and number of iterations — Python scalars for one data set, tensors ``(B,)`` (and a
        list of lists for ``lower_bounds_``) for a batch.
    evidence_lower_bound_:
        The complete variational lower bound on ``log p(X)`` in nats (Bishop 10.70: ``lower_bound_``
        plus the prior normalisers), comparable across ``n_components`` — a model-size criterion.
    n_features_in_:
        ``d``.

    Notes
    -----
    Batched fitting: ``fit(X)`` with ``X`` of shape ``(B, N, d)`` fits ``B`` independent data sets
    in one call (every fitted tensor gets a leading ``B``), equal to fitting them one by one.

    On ~30 points in ~300 dimensions the k-means responsibilities are already 0/1 and the bound
    stops moving after two iterations: the initialisation decides the fit, so it is deterministic
    from ``random_state``.

    Examples
    --------
    Choosing ``n_components`` by cross-validated :meth:`score`:

    >>> import numpy as np
    >>> from torchpromp import BayesianGMM
    >>> from sklearn.model_selection import GridSearchCV
    >>> X = np.random.RandomState(0).randn(60, 2) + np.repeat([[0.0, 0.0], [6.0, 6.0]], 30, 0)
    >>> search = GridSearchCV(BayesianGMM(random_state=0), {"n_components": [1, 2, 3]}, cv=3).fit(X)
    >>> search.best_params_["n_components"] >= 2
    True
    """

    _parameter_constraints: ClassVar[dict] = {
        **{name: [Interval(Integral, low, None, closed="left")] for name, low in _COUNTS.items()},
        "covariance_type": [StrOptions({"full"})],
        "tol": [Interval(Real, 0.0, None, closed="left")],
        "reg_covar": [None, Interval(Real, 0.0, None, closed="left")],
        "init_params": [StrOptions(set(INIT_PARAMS))],
        "weight_concentration_prior_type": [
            StrOptions({"dirichlet_process", "dirichlet_distribution"})
        ],
        "weight_concentration_prior": [None, _POSITIVE],
        "mean_precision_prior": [None, _POSITIVE],
        "mean_prior": [None, "array-like"],
        "degrees_of_freedom_prior": [None, _POSITIVE],
        "covariance_prior": [None, StrOptions(set(COVARIANCE_PRIORS)), "array-like", _POSITIVE],
        "random_state": ["random_state"],
        "warm_start": ["boolean"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        n_components: int = 1,
        *,
        covariance_type: str = "full",
        tol: float = 1e-3,
        reg_covar: float | None = None,
        max_iter: int = 100,
        n_init: int = 1,
        init_params: str = "kmeans",
        weight_concentration_prior_type: str = "dirichlet_process",
        weight_concentration_prior: float | None = None,
        mean_precision_prior: float | None = None,
        mean_prior: Any = None,
        degrees_of_freedom_prior: float | None = None,
        covariance_prior: Any = None,
        random_state: int | np.random.RandomState | None = None,
        warm_start: bool = False,
        verbose: int = 0,
        verbose_interval: int = 10,
    ) -> None:
        self.n_components = n_components
        self.covariance_type = covariance_type
        self.tol = tol
        self.reg_covar = reg_covar
        self.max_iter = max_iter
        self.n_init = n_init
        self.init_params = init_params
        self.weight_concentration_prior_type = weight_concentration_prior_type
        self.weight_concentration_prior = weight_concentration_prior
        self.mean_precision_prior = mean_precision_prior
        self.mean_prior = mean_prior
        self.degrees_of_freedom_prior = degrees_of_freedom_prior
        self.covariance_prior = covariance_prior
        self.random_state = random_state
        self.warm_start = warm_start
        self.verbose = verbose
        self.verbose_interval = verbose_interval

    # ------------------------------------------------------------------ checks
    @property
    def _dp(self) -> bool:
        return self.weight_concentration_prior_type == "dirichlet_process"

    def _check_hyperparameters(self) -> None:
        """The declared constraints (sklearn's ``InvalidParameterError``, a ``ValueError``), plus
        finiteness and no ``bool`` as a count.

        sklearn's validation costs ~0.1–0.5 ms, a tenth of a small fit: settings made only of
        scalars, strings and ``None`` that passed once are remembered (per class) and not re-checked.
        """
        params = {name: getattr(self, name) for name in self._parameter_constraints}
        key = None
        if all(v is None or type(v) in (int, float, str, bool) for v in params.values()):
            key = (type(self), tuple((k, type(v), v) for k, v in params.items()))
        if key is None or key not in _VALIDATED:
            validate_parameter_constraints(self._parameter_constraints, params, type(self).__name__)
        for name, low in _COUNTS.items():
            check_int(getattr(self, name), name, low)
        for name in ("tol", "reg_covar", "weight_concentration_prior", "mean_precision_prior"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ValueError(f"{name} must be finite; got {value!r}")
        if key is not None:
            if len(_VALIDATED) >= 256:
                _VALIDATED.clear()
            _VALIDATED.add(key)

    def _input(self, X: Any, *, reset: bool) -> tuple[torch.Tensor, bool]:
        """``X`` as a tensor and whether it came as numpy (results then go back as numpy).

        Tensors are detached (``requires_grad`` inputs are fitted as data) and checked here;
        anything else goes through sklearn's ``validate_data`` / ``check_array`` (sparse, complex,
        object, 1-D, empty and non-finite input raise the errors sklearn's checks expect).
        """
        _check_raw(X)
        if isinstance(X, torch.Tensor):
            if X.layout != torch.strided:
                raise TypeError(
                    "Sparse data was passed for X, but dense data is required; use X.to_dense()"
                )
            if X.is_complex():
                raise ValueError("Complex data not supported: X must be real")
            return as_float_tensor(X.detach(), "X", dtype=DEFAULT_DTYPE if reset else None), False
        from sklearn.utils.validation import check_array, validate_data

        if getattr(X, "ndim", 2) > 3:
            raise ValueError(f"X must have shape (N, d) or (B, N, d); got shape {tuple(X.shape)}")
        if getattr(X, "ndim", None) == 3 and not hasattr(X, "tocsr"):
            array = check_array(X, dtype=np.float64, allow_nd=True, ensure_min_samples=1)
            if reset and hasattr(self, "feature_names_in_"):
                del self.feature_names_in_
        else:
            array = validate_data(
                self, X, dtype=np.float64, reset=reset, ensure_min_samples=2 if reset else 1
            )
        if not array.flags.writeable:  # torch shares memory with the array and wants it writable
            array = array.copy()
        return torch.from_numpy(array), True

    @staticmethod
    def _output(t: torch.Tensor, numpy: bool) -> torch.Tensor | np.ndarray:
        return t.detach().cpu().numpy() if numpy else t

    def _priors(self, X: torch.Tensor) -> dict:
        """Priors for batched data ``X (B, N, d)``; the defaults are taken from each data set."""
        B, N, d = X.shape
        opts = {"dtype": X.dtype, "device": X.device}
        wcp = (
            1.0 / self.n_components
            if self.weight_concentration_prior is None
            else float(self.weight_concentration_prior)
        )
        beta0 = 1.0 if self.mean_precision_prior is None else float(self.mean_precision_prior)
        if self.mean_prior is None:
            m0 = X.mean(-2)
        else:
            m0 = as_float_tensor(self.mean_prior, "mean_prior", **opts)
            if m0.shape not in ((d,), (B, d)):
                raise ValueError(
                    f"mean_prior must have shape ({d},) or ({B}, {d}); got {tuple(m0.shape)}"
                )
            check_finite(m0, "mean_prior")
            m0 = m0.expand(B, d)
        if self.degrees_of_freedom_prior is None:
            nu0 = float(d)
        elif self.degrees_of_freedom_prior > d - 1.0 and math.isfinite(
            self.degrees_of_freedom_prior
        ):
            nu0 = float(self.degrees_of_freedom_prior)
        else:
            raise ValueError(
                f"degrees_of_freedom_prior must be a finite number > n_features - 1 = {d - 1}; "
                f"got {self.degrees_of_freedom_prior!r}"
            )
        centred = X - X.mean(-2, keepdim=True)
        variances = centred.square().sum(-2) / (N - 1)  # (B, d)
        scale = data_scale(X, variances)
        c0 = "spherical" if self.covariance_prior is None else self.covariance_prior
        if isinstance(c0, str):
            if c0 == "spherical":  # the data's mean per-dimension variance
                cov0 = scale
            elif c0 == "diagonal":
                floored = torch.maximum(variances, DIAGONAL_FLOOR * scale[:, None])
                cov0 = torch.diag_embed(floored)
            else:  # "empirical": sklearn's default, singular when N <= d
                cov0 = centred.mT @ centred / (N - 1)
        elif isinstance(c0, numbers.Real):
            if not c0 > 0 or not math.isfinite(c0):
                raise ValueError(f"covariance_prior as a number must be finite and > 0; got {c0!r}")
            cov0 = torch.full((B,), float(c0), **opts)
        else:
            cov0 = as_float_tensor(c0, "covariance_prior", **opts)
            if cov0.shape not in ((d, d), (B, d, d)):
                raise ValueError(
                    f"covariance_prior must be a number, one of {COVARIANCE_PRIORS} or have shape "
                    f"({d}, {d}) or ({B}, {d}, {d}); got {tuple(cov0.shape)}"
                )
            check_finite(cov0, "covariance_prior")
            if not torch.allclose(cov0, cov0.mT) or (torch.linalg.cholesky_ex(cov0)[1] != 0).any():
                raise ValueError("covariance_prior must be symmetric positive definite")
            cov0 = cov0.expand(B, d, d)
        reg = (
            RELATIVE_REG_COVAR * scale
            if self.reg_covar is None
            else torch.full((B,), float(self.reg_covar), **opts)
        )
        return {
            "weight_concentration": wcp,
            "mean_precision": beta0,
            "mean": m0,
            "degrees_of_freedom": nu0,
            "covariance": cov0,
            "reg_covar": reg,
        }

    # ------------------------------------------------------------------ fitting
    def fit(self, X: Any, y: Any = None, *, init_resp: Any = None) -> BayesianGMM:
        """Fit by variational EM.

        Parameters
        ----------
        X: (N, d) or (B, N, d)
            Data (numpy, array-like or tensor; not modified). A leading ``B`` fits ``B`` independent
            data sets.
        y:
            Ignored (sklearn API).
        init_resp: (N, K) or (B, N, K), optional
            Initial responsibilities, used instead of ``init_params`` (each row sums to one).

        Returns
        -------
        BayesianGMM
            ``self``.
        """
        self._fit(X, init_resp)
        return self

    def fit_predict(
        self, X: Any, y: Any = None, *, init_resp: Any = None
    ) -> torch.Tensor | np.ndarray:
        """Fit and return the labels ``(N,)`` / ``(B, N)`` of the training data (final E-step)."""
        Xb, numpy = self._fit(X, init_resp)
        return self._output(self._unbatch(self._e_step(Xb, self._params).argmax(-1)), numpy)

    def _fit(self, X: Any, init_resp: Any) -> tuple[torch.Tensor, bool]:
        """The template of a fit, as scikit-learn's ``BaseMixture.fit``; returns ``(Xb, numpy)``.

        Checks and priors (:meth:`_priors`), then per initialisation a start — :meth:`_initialize`
        from initial responsibilities, or the previous fit (warm start) — and VB-EM
        (:meth:`_run_em`: :meth:`_e_step`, :meth:`_m_step`, :meth:`_compute_lower_bound`); each data
        set keeps the run with the largest lower bound.
        """
        self._check_hyperparameters()
        X, numpy = self._check_fit_data(X)
        batched = X.dim() == 3
        Xb = X if batched else X[None]
        B, N, d = Xb.shape
        priors = self._priors(Xb)
        low_rank = priors["covariance"].dim() == 1 and N + 1 <= _LOW_RANK_RATIO * d
        warm = self._check_warm_start(X)
        resp0 = (
            None
            if init_resp is None
            else self._check_init_resp(init_resp, B, N, batched, Xb.device)
        )
        rngs = random_states(self.random_state, B)
        best = _Run.start(None, torch.full((B,), -math.inf, dtype=Xb.dtype))
        for init in range(1 if warm or resp0 is not None else self.n_init):
            if self.verbose:
                print(f"Initialization {init}")
            if warm:
                params, lb = self._warm_start_params(), self._lower_bound.clone()
            else:
                resp = resp0 if resp0 is not None else self._initial_resp(Xb, rngs)
                params = self._initialize(Xb, resp, priors, low_rank)
                lb = torch.full((B,), -math.inf, dtype=Xb.dtype)
            best.keep_better(self._run_em(Xb, params, priors, lb, low_rank))
        if self.max_iter > 0 and not bool(best.converged.all()):
            warnings.warn(
                "Best performing initialization did not converge. Try different init parameters, "
                "or increase max_iter, tol, or check for degenerate data.",
                ConvergenceWarning,
            )
        best.params["mean_prior_"] = priors["mean"].clone()
        if priors["covariance"].dim() == 3:
            best.params["covariance_prior_"] = priors["covariance"].clone()
        self._set_fitted(
            best.params,
            priors,
            batched,
            best.lower_bound,
            best.n_iter,
            best.converged,
            best.history,
            N,
        )
        self._numpy_io = numpy
        return Xb, numpy

    def _check_fit_data(self, X: Any) -> tuple[torch.Tensor, bool]:
        """Training data ``(N, d)`` or ``(B, N, d)`` as a finite tensor, with ``N >= 2``,
        ``N >= n_components`` and ``d >= 1``, and whether it came as numpy."""
        X, numpy = self._input(X, reset=True)
        if X.dim() not in (2, 3):
            raise ValueError(f"X must have shape (N, d) or (B, N, d); got shape {tuple(X.shape)}")
        check_finite(X, "X")
        N, d, K = X.shape[-2], X.shape[-1], self.n_components
        if N < 2:
            raise ValueError(f"X must hold at least 2 samples (axis -2); got n_samples = {N}")
        if d < 1:
            raise ValueError(f"X must have at least 1 feature; got shape {tuple(X.shape)}")
        if N < K:
            raise ValueError(f"n_components = {K} must be <= the number of samples n_samples = {N}")
        return X, numpy

    def _check_warm_start(self, X: torch.Tensor) -> bool:
        """Whether this fit starts from the previous one (``warm_start`` and fitted), which needs
        ``X`` of its batch size and dimension."""
        if not (self.warm_start and hasattr(self, "_params")):
            return False
        batched = X.dim() == 3
        means = self._params["means_"]
        if (
            self._batched != batched
            or means.shape[0] != (X.shape[0] if batched else 1)
            or means.shape[-1] != X.shape[-1]
        ):
            raise ValueError(
                "warm_start needs data of the same batch size and dimension as the previous fit; "
                f"previous means_ {tuple(self.means_.shape)}, got X {tuple(X.shape)}"
            )
        return True

    def _check_init_resp(
        self, init_resp: Any, B: int, N: int, batched: bool, device: torch.device
    ) -> torch.Tensor:
        resp = as_float_tensor(init_resp, "init_resp", dtype=DEFAULT_DTYPE, device=device)
        expected = (B, N, self.n_components) if batched else (N, self.n_components)
        if tuple(resp.shape) != expected:
            raise ValueError(f"init_resp must have shape {expected}; got {tuple(resp.shape)}")
        check_finite(resp, "init_resp")
        if (resp < 0).any() or not torch.allclose(resp.sum(-1), torch.ones((), dtype=resp.dtype)):
            raise ValueError("init_resp must be non-negative with rows summing to one")
        return resp if batched else resp[None]

    # ------------------------------------------------------------------ the hooks of a fit
    def _initial_resp(self, X: torch.Tensor, rngs: list[np.random.RandomState]) -> torch.Tensor:
        """Initial responsibilities ``r_nk`` ``(B, N, K)`` of ``X (B, N, d)`` by ``init_params``,
        drawn as sklearn's ``_initialize_parameters`` with one ``RandomState`` a data set."""
        K = self.n_components
        return torch.as_tensor(
            np.stack(
                [
                    initial_resp(X[b].cpu().numpy(), K, self.init_params, rngs[b])
                    for b in range(X.shape[0])
                ]
            ),
            dtype=X.dtype,
            device=X.device,
        )

    def _initialize(
        self, X: torch.Tensor, resp: torch.Tensor, priors: dict, low_rank: bool
    ) -> dict:
        """The first variational posterior: an M-step (Bishop 10.51–10.63) from the initial
        responsibilities ``resp (B, N, K)``, as sklearn's ``_initialize``."""
        return vb.m_step(X, resp, priors, self._dp, low_rank)

    def _warm_start_params(self) -> dict:
        """A copy of the previous fit's variational parameters (the stored priors left out)."""
        return {
            k: None if v is None else v.clone()
            for k, v in self._params.items()
            if k not in _PRIOR_KEYS
        }

    def _e_step(self, X: torch.Tensor, params: dict) -> torch.Tensor:
        """Log responsibilities ``log r_nk`` ``(B, N, K)``: ``log ρ_nk`` (Bishop 10.46, with
        10.64–10.66) normalised over ``k`` (10.49)."""
        return vb.e_step(X, params, self._dp)

    def _m_step(
        self, X: torch.Tensor, log_resp: torch.Tensor, priors: dict, low_rank: bool
    ) -> dict:
        """The variational posterior from ``log_resp (B, N, K)``: statistics (Bishop 10.51–10.53),
        q(π) (10.58, or stick-breaking) and q(μ, Λ) (10.60–10.63)."""
        return vb.m_step(X, log_resp.exp(), priors, self._dp, low_rank)

    def _compute_lower_bound(self, log_resp: torch.Tensor, params: dict) -> torch.Tensor:
        """sklearn's variational lower bound ``(B,)`` (Bishop 10.70–10.77, up to the terms that
        depend on the priors only), on the CPU."""
        return vb.lower_bound(log_resp, params, self._dp).cpu()

    def _run_em(
        self, X: torch.Tensor, params: dict, priors: dict, lb: torch.Tensor, low_rank: bool
    ) -> _Run:
        """VB-EM from ``params`` with previous bound ``lb (B,)``; converged data sets are frozen
        (so batched == one by one)."""
        run = _Run.start(params, lb)
        for it in range(1, self.max_iter + 1):
            active = (~run.converged).nonzero().flatten()
            if active.numel() == 0:
                break
            everyone = active.numel() == X.shape[0]
            Xa = X if everyone else X[active]
            log_resp = self._e_step(Xa, run.params if everyone else _select(run.params, active))
            new = self._m_step(
                Xa, log_resp, priors if everyone else _select(priors, active), low_rank
            )
            run.record(active, new, self._compute_lower_bound(log_resp, new), it, self.tol)
            if self.verbose and it % self.verbose_interval == 0:
                print(f"  Iteration {it}: {active.numel()} data set(s) still running")
        return run

    def _set_fitted(
        self,
        params: dict,
        priors: dict,
        batched: bool,
        lb: torch.Tensor,
        n_iter: torch.Tensor,
        conv: torch.Tensor,
        hist: list,
        n_samples: int | None,
    ) -> None:
        self._params = params
        self._batched = batched
        self._lower_bound = lb
        self._cache: dict = {}
        self.weight_concentration_prior_ = priors["weight_concentration"]
        self.mean_precision_prior_ = priors["mean_precision"]
        self.degrees_of_freedom_prior_ = priors["degrees_of_freedom"]
        cov0 = priors.get("covariance")
        self._covariance_prior_scale = cov0 if cov0 is not None and cov0.dim() == 1 else None
        self._n_samples = n_samples
        self.n_features_in_ = int(params["means_"].shape[-1])
        if batched:
            self.lower_bound_, self.n_iter_, self.converged_, self.lower_bounds_ = (
                lb,
                n_iter,
                conv,
                hist,
            )
        else:
            self.lower_bound_, self.n_iter_ = float(lb[0]), int(n_iter[0])
            self.converged_, self.lower_bounds_ = bool(conv[0]), hist[0]

    # ------------------------------------------------------------------ fitted attributes
    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "_params")

    def _check_is_fitted(self) -> None:
        if not hasattr(self, "_params"):
            raise NotFittedError(
                "This BayesianGMM instance is not fitted yet. Call 'fit' with appropriate "
                "arguments before using this estimator."
            )

    def _unbatch(self, t: torch.Tensor) -> torch.Tensor:
        return t if self._batched else t[0]

    def _get(self, key: str) -> torch.Tensor:
        """A fitted tensor with its batch axis: stored, or derived once and cached."""
        self._check_is_fitted()
        value = self._params.get(key)
        if value is not None:
            return value
        if key not in self._cache:
            self._cache[key] = self._derive(key)
        return self._cache[key]

    def _derive(self, key: str) -> torch.Tensor:
        p = self._params
        cov = p["covariance"]
        if key == "weights_":
            return vb.expected_weights(p, self._dp)
        if key == "covariances_":
            return cov.matrix()
        if key == "covariance_cholesky_":
            return cov.cholesky()
        n = p["means_"].shape[0]
        if key == "predictive_scale_tril":
            nu, beta = p["degrees_of_freedom_"], p["mean_precision_"]
            ratio = (
                (1.0 + beta) * nu / ((nu + 1.0 - p["means_"].shape[-1]) * beta)
            )  # S_k = ratio · Σ_k
            return cov.scaled_cholesky(ratio, "predictive scale")
        if key == "precisions_cholesky_":
            chol = self._get("covariance_cholesky_")
            eye = torch.eye(chol.shape[-1], dtype=chol.dtype, device=chol.device).expand_as(chol[0])
            return per_data_set(
                lambda b: torch.linalg.solve_triangular(chol[b], eye, upper=False).mT, n
            )
        if key == "precisions_":
            u = self._get("precisions_cholesky_")
            return per_data_set(lambda b: u[b] @ u[b].mT, n)
        if key == "covariance_prior_":
            m0 = p["mean_prior_"]
            eye = torch.eye(m0.shape[-1], dtype=m0.dtype, device=m0.device)
            return self._covariance_prior_scale.to(m0)[:, None, None] * eye
        raise KeyError(key)

    def _fitted(self, key: str) -> torch.Tensor:
        return self._unbatch(self._get(key))

    @property
    def is_batched(self) -> bool:
        """Whether the model was fitted on a batch ``(B, N, d)`` of data sets."""
        self._check_is_fitted()
        return self._batched

    means_ = property(lambda self: self._fitted("means_"), doc="m_k ``(..., K, d)``.")
    covariances_ = property(
        lambda self: self._fitted("covariances_"), doc="(ν_k W_k)⁻¹ ``(..., K, d, d)``."
    )
    mean_precision_ = property(
        lambda self: self._fitted("mean_precision_"), doc="β_k ``(..., K)``."
    )
    degrees_of_freedom_ = property(
        lambda self: self._fitted("degrees_of_freedom_"), doc="ν_k ``(..., K)``."
    )
    mean_prior_ = property(lambda self: self._fitted("mean_prior_"), doc="m₀ ``(..., d)``.")
    covariance_prior_ = property(
        lambda self: self._fitted("covariance_prior_"), doc="W₀⁻¹ ``(..., d, d)``."
    )
    weights_ = property(lambda self: self._fitted("weights_"), doc="E[π_k] ``(..., K)``.")
    precisions_ = property(
        lambda self: self._fitted("precisions_"), doc="ν_k W_k ``(..., K, d, d)``."
    )
    precisions_cholesky_ = property(
        lambda self: self._fitted("precisions_cholesky_"),
        doc="Upper-triangular ``U = L⁻ᵀ`` with ``covariances_ = L Lᵀ``, ``precisions_ = U Uᵀ`` "
        "(sklearn's convention).",
    )

    @property
    def evidence_lower_bound_(self) -> float | torch.Tensor:
        """The complete variational lower bound on ``log p(X)`` in nats, a float or ``(B,)``.

        ``lower_bound_`` plus the prior normalisers (Bishop 10.70), comparable across
        ``n_components``; NaN where the number of samples is not known (a model converted by
        :meth:`from_sklearn` or read from a file of an earlier version); meaningless (very
        negative) for a singular ``covariance_prior`` (``"empirical"`` with ``N <= d``).
        """
        self._check_is_fitted()
        if self._n_samples is None:
            value = torch.full_like(self._lower_bound, math.nan)
        else:
            cov0 = self._covariance_prior_scale
            priors = {
                "weight_concentration": self.weight_concentration_prior_,
                "mean_precision": self.mean_precision_prior_,
                "degrees_of_freedom": self.degrees_of_freedom_prior_,
                "covariance": self._get("covariance_prior_") if cov0 is None else cov0,
            }
            value = vb.evidence_lower_bound(
                self._lower_bound,
                priors,
                self.n_components,
                self._n_samples,
                self.n_features_in_,
                self._dp,
            ).cpu()
        return value if self._batched else float(value[0])

    @property
    def weight_concentration_(self) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """α_k ``(..., K)``, or the stick-breaking Beta parameters ``(γ_k1, γ_k2)``."""
        a = self._fitted("weight_concentration_a")
        return (a, self._fitted("weight_concentration_b")) if self._dp else a

    # ------------------------------------------------------------------ devices
    def to(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> BayesianGMM:
        """Move the fitted tensors to ``device`` and / or cast them to ``dtype``, in place (as
        ``torch.nn.Module.to``); returns ``self``.

        Queries are then converted to that device and dtype, results come back there (numpy results
        via the CPU); a later ``fit`` runs where its data lies. ``device="cuda"`` without CUDA
        raises a ``ValueError``.
        """
        device, dtype = check_device(device), check_float_dtype(dtype)
        if not hasattr(self, "_params"):
            return self

        def move(v):
            return None if v is None else v.to(device=device, dtype=dtype)

        self._params = {k: move(v) for k, v in self._params.items()}
        self._cache = {k: move(v) for k, v in self._cache.items()}
        return self

    # ------------------------------------------------------------------ inference
    def _check_query(self, X: Any, name: str = "X") -> tuple[torch.Tensor, bool]:
        """Queries as ``(B, n, d)``: from ``(n, d)`` for one model, ``(B, n, d)`` or ``(n, d)``
        for a batch."""
        self._check_is_fitted()
        means = self._params["means_"]
        X, numpy = self._input(X, reset=False)
        X = X.to(dtype=means.dtype, device=means.device)
        d, B = means.shape[-1], means.shape[0]
        if X.dim() >= 1 and X.shape[-1] != d and X.dim() in (2, 3):
            raise ValueError(
                f"X has {X.shape[-1]} features, but BayesianGMM is expecting {d} features as input"
            )
        ok = X.dim() == 2 or (self._batched and X.dim() == 3 and X.shape[0] == B)
        if not ok:
            expected = f"(n, {d})" + (f" or ({B}, n, {d})" if self._batched else "")
            raise ValueError(f"{name} must have shape {expected}; got {tuple(X.shape)}")
        check_finite(X, name)
        return (X.expand(B, *X.shape[-2:]) if X.dim() == 2 else X), numpy

    def score_samples(self, X: Any) -> torch.Tensor | np.ndarray:
        """sklearn's per-sample score ``logsumexp_k(E[log π_k] + E[log N(x | μ_k, Λ_k⁻¹)])``.

        Shape ``(n,)``, or ``(B, n)`` for a batch.

        This is the variational quantity sklearn reports, not the posterior predictive density:
        use ``predictive().log_prob(x)`` for that.
        """
        Xb, numpy = self._check_query(X)
        return self._output(
            self._unbatch(torch.logsumexp(vb.weighted_log_prob(Xb, self._params, self._dp), -1)),
            numpy,
        )

    def score(self, X: Any, y: Any = None) -> float | torch.Tensor | np.ndarray:
        """Mean of :meth:`score_samples`: a float, or ``(B,)`` for a batch."""
        s = self.score_samples(X).mean(-1)
        return s if self._batched else float(s)

    def predict_proba(self, X: Any) -> torch.Tensor | np.ndarray:
        """Responsibilities ``(n, K)`` / ``(B, n, K)``."""
        Xb, numpy = self._check_query(X)
        return self._output(self._unbatch(self._e_step(Xb, self._params).exp()), numpy)

    def predict(self, X: Any) -> torch.Tensor | np.ndarray:
        """Most responsible component ``(n,)`` / ``(B, n)``."""
        Xb, numpy = self._check_query(X)
        return self._output(
            self._unbatch(vb.weighted_log_prob(Xb, self._params, self._dp).argmax(-1)), numpy
        )

    def sample(self, n_samples: int = 1, random_state: int | None = None):
        """Samples of the point-estimate mixture (``weights_``, ``means_``, ``covariances_``), as
        sklearn's ``sample``.

        Parameters
        ----------
        n_samples:
            Number of samples ``n >= 1``.
        random_state:
            Seed of a ``torch.Generator``; ``None`` uses ``self.random_state`` when it is an int.

        Returns
        -------
        X: (n, d) or (B, n, d)
            Samples, grouped by component as sklearn does (numpy if the model was fitted on numpy).
        labels: (n,) or (B, n)
            Their components.
        """
        self._check_is_fitted()
        n_samples = check_int(n_samples, "n_samples", 1)
        seed = random_state if random_state is not None else self.random_state
        gen = torch.Generator(device=self._params["means_"].device)
        if isinstance(seed, numbers.Integral):
            gen.manual_seed(int(seed))
        else:
            gen.seed()
        labels = (
            torch.multinomial(self._get("weights_"), n_samples, replacement=True, generator=gen)
            .sort(-1)
            .values
        )  # (B, n)
        means, chol = self._get("means_"), self._get("covariance_cholesky_")
        z = torch.randn(
            *labels.shape, means.shape[-1], 1, dtype=means.dtype, device=means.device, generator=gen
        )
        b = torch.arange(labels.shape[0], device=labels.device)[:, None]
        X = means[b, labels] + (chol[b, labels] @ z).squeeze(-1)
        numpy = getattr(self, "_numpy_io", False)
        return self._output(self._unbatch(X), numpy), self._output(self._unbatch(labels), numpy)

    def predictive(self):
        r"""Posterior predictive: a mixture of multivariate Student-t (Bishop 10.81, paper eq 6–7).

        Component k has weight E[π_k] (``weights_``), location m_k, degrees of freedom
        ν̂_k = ν_k + 1 − d and scale S_k = (1 + β_k) / (ν̂_k β_k) · W_k⁻¹ (the paper's L̂_k is the
        precision S_k⁻¹). Since S_k = (1+β_k) ν_k / (ν̂_k β_k) · ``covariances_``, its Cholesky
        factor is that of the scaled ``covariances_`` (``sqrt(ratio) · L_k``): no inverse is formed.
        Computed once and cached.

        A component that holds few points has ν̂_k ≈ N_k + 1 (with the default ν₀ = d): df ≤ 2 means
        an infinite covariance. This is the model, not clipped; ``moment_match`` then refuses it.

        Returns
        -------
        StudentTMixture
            ``batch_shape`` ``()`` or ``(B,)``, ``event_shape`` ``(d,)``.
        """
        self._check_is_fitted()
        from ..distributions import StudentTMixture

        p = self._params
        df = p["degrees_of_freedom_"] + 1.0 - p["means_"].shape[-1]
        return StudentTMixture(
            self._unbatch(self._get("weights_")),
            self._unbatch(df),
            self._unbatch(p["means_"]),
            self._fitted("predictive_scale_tril"),
            validate_args=False,
        )  # valid by construction

    # ------------------------------------------------------------------ conversion and state
    @classmethod
    def from_sklearn(cls, model: Any) -> BayesianGMM:
        """Convert ``sklearn.mixture.BayesianGaussianMixture`` (``covariance_type="full"``).

        The covariance factor is recovered from ``precisions_cholesky_`` by a triangular solve
        (``L = U⁻ᵀ``), the same factor sklearn used internally.
        """
        return _state.from_sklearn(cls, model)

    def get_state(self) -> tuple[dict, dict[str, torch.Tensor]]:
        """``(config, tensors)``: JSON-able hyper-parameters / scalars and the fitted tensors.

        An exact round trip through :meth:`from_state`; ``BayesianProMP.save`` stores them.
        """
        self._check_is_fitted()
        return _state.get_state(self)

    @classmethod
    def from_state(cls, config: dict, tensors: dict[str, torch.Tensor]) -> BayesianGMM:
        """Inverse of :meth:`get_state` (also reads the states saved by earlier versions)."""
        return _state.from_state(cls, config, tensors)
