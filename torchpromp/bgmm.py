"""Variational Bayesian Gaussian mixture in torch (Bishop §10.2), compatible with scikit-learn.

:class:`BayesianGMM` mirrors :class:`sklearn.mixture.BayesianGaussianMixture` with
``covariance_type="full"``: the same hyper-parameters and defaults, the same update order
(initial M-step from responsibilities, then E-step / M-step / lower bound per iteration, stop when
the bound changes by less than ``tol``), the same lower bound, the same initialisations (sklearn's
``KMeans`` / ``kmeans_plusplus`` / ``RandomState`` draws) and the same fitted attribute names —
so the two agree to rounding from the same initial responsibilities.

What it adds:

- **batched fitting**: ``fit(X)`` with ``X`` of shape ``(B, N, d)`` fits ``B`` independent data
  sets in one call (every fitted tensor gets a leading ``B``), equal to fitting them one by one;
- :meth:`BayesianGMM.predictive`: the posterior predictive, a mixture of multivariate Student-t
  (Bishop 10.81, paper eq 6–7 with the corrected scale of DESIGN §3.2);
- :meth:`BayesianGMM.from_sklearn` to convert a fitted sklearn model;
- ``warm_start`` continuing from the previous fit, as sklearn does (Alg 3 refits);
- ``fit(X, init_resp=...)`` to start from given responsibilities.

Notation (sklearn ↔ Bishop): ``mean_precision_`` = β_k, ``means_`` = m_k, ``degrees_of_freedom_``
= ν_k, ``covariances_`` = (ν_k W_k)⁻¹, ``precisions_`` = ν_k W_k, ``weight_concentration_`` = α_k
(Dirichlet) or the stick-breaking Beta parameters (γ_k1, γ_k2) (Dirichlet process).

Example
-------
>>> import torch, torchpromp as tp
>>> X = torch.randn(40, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
>>> bgmm = tp.BayesianGMM(n_components=2, random_state=0).fit(X)
>>> bgmm.predictive().log_prob(X[:2]).shape
torch.Size([2])
"""

from __future__ import annotations

import inspect
import math
import numbers
import warnings
from typing import Any

import numpy as np
import torch
from sklearn.exceptions import ConvergenceWarning, NotFittedError

from ._validation import DEFAULT_DTYPE, as_float_tensor, check_finite, check_int, safe_cholesky
from .distributions._linalg import half_logdet

__all__ = ["BayesianGMM"]

_INIT_PARAMS = ("kmeans", "k-means++", "random", "random_from_data")
_PRIOR_TYPES = ("dirichlet_process", "dirichlet_distribution")
_PARAM_NAMES = ("n_components", "covariance_type", "tol", "reg_covar", "max_iter", "n_init", "init_params",
                "weight_concentration_prior_type", "weight_concentration_prior", "mean_precision_prior",
                "mean_prior", "degrees_of_freedom_prior", "covariance_prior", "random_state", "warm_start",
                "verbose", "verbose_interval")
# Above this many components' worth of rank (rows of V per dimension), W⁻¹ is stored dense.
_LOW_RANK_RATIO = 0.5
_PRIOR_KEYS = ("mean_prior_", "covariance_prior_")


# --------------------------------------------------------------------------- batched VB-EM steps
# All helpers work on a leading batch axis B: X (B, N, d), resp (B, N, K), params[key] (B, K, ...).
# W_k⁻¹ is held either dense (``covariances_`` = W_k⁻¹/ν_k and its Cholesky factor) or, when the
# covariance prior is c·I and N + 1 <= d/2, as s_k I + V_kᵀ V_k with V_k (N + 1, d): the paper's
# 30 demonstrations in 300-D then cost O(N² d) per component instead of O(d³) (Woodbury identity
# and matrix determinant lemma); the dense matrices are formed once, when first asked for.

def _m_step(X: torch.Tensor, resp: torch.Tensor, priors: dict, reg_covar: float, dp: bool,
            low_rank: bool) -> dict:
    """Variational M-step (Bishop 10.51–10.63), in sklearn's order and with its ``reg_covar``.

    Counts N_k, means x̄_k and scatter N_k S_k (10.51–10.53, plus ``reg_covar`` on the diagonal of
    S_k); Dirichlet / stick-breaking weights (10.58), Gaussian (10.60–10.61), Wishart (10.62–10.63):
    W_k⁻¹ = W₀⁻¹ + N_k S_k + β₀N_k/(β₀+N_k) (x̄_k − m₀)(x̄_k − m₀)ᵀ = W₀⁻¹ + N_k·reg·I + V_kᵀV_k with the
    rows of V_k = √r_nk (x_n − x̄_k) and √(β₀N_k/β_k) (x̄_k − m₀).
    """
    nk = resp.sum(-2) + 10 * torch.finfo(resp.dtype).eps                 # (B, K)
    xk = resp.mT @ X / nk[..., None]                                     # (B, K, d)
    wcp = priors["weight_concentration"]
    if dp:
        tail = nk.flip(-1).cumsum(-1).flip(-1)[..., 1:]  # sum_{j > k} N_j
        a, b = 1.0 + nk, wcp + torch.cat([tail, torch.zeros_like(nk[..., :1])], -1)
    else:
        a, b = wcp + nk, None
    beta0, m0 = priors["mean_precision"], priors["mean"][:, None, :]
    beta = beta0 + nk
    means = (beta0 * m0 + nk[..., None] * xk) / beta[..., None]
    nu = priors["degrees_of_freedom"] + nk
    rows = torch.cat([resp.mT.sqrt()[..., None] * (X[:, None, :, :] - xk[:, :, None, :]),    # (B, K, N + 1, d)
                      (nk * beta0 / beta).sqrt()[..., None, None] * (xk - m0)[..., None, :]], -2)
    out = {"weight_concentration_a": a, "weight_concentration_b": b, "mean_precision_": beta, "means_": means,
           "degrees_of_freedom_": nu}
    cov0 = priors["covariance"]
    if low_rank:
        shift = cov0 + nk * reg_covar
        cap = rows @ rows.mT
        cap.diagonal(dim1=-2, dim2=-1).add_(shift[..., None])
        chol, info = torch.linalg.cholesky_ex(cap)
        out.update(shift=shift, factor=rows, capacitance_cholesky=chol)
    else:
        cov = rows.mT @ rows                                             # (B, K, d, d)
        if isinstance(cov0, torch.Tensor):
            cov += cov0[:, None]
            cov.diagonal(dim1=-2, dim2=-1).add_((nk * reg_covar)[..., None])
        else:
            cov.diagonal(dim1=-2, dim2=-1).add_((cov0 + nk * reg_covar)[..., None])
        cov /= nu[..., None, None]
        chol, info = torch.linalg.cholesky_ex(cov)
        out.update(covariances_=cov, covariance_cholesky_=chol)
    if (info != 0).any():
        raise ValueError("Fitting the mixture model failed because some components have ill-defined empirical "
                         "covariance (for instance caused by singleton or collapsed samples). Try to decrease "
                         "n_components, increase reg_covar or covariance_prior, or scale the input data.")
    return out


def _half_logdet(params: dict) -> torch.Tensor:
    """``½ log det Σ_k`` ``(B, K)``, Σ_k = ``covariances_`` (dense, or by the matrix determinant lemma)."""
    if "covariance_cholesky_" in params:
        return half_logdet(params["covariance_cholesky_"])
    shift, factor, nu = params["shift"], params["factor"], params["degrees_of_freedom_"]
    d, r = factor.shape[-1], factor.shape[-2]
    return 0.5 * ((d - r) * torch.log(shift) - d * torch.log(nu)) + half_logdet(params["capacitance_cholesky"])


def _mahalanobis(params: dict, diff: torch.Tensor) -> torch.Tensor:
    """``uᵀ Σ_k⁻¹ u`` ``(B, K, N)`` for ``diff`` u ``(B, K, N, d)``, Σ_k = ``covariances_`` (dense or Woodbury)."""
    if "covariance_cholesky_" in params:
        z = torch.linalg.solve_triangular(params["covariance_cholesky_"], diff.mT, upper=False)  # (B, K, d, N)
        return z.square().sum(-2)
    shift, factor, nu = params["shift"], params["factor"], params["degrees_of_freedom_"]
    z = torch.linalg.solve_triangular(params["capacitance_cholesky"], factor @ diff.mT, upper=False)  # (B, K, R, N)
    return nu[..., None] * (diff.square().sum(-1) - z.square().sum(-2)) / shift[..., None]


def _dense_covariances(params: dict, b: int | slice = slice(None)) -> torch.Tensor:
    """``covariances_`` = (s I + Vᵀ V)/ν ``(B, K, d, d)`` (or data set ``b`` of the batch) from the low-rank form."""
    factor = params["factor"][b]
    cov = factor.mT @ factor
    cov.diagonal(dim1=-2, dim2=-1).add_(params["shift"][b][..., None])
    cov /= params["degrees_of_freedom_"][b][..., None, None]
    return cov


def _per_data_set(fn, n: int) -> torch.Tensor:
    """``stack([fn(b) for b in range(n)])`` into one preallocated tensor: data set by data set, the
    (K, d, d) temporaries stay in cache, where one (B, K, d, d) pass is memory-bound."""
    first = fn(0)
    out = first.new_empty((n, *first.shape))
    out[0] = first
    for b in range(1, n):
        out[b] = fn(b)
    return out


def _log_weights(params: dict, dp: bool) -> torch.Tensor:
    """E[log π_k] ``(B, K)`` (Bishop 10.66; stick-breaking expectation for the Dirichlet process)."""
    a = params["weight_concentration_a"]
    if not dp:
        return torch.digamma(a) - torch.digamma(a.sum(-1, keepdim=True))
    b = params["weight_concentration_b"]
    dsum = torch.digamma(a + b)
    cum = torch.cumsum(torch.digamma(b) - dsum, -1)
    return torch.digamma(a) - dsum + torch.cat([torch.zeros_like(cum[..., :1]), cum[..., :-1]], -1)


def _log_prob(X: torch.Tensor, params: dict) -> torch.Tensor:
    """E[log N(x | μ_k, Λ_k⁻¹)] up to sklearn's constants ``(B, N, K)`` (Bishop 10.64–10.65)."""
    d = X.shape[-1]
    nu, beta = params["degrees_of_freedom_"], params["mean_precision_"]
    maha = _mahalanobis(params, X[:, None, :, :] - params["means_"][:, :, None, :])
    log_gauss = -0.5 * (d * math.log(2 * math.pi) + maha) - (_half_logdet(params) + 0.5 * d * torch.log(nu))[..., None]
    i = torch.arange(d, dtype=nu.dtype, device=nu.device)
    log_lambda = d * math.log(2.0) + torch.digamma(0.5 * (nu[..., None] - i)).sum(-1)
    return (log_gauss + 0.5 * (log_lambda - d / beta)[..., None]).mT


def _weighted_log_prob(X: torch.Tensor, params: dict, dp: bool) -> torch.Tensor:
    return _log_prob(X, params) + _log_weights(params, dp)[:, None, :]


def _e_step(X: torch.Tensor, params: dict, dp: bool) -> torch.Tensor:
    """Log responsibilities ``(B, N, K)`` (Bishop 10.67)."""
    wlp = _weighted_log_prob(X, params, dp)
    return wlp - torch.logsumexp(wlp, -1, keepdim=True)


def _lower_bound(log_resp: torch.Tensor, params: dict, dp: bool) -> torch.Tensor:
    """sklearn's variational lower bound (Bishop 10.70–10.77 up to constants) ``(B,)``."""
    nu, beta = params["degrees_of_freedom_"], params["mean_precision_"]
    d = params["means_"].shape[-1]
    log_det_prec_chol = -_half_logdet(params) - 0.5 * d * torch.log(nu)
    i = torch.arange(d, dtype=nu.dtype, device=nu.device)
    log_wishart = -(nu * log_det_prec_chol + nu * d * 0.5 * math.log(2.0)
                    + torch.lgamma(0.5 * (nu[..., None] - i)).sum(-1)).sum(-1)
    a = params["weight_concentration_a"]
    if dp:
        b = params["weight_concentration_b"]
        log_norm_weight = -(torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(a + b)).sum(-1)
    else:
        log_norm_weight = torch.lgamma(a.sum(-1)) - torch.lgamma(a).sum(-1)
    entropy = -(log_resp.exp() * log_resp).sum((-2, -1))
    return entropy - log_wishart - log_norm_weight - 0.5 * d * torch.log(beta).sum(-1)


def _expected_weights(params: dict, dp: bool) -> torch.Tensor:
    """E[π_k] ``(B, K)``: α/Σα, or the stick-breaking expectation (sklearn's ``weights_``)."""
    a = params["weight_concentration_a"]
    if not dp:
        return a / a.sum(-1, keepdim=True)
    b = params["weight_concentration_b"]
    frac = b / (a + b)
    w = a / (a + b) * torch.cat([torch.ones_like(a[..., :1]), torch.cumprod(frac[..., :-1], -1)], -1)
    return w / w.sum(-1, keepdim=True)


def _select(params: dict, idx: torch.Tensor) -> dict:
    return {k: (None if v is None else v[idx]) for k, v in params.items()}


def _scatter(target: dict, idx: torch.Tensor, source: dict) -> None:
    for k, v in source.items():
        if v is not None:
            target[k][idx] = v


# --------------------------------------------------------------------------- estimator
class BayesianGMM:
    r"""Variational Bayesian Gaussian mixture with full covariances (Bishop §10.2), in torch.

    Parameters are those of :class:`sklearn.mixture.BayesianGaussianMixture` with the same defaults;
    only ``covariance_type="full"`` is implemented.

    Parameters
    ----------
    n_components:
        Maximum number of components ``K``.
    covariance_type:
        Must be ``"full"``.
    tol:
        Convergence threshold on the change of the lower bound between iterations.
    reg_covar:
        Added to the diagonal of each component's empirical covariance.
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
        m₀ ``(d,)`` (or ``(B, d)`` for batched data); ``None`` means the data mean.
    degrees_of_freedom_prior:
        ν₀ > d − 1; ``None`` means ``d``.
    covariance_prior:
        W₀⁻¹: a ``(d, d)`` (or ``(B, d, d)``) matrix, a positive float ``c`` meaning ``c·I``
        (the paper: 0.1² = 0.01), or ``None`` for the empirical covariance of the data.
    random_state:
        Seed (int), ``numpy.random.RandomState`` or ``None``. With an int every data set of a batch
        gets its own ``RandomState(seed)``, so a batched fit equals fits one by one.
    warm_start:
        If true, a second ``fit`` starts from the previous solution (one initialisation).
    verbose, verbose_interval:
        Progress printing as in sklearn.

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
        (ν_k W_k)⁻¹, ν_k W_k and its upper-triangular factor ``U`` with ``precisions_ = U Uᵀ`` (sklearn's
        convention); the last two are computed on first access.
    weight_concentration_prior_, mean_precision_prior_, mean_prior_, degrees_of_freedom_prior_,
    covariance_prior_:
        The priors actually used.
    lower_bound_, lower_bounds_, converged_, n_iter_:
        Final lower bound, its history over the iterations of the best initialisation, convergence
        flag and number of iterations — Python scalars for one data set, tensors ``(B,)`` (and a list
        of lists for ``lower_bounds_``) for a batch.

    Notes
    -----
    On ~30 points in ~300 dimensions the k-means responsibilities are already 0/1 and the bound
    stops moving after two iterations (DESIGN §4): the initialisation decides the fit, so it is
    deterministic from ``random_state``.
    """

    def __init__(
        self,
        n_components: int = 1,
        *,
        covariance_type: str = "full",
        tol: float = 1e-3,
        reg_covar: float = 1e-6,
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

    def __repr__(self) -> str:
        defaults = {k: p.default for k, p in inspect.signature(type(self).__init__).parameters.items()}

        def same(value: Any, default: Any) -> bool:
            return value is default or (isinstance(value, (int, float, str)) and value == default)

        changed = {k: getattr(self, k) for k in _PARAM_NAMES if not same(getattr(self, k), defaults[k])}
        return "BayesianGMM(" + ", ".join(f"{k}={v!r}" for k, v in changed.items()) + ")"

    def get_params(self, deep: bool = True) -> dict:
        """Hyper-parameters as a dict (sklearn estimator contract)."""
        return {k: getattr(self, k) for k in _PARAM_NAMES}

    def set_params(self, **params: Any) -> "BayesianGMM":
        for key, value in params.items():
            if key not in _PARAM_NAMES:
                raise ValueError(f"unknown parameter {key!r}; valid are {', '.join(_PARAM_NAMES)}")
            setattr(self, key, value)
        return self

    # ------------------------------------------------------------------ checks
    @property
    def _dp(self) -> bool:
        return self.weight_concentration_prior_type == "dirichlet_process"

    def _check_hyperparameters(self) -> None:
        check_int(self.n_components, "n_components", 1)
        if self.covariance_type != "full":
            raise ValueError(f'covariance_type must be "full" (the only one implemented); got {self.covariance_type!r}')
        for name in ("tol", "reg_covar"):
            v = getattr(self, name)
            if not isinstance(v, numbers.Real) or not v >= 0 or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number >= 0; got {v!r}")
        check_int(self.max_iter, "max_iter", 0)
        check_int(self.n_init, "n_init", 1)
        if self.init_params not in _INIT_PARAMS:
            raise ValueError(f"init_params must be one of {_INIT_PARAMS}; got {self.init_params!r}")
        if self.weight_concentration_prior_type not in _PRIOR_TYPES:
            raise ValueError(f"weight_concentration_prior_type must be one of {_PRIOR_TYPES}; "
                             f"got {self.weight_concentration_prior_type!r}")
        for name in ("weight_concentration_prior", "mean_precision_prior"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, numbers.Real) or not v > 0 or not math.isfinite(v)):
                raise ValueError(f"{name} must be None or a finite number > 0; got {v!r}")

    def _check_X(self, X: Any, name: str = "X") -> torch.Tensor:
        X = as_float_tensor(X, name, dtype=DEFAULT_DTYPE)
        if X.dim() not in (2, 3):
            raise ValueError(f"{name} must have shape (N, d) or (B, N, d); got shape {tuple(X.shape)}")
        check_finite(X, name)
        return X

    def _priors(self, X: torch.Tensor) -> dict:
        """Priors for batched data ``X (B, N, d)``, defaults as sklearn's ``_check_parameters``."""
        B, N, d = X.shape
        opts = {"dtype": X.dtype, "device": X.device}
        wcp = 1.0 / self.n_components if self.weight_concentration_prior is None else float(self.weight_concentration_prior)
        beta0 = 1.0 if self.mean_precision_prior is None else float(self.mean_precision_prior)
        if self.mean_prior is None:
            m0 = X.mean(-2)
        else:
            m0 = as_float_tensor(self.mean_prior, "mean_prior", **opts)
            if m0.shape not in ((d,), (B, d)):
                raise ValueError(f"mean_prior must have shape ({d},) or ({B}, {d}); got {tuple(m0.shape)}")
            check_finite(m0, "mean_prior")
            m0 = m0.expand(B, d)
        if self.degrees_of_freedom_prior is None:
            nu0 = float(d)
        elif (isinstance(self.degrees_of_freedom_prior, numbers.Real) and self.degrees_of_freedom_prior > d - 1.0
              and math.isfinite(self.degrees_of_freedom_prior)):
            nu0 = float(self.degrees_of_freedom_prior)
        else:
            raise ValueError(f"degrees_of_freedom_prior must be a finite number > n_features - 1 = {d - 1}; "
                             f"got {self.degrees_of_freedom_prior!r}")
        c0 = self.covariance_prior
        if c0 is None:
            centred = X - X.mean(-2, keepdim=True)
            cov0 = centred.mT @ centred / (N - 1)
        elif isinstance(c0, numbers.Real):
            if not c0 > 0 or not math.isfinite(c0):
                raise ValueError(f"covariance_prior as a number must be finite and > 0; got {c0!r}")
            cov0 = float(c0)
        else:
            cov0 = as_float_tensor(c0, "covariance_prior", **opts)
            if cov0.shape not in ((d, d), (B, d, d)):
                raise ValueError(f"covariance_prior must be a number or have shape ({d}, {d}) or ({B}, {d}, {d}); "
                                 f"got {tuple(cov0.shape)}")
            check_finite(cov0, "covariance_prior")
            if not torch.allclose(cov0, cov0.mT) or (torch.linalg.cholesky_ex(cov0)[1] != 0).any():
                raise ValueError("covariance_prior must be symmetric positive definite")
            cov0 = cov0.expand(B, d, d)
        return {"weight_concentration": wcp, "mean_precision": beta0, "mean": m0,
                "degrees_of_freedom": nu0, "covariance": cov0}

    def _rngs(self, B: int) -> list:
        if isinstance(self.random_state, numbers.Integral) and not isinstance(self.random_state, bool):
            return [np.random.RandomState(int(self.random_state)) for _ in range(B)]
        from sklearn.utils import check_random_state
        rng = check_random_state(self.random_state)
        return [rng] * B

    def _initial_resp(self, X: np.ndarray, rng: np.random.RandomState) -> np.ndarray:
        """Initial responsibilities ``(N, K)`` of one data set, drawn exactly as sklearn does."""
        n, K = X.shape[0], self.n_components
        resp = np.zeros((n, K))
        if self.init_params == "kmeans":
            from sklearn.cluster import KMeans
            labels = KMeans(n_clusters=K, n_init=1, random_state=rng).fit(X).labels_
            resp[np.arange(n), labels] = 1
        elif self.init_params == "random":
            resp = rng.uniform(size=(n, K))
            resp /= resp.sum(1)[:, None]
        elif self.init_params == "random_from_data":
            resp[rng.choice(n, size=K, replace=False), np.arange(K)] = 1
        else:
            from sklearn.cluster import kmeans_plusplus
            _, indices = kmeans_plusplus(X, K, random_state=rng)
            resp[indices, np.arange(K)] = 1
        return resp

    # ------------------------------------------------------------------ fitting
    def fit(self, X: Any, y: Any = None, *, init_resp: Any = None) -> "BayesianGMM":
        """Fit by variational EM.

        Parameters
        ----------
        X: (N, d) or (B, N, d)
            Data (numpy or tensor; not modified). A leading ``B`` fits ``B`` independent data sets.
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

    def fit_predict(self, X: Any, y: Any = None, *, init_resp: Any = None) -> torch.Tensor:
        """Fit and return the labels ``(N,)`` / ``(B, N)`` of the training data (final E-step)."""
        Xb = self._fit(X, init_resp)
        return self._unbatch(_e_step(Xb, self._params, self._dp).argmax(-1))

    def _fit(self, X: Any, init_resp: Any) -> torch.Tensor:
        self._check_hyperparameters()
        X = self._check_X(X)
        batched = X.dim() == 3
        Xb = X if batched else X[None]
        B, N, d = Xb.shape
        K = self.n_components
        if N < 2:
            raise ValueError(f"X must hold at least 2 samples (axis -2); got {N}")
        if N < K:
            raise ValueError(f"n_components = {K} must be <= the number of samples N = {N}")
        priors = self._priors(Xb)
        low_rank = isinstance(priors["covariance"], float) and N + 1 <= _LOW_RANK_RATIO * d
        do_init = not (self.warm_start and hasattr(self, "_params"))
        if not do_init and (self._batched != batched or self._params["means_"].shape[0] != B
                            or self._params["means_"].shape[-1] != d):
            raise ValueError("warm_start needs data of the same batch size and dimension as the previous fit; "
                             f"previous means_ {tuple(self.means_.shape)}, got X {tuple(X.shape)}")
        resp0 = None if init_resp is None else self._check_init_resp(init_resp, B, N, batched, Xb.device)
        n_init = self.n_init if do_init and resp0 is None else 1
        rngs = self._rngs(B)
        opts = {"dtype": Xb.dtype, "device": Xb.device}

        best: dict | None = None
        best_lb = torch.full((B,), -math.inf, dtype=Xb.dtype)  # bookkeeping lives on the CPU
        best_iter = torch.zeros(B, dtype=torch.long)
        best_conv = torch.zeros(B, dtype=torch.bool)
        best_hist: list[list[float]] = [[] for _ in range(B)]
        for init in range(n_init):
            if self.verbose:
                print(f"Initialization {init}")
            if do_init:
                resp = resp0 if resp0 is not None else torch.as_tensor(
                    np.stack([self._initial_resp(Xb[b].cpu().numpy(), rngs[b]) for b in range(B)]), **opts)
                params = _m_step(Xb, resp, priors, self.reg_covar, self._dp, low_rank)
                lb = torch.full((B,), -math.inf, dtype=Xb.dtype)
            else:
                params = {k: None if v is None else v.clone() for k, v in self._params.items() if k not in _PRIOR_KEYS}
                lb = self._lower_bound.clone()
            params, lb, n_iter, conv, hist = self._run_em(Xb, params, priors, lb, low_rank)
            better = (lb > best_lb) | torch.isinf(best_lb)
            if best is None:
                best = params
            else:
                chosen = better.nonzero().flatten()
                _scatter(best, chosen, _select(params, chosen))
            best_lb = torch.where(better, lb, best_lb)
            best_iter = torch.where(better, n_iter, best_iter)
            best_conv = torch.where(better, conv, best_conv)
            best_hist = [h if bool(better[b]) else best_hist[b] for b, h in enumerate(hist)]
        if self.max_iter > 0 and not bool(best_conv.all()):
            warnings.warn("Best performing initialization did not converge. Try different init parameters, "
                          "or increase max_iter, tol, or check for degenerate data.", ConvergenceWarning)
        best["mean_prior_"] = priors["mean"].clone()
        if isinstance(priors["covariance"], torch.Tensor):
            best["covariance_prior_"] = priors["covariance"].clone()
        self._set_fitted(best, priors, batched, best_lb, best_iter, best_conv, best_hist)
        return Xb

    def _check_init_resp(self, init_resp: Any, B: int, N: int, batched: bool, device: torch.device) -> torch.Tensor:
        resp = as_float_tensor(init_resp, "init_resp", dtype=DEFAULT_DTYPE, device=device)
        expected = (B, N, self.n_components) if batched else (N, self.n_components)
        if tuple(resp.shape) != expected:
            raise ValueError(f"init_resp must have shape {expected}; got {tuple(resp.shape)}")
        check_finite(resp, "init_resp")
        if (resp < 0).any() or not torch.allclose(resp.sum(-1), torch.ones((), dtype=resp.dtype)):
            raise ValueError("init_resp must be non-negative with rows summing to one")
        return resp if batched else resp[None]

    def _run_em(self, X: torch.Tensor, params: dict, priors: dict, lb: torch.Tensor, low_rank: bool):
        """VB-EM from ``params`` for all data sets; converged data sets are frozen (so batched == one by one)."""
        B = X.shape[0]
        n_iter = torch.zeros(B, dtype=torch.long)
        conv = torch.zeros(B, dtype=torch.bool)
        hist: list[list[float]] = [[] for _ in range(B)]
        for it in range(1, self.max_iter + 1):
            active = (~conv).nonzero().flatten()
            if active.numel() == 0:
                break
            everyone = active.numel() == B
            sub_priors = priors if everyone else {k: (v[active] if isinstance(v, torch.Tensor) else v)
                                                  for k, v in priors.items()}
            Xa = X if everyone else X[active]
            log_resp = _e_step(Xa, params if everyone else _select(params, active), self._dp)
            new = _m_step(Xa, log_resp.exp(), sub_priors, self.reg_covar, self._dp, low_rank)
            new_lb = _lower_bound(log_resp, new, self._dp).cpu()
            change = new_lb - lb[active]
            if everyone:
                params = new
            else:
                _scatter(params, active, new)
            lb[active] = new_lb
            n_iter[active] = it
            for j, b in enumerate(active.tolist()):
                hist[b].append(float(new_lb[j]))
            conv[active] = change.abs() < self.tol
            if self.verbose and it % self.verbose_interval == 0:
                print(f"  Iteration {it}: {active.numel()} data set(s) still running")
        return params, lb, n_iter, conv, hist

    def _set_fitted(self, params: dict, priors: dict, batched: bool, lb: torch.Tensor, n_iter: torch.Tensor,
                    conv: torch.Tensor, hist: list) -> None:
        self._params = params
        self._batched = batched
        self._lower_bound = lb
        self._cache: dict = {}
        self.weight_concentration_prior_ = priors["weight_concentration"]
        self.mean_precision_prior_ = priors["mean_precision"]
        self.degrees_of_freedom_prior_ = priors["degrees_of_freedom"]
        cov0 = priors.get("covariance")
        self._covariance_prior_scalar = cov0 if isinstance(cov0, float) else None
        if batched:
            self.lower_bound_, self.n_iter_, self.converged_, self.lower_bounds_ = lb, n_iter, conv, hist
        else:
            self.lower_bound_, self.n_iter_ = float(lb[0]), int(n_iter[0])
            self.converged_, self.lower_bounds_ = bool(conv[0]), hist[0]

    # ------------------------------------------------------------------ fitted attributes
    def _check_is_fitted(self) -> None:
        if not hasattr(self, "_params"):
            raise NotFittedError("This BayesianGMM instance is not fitted yet. Call 'fit' with appropriate "
                                 "arguments before using this estimator.")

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
        if key == "weights_":
            return _expected_weights(p, self._dp)
        n = p["means_"].shape[0]
        if key == "covariances_":
            return _per_data_set(lambda b: _dense_covariances(p, b), n)
        if key == "covariance_cholesky_":
            if "covariances_" in self._cache or "factor" not in p:
                return safe_cholesky(self._get("covariances_"), "covariances_")
            return _per_data_set(lambda b: safe_cholesky(_dense_covariances(p, b), "covariances_"), n)
        if key == "predictive_scale_tril":
            nu, beta = p["degrees_of_freedom_"], p["mean_precision_"]
            ratio = (1.0 + beta) * nu / ((nu + 1.0 - p["means_"].shape[-1]) * beta)  # S_k = ratio · covariances_
            if "factor" not in p or "covariance_cholesky_" in self._cache:
                return ratio.sqrt()[..., None, None] * self._get("covariance_cholesky_")
            return _per_data_set(lambda b: safe_cholesky(_dense_covariances(p, b).mul_(ratio[b][:, None, None]),
                                                         "predictive scale"), n)
        if key == "precisions_cholesky_":
            chol = self._get("covariance_cholesky_")
            eye = torch.eye(chol.shape[-1], dtype=chol.dtype, device=chol.device).expand_as(chol[0])
            return _per_data_set(lambda b: torch.linalg.solve_triangular(chol[b], eye, upper=False).mT, n)
        if key == "precisions_":
            u = self._get("precisions_cholesky_")
            return _per_data_set(lambda b: u[b] @ u[b].mT, n)
        if key == "covariance_prior_":
            m0 = p["mean_prior_"]
            eye = torch.eye(m0.shape[-1], dtype=m0.dtype, device=m0.device)
            return (self._covariance_prior_scalar * eye).expand(m0.shape[0], -1, -1)
        raise KeyError(key)

    def _fitted(self, key: str) -> torch.Tensor:
        return self._unbatch(self._get(key))

    @property
    def is_batched(self) -> bool:
        """Whether the model was fitted on a batch ``(B, N, d)`` of data sets."""
        self._check_is_fitted()
        return self._batched

    @property
    def n_features_in_(self) -> int:
        return int(self._get("means_").shape[-1])

    means_ = property(lambda self: self._fitted("means_"), doc="m_k ``(..., K, d)``.")
    covariances_ = property(lambda self: self._fitted("covariances_"), doc="(ν_k W_k)⁻¹ ``(..., K, d, d)``.")
    mean_precision_ = property(lambda self: self._fitted("mean_precision_"), doc="β_k ``(..., K)``.")
    degrees_of_freedom_ = property(lambda self: self._fitted("degrees_of_freedom_"), doc="ν_k ``(..., K)``.")
    mean_prior_ = property(lambda self: self._fitted("mean_prior_"), doc="m₀ ``(..., d)``.")
    covariance_prior_ = property(lambda self: self._fitted("covariance_prior_"), doc="W₀⁻¹ ``(..., d, d)``.")
    weights_ = property(lambda self: self._fitted("weights_"), doc="E[π_k] ``(..., K)``.")
    precisions_ = property(lambda self: self._fitted("precisions_"), doc="ν_k W_k ``(..., K, d, d)``.")
    precisions_cholesky_ = property(
        lambda self: self._fitted("precisions_cholesky_"),
        doc="Upper-triangular ``U = L⁻ᵀ`` with ``covariances_ = L Lᵀ``, ``precisions_ = U Uᵀ`` (sklearn's convention).")

    @property
    def weight_concentration_(self) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """α_k ``(..., K)``, or the stick-breaking Beta parameters ``(γ_k1, γ_k2)``."""
        a = self._fitted("weight_concentration_a")
        return (a, self._fitted("weight_concentration_b")) if self._dp else a

    # ------------------------------------------------------------------ inference
    def _check_query(self, X: Any, name: str = "X") -> torch.Tensor:
        """Queries as ``(B, n, d)``: ``(n, d)`` for one model, ``(B, n, d)`` or ``(n, d)`` for a batch."""
        self._check_is_fitted()
        means = self._params["means_"]
        X = as_float_tensor(X, name, dtype=means.dtype, device=means.device)
        d, B = means.shape[-1], means.shape[0]
        ok = X.dim() == 2 or (self._batched and X.dim() == 3 and X.shape[0] == B)
        if not ok or X.shape[-1] != d:
            expected = f"(n, {d})" + (f" or ({B}, n, {d})" if self._batched else "")
            raise ValueError(f"{name} must have shape {expected}; got {tuple(X.shape)}")
        check_finite(X, name)
        return X.expand(B, *X.shape[-2:]) if X.dim() == 2 else X

    def score_samples(self, X: Any) -> torch.Tensor:
        """sklearn's per-sample score ``logsumexp_k(E[log π_k] + E[log N(x | μ_k, Λ_k⁻¹)])`` ``(n,)`` / ``(B, n)``.

        This is the variational quantity sklearn reports, not the posterior predictive density:
        use ``predictive().log_prob(x)`` for that.
        """
        Xb = self._check_query(X)
        return self._unbatch(torch.logsumexp(_weighted_log_prob(Xb, self._params, self._dp), -1))

    def score(self, X: Any, y: Any = None) -> float | torch.Tensor:
        """Mean of :meth:`score_samples` (a float, or ``(B,)`` for a batch)."""
        s = self.score_samples(X).mean(-1)
        return s if self._batched else float(s)

    def predict_proba(self, X: Any) -> torch.Tensor:
        """Responsibilities ``(n, K)`` / ``(B, n, K)``."""
        return self._unbatch(_e_step(self._check_query(X), self._params, self._dp).exp())

    def predict(self, X: Any) -> torch.Tensor:
        """Most responsible component ``(n,)`` / ``(B, n)``."""
        return self._unbatch(_weighted_log_prob(self._check_query(X), self._params, self._dp).argmax(-1))

    def sample(self, n_samples: int = 1, random_state: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Samples of the point-estimate Gaussian mixture (``weights_``, ``means_``, ``covariances_``), as sklearn.

        Parameters
        ----------
        n_samples:
            Number of samples ``n >= 1``.
        random_state:
            Seed of a ``torch.Generator``; ``None`` uses ``self.random_state`` when it is an int.

        Returns
        -------
        X: (n, d) or (B, n, d)
            Samples, grouped by component as sklearn does.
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
        labels = torch.multinomial(self._get("weights_"), n_samples, replacement=True, generator=gen).sort(-1).values  # (B, n)
        means, chol = self._get("means_"), self._get("covariance_cholesky_")
        z = torch.randn(*labels.shape, means.shape[-1], 1, dtype=means.dtype, device=means.device, generator=gen)
        b = torch.arange(labels.shape[0], device=labels.device)[:, None]
        X = means[b, labels] + (chol[b, labels] @ z).squeeze(-1)
        return self._unbatch(X), self._unbatch(labels)

    def predictive(self):
        r"""Posterior predictive: a mixture of multivariate Student-t (Bishop 10.81, paper eq 6–7).

        Component k has weight E[π_k] (``weights_``), location m_k, degrees of freedom
        ν̂_k = ν_k + 1 − d and scale S_k = (1 + β_k) / (ν̂_k β_k) · W_k⁻¹ (DESIGN §3.2: the paper's L̂_k is
        the precision S_k⁻¹). Since S_k = (1+β_k) ν_k / (ν̂_k β_k) · ``covariances_``, its Cholesky factor is
        that of the scaled ``covariances_`` (``sqrt(ratio) · L_k``): no inverse is formed. Computed once
        and cached.

        A component that holds few points has ν̂_k ≈ N_k + 1 (with the default ν₀ = d): df ≤ 2 means
        an infinite covariance. This is the model, not clipped; ``moment_match`` then refuses it.

        Returns
        -------
        StudentTMixture
            ``batch_shape`` ``()`` or ``(B,)``, ``event_shape`` ``(d,)``.
        """
        self._check_is_fitted()
        from .distributions import StudentTMixture

        p = self._params
        df = p["degrees_of_freedom_"] + 1.0 - p["means_"].shape[-1]
        return StudentTMixture(self._unbatch(self._get("weights_")), self._unbatch(df), self._unbatch(p["means_"]),
                               self._fitted("predictive_scale_tril"), validate_args=False)  # valid by construction

    # ------------------------------------------------------------------ conversion and state
    @classmethod
    def from_sklearn(cls, model: Any) -> "BayesianGMM":
        """Convert a fitted ``sklearn.mixture.BayesianGaussianMixture`` (``covariance_type="full"``).

        The covariance factor is recovered from ``precisions_cholesky_`` by a triangular solve
        (``L = U⁻ᵀ``), the same factor sklearn used internally.
        """
        from sklearn.mixture import BayesianGaussianMixture

        if not isinstance(model, BayesianGaussianMixture):
            raise TypeError(f"model must be a sklearn BayesianGaussianMixture; got {type(model).__name__}")
        if not hasattr(model, "converged_"):
            raise NotFittedError("model must be fitted before conversion")
        if model.covariance_type != "full":
            raise ValueError(f'model.covariance_type must be "full"; got {model.covariance_type!r}')
        params = {k: v for k, v in model.get_params().items() if k in _PARAM_NAMES}
        new = cls(**params)

        def t(a: Any) -> torch.Tensor:
            return torch.as_tensor(np.asarray(a, dtype=np.float64))[None]

        u = t(model.precisions_cholesky_)
        eye = torch.eye(u.shape[-1], dtype=u.dtype).expand_as(u)
        dp = model.weight_concentration_prior_type == "dirichlet_process"
        wc = model.weight_concentration_
        d = u.shape[-1]
        cov_prior = model.covariance_prior_
        state = {
            "weight_concentration_a": t(wc[0] if dp else wc), "weight_concentration_b": t(wc[1]) if dp else None,
            "mean_precision_": t(model.mean_precision_), "means_": t(model.means_),
            "degrees_of_freedom_": t(model.degrees_of_freedom_), "covariances_": t(model.covariances_),
            "covariance_cholesky_": torch.linalg.solve_triangular(u.mT, eye, upper=False),
            "mean_prior_": t(model.mean_prior_),
            "covariance_prior_": t(cov_prior if np.ndim(cov_prior) == 2 else float(cov_prior) * np.eye(d)),
        }
        priors = {"weight_concentration": float(model.weight_concentration_prior_),
                  "mean_precision": float(model.mean_precision_prior_),
                  "degrees_of_freedom": float(model.degrees_of_freedom_prior_)}
        new._set_fitted(state, priors, False, torch.tensor([float(model.lower_bound_)], dtype=DEFAULT_DTYPE),
                        torch.tensor([int(model.n_iter_)]), torch.tensor([bool(model.converged_)]),
                        [list(map(float, getattr(model, "lower_bounds_", [])))])
        return new

    def get_state(self) -> tuple[dict, dict[str, torch.Tensor]]:
        """``(config, tensors)``: JSON-able hyper-parameters / scalars and the fitted tensors (exact round trip)."""
        self._check_is_fitted()
        params = self.get_params()
        for key in ("mean_prior", "covariance_prior"):  # array-valued priors live in the tensors
            if params[key] is not None and not isinstance(params[key], numbers.Real):
                params[key] = "tensor"
        if not isinstance(params["random_state"], (numbers.Integral, type(None))):
            params["random_state"] = None
        tensors = {k: v.contiguous() for k, v in self._params.items() if v is not None}
        if self._covariance_prior_scalar is not None:
            tensors.pop("covariance_prior_", None)
        tensors["lower_bound"] = self._lower_bound
        tensors["n_iter"] = torch.as_tensor(self.n_iter_).reshape(-1)
        tensors["converged"] = torch.as_tensor(self.converged_).reshape(-1)
        config = {"params": params, "batched": self._batched,
                  "priors": {"weight_concentration": self.weight_concentration_prior_,
                             "mean_precision": self.mean_precision_prior_,
                             "degrees_of_freedom": self.degrees_of_freedom_prior_,
                             "covariance": self._covariance_prior_scalar},
                  "lower_bounds": self.lower_bounds_ if self._batched else [self.lower_bounds_]}
        return config, tensors

    @classmethod
    def from_state(cls, config: dict, tensors: dict[str, torch.Tensor]) -> "BayesianGMM":
        """Inverse of :meth:`get_state`."""
        params = dict(config["params"])
        if params["mean_prior"] == "tensor":
            params["mean_prior"] = tensors["mean_prior_"]
        if params["covariance_prior"] == "tensor":
            params["covariance_prior"] = tensors["covariance_prior_"]
        new = cls(**params)
        state = {k: v for k, v in tensors.items() if k not in ("lower_bound", "n_iter", "converged")}
        state.setdefault("weight_concentration_b", None)
        new._set_fitted(state, config["priors"], config["batched"], tensors["lower_bound"], tensors["n_iter"],
                        tensors["converged"].to(torch.bool), [list(h) for h in config["lower_bounds"]])
        return new

