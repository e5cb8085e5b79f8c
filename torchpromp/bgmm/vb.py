"""The variational Bayes updates of a Gaussian mixture (Bishop, *PRML*, §10.2), batched.

Each function works on a leading batch axis ``B`` of independent data sets: data ``X (B, N, d)``,
responsibilities ``resp (B, N, K)``, fitted tensors ``(B, K, ...)``. The order of the updates,
the ``reg_covar`` term and the lower bound are scikit-learn's
(:class:`sklearn.mixture.BayesianGaussianMixture` with ``covariance_type="full"``), so the two
agree to rounding from the same initial responsibilities.

The fitted parameters travel in a ``dict``: ``weight_concentration_a`` / ``weight_concentration_b``
(α_k, or the stick-breaking Beta parameters γ_k1, γ_k2; ``b`` is ``None`` for the Dirichlet
distribution), ``mean_precision_`` β_k, ``means_`` m_k, ``degrees_of_freedom_`` ν_k and
``covariance``, a :mod:`~torchpromp.bgmm.covariance` representation of ``Σ_k = W_k⁻¹ / ν_k``.
The priors travel in a ``dict`` with keys ``weight_concentration``, ``mean_precision`` (floats),
``mean`` ``(B, d)``, ``degrees_of_freedom`` (float), ``covariance`` (``(B, d, d)``, or ``(B,)``
holding ``c`` for ``c·I``) and ``reg_covar`` ``(B,)`` (sklearn's diagonal regulariser, per data
set).
"""

from __future__ import annotations

import math

import torch

from .covariance import DenseCovariance, LowRankCovariance

__all__ = [
    "COLLAPSED_MESSAGE",
    "e_step",
    "evidence_lower_bound",
    "expected_log_gaussian",
    "expected_log_weights",
    "expected_weights",
    "lower_bound",
    "m_step",
    "statistics",
    "update_gaussian",
    "update_weights",
    "update_wishart",
    "weighted_log_prob",
]

COLLAPSED_MESSAGE = (
    "Fitting the mixture model failed because some components have ill-defined empirical "
    "covariance (for instance caused by singleton or collapsed samples). Try to decrease "
    "n_components, increase reg_covar or covariance_prior, or scale the input data."
)


def statistics(X: torch.Tensor, resp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Counts ``N_k`` ``(B, K)`` and means ``x̄_k`` ``(B, K, d)`` (Bishop 10.51–10.52).

    ``N_k`` gets sklearn's ``10·eps`` so that an empty component divides safely.
    """
    nk = resp.sum(-2) + 10 * torch.finfo(resp.dtype).eps
    return nk, resp.mT @ X / nk[..., None]


def update_weights(
    nk: torch.Tensor, concentration: float, dirichlet_process: bool
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Posterior weight concentration ``(a, b)``, each ``(B, K)``.

    Dirichlet distribution: ``α_k = α₀ + N_k`` (Bishop 10.58), ``b = None``. Dirichlet process
    (truncated stick-breaking): ``γ_k1 = 1 + N_k``, ``γ_k2 = α₀ + Σ_{j>k} N_j``.
    """
    if not dirichlet_process:
        return concentration + nk, None
    tail = nk.flip(-1).cumsum(-1).flip(-1)[..., 1:]  # Σ_{j > k} N_j
    return 1.0 + nk, concentration + torch.cat([tail, torch.zeros_like(nk[..., :1])], -1)


def update_gaussian(
    nk: torch.Tensor, xk: torch.Tensor, beta0: float, m0: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``β_k = β₀ + N_k`` (Bishop 10.60), ``m_k = (β₀ m₀ + N_k x̄_k) / β_k`` (10.61).

    ``m0`` ``(B, d)``; returns ``(B, K)`` and ``(B, K, d)``.
    """
    beta = beta0 + nk
    return beta, (beta0 * m0[:, None, :] + nk[..., None] * xk) / beta[..., None]


def update_wishart(
    X: torch.Tensor,
    resp: torch.Tensor,
    nk: torch.Tensor,
    xk: torch.Tensor,
    beta: torch.Tensor,
    priors: dict,
    low_rank: bool,
):
    """``ν_k = ν₀ + N_k`` (Bishop 10.63) and ``Σ_k = W_k⁻¹ / ν_k`` with W_k⁻¹ from 10.62.

    ``W_k⁻¹ = W₀⁻¹ + N_k S_k + β₀N_k/β_k (x̄_k − m₀)(x̄_k − m₀)ᵀ = W₀⁻¹ + N_k·reg·I + V_kᵀ V_k``,
    the rows of ``V_k`` being ``√r_nk (x_n − x̄_k)`` (the scatter ``N_k S_k`` of 10.53) and
    ``√(β₀N_k/β_k) (x̄_k − m₀)``; sklearn's ``reg_covar`` (``priors["reg_covar"]``) adds
    ``N_k · reg_covar`` to the diagonal.

    Returns
    -------
    nu: (B, K)
    covariance:
        :class:`LowRankCovariance` when ``low_rank`` (needs a prior ``c·I``), else
        :class:`DenseCovariance`.

    Raises
    ------
    ValueError
        If a component's ``W_k⁻¹`` is not positive definite.
    """
    beta0, m0 = priors["mean_precision"], priors["mean"][:, None, :]
    nu = priors["degrees_of_freedom"] + nk
    reg = nk * priors["reg_covar"][:, None]
    shift_rows = (nk * beta0 / beta).sqrt()[..., None] * (xk - m0)  # (B, K, d)
    if low_rank:
        rows = torch.cat(
            [
                resp.mT.sqrt()[..., None]
                * (X[:, None, :, :] - xk[:, :, None, :]),  # (B, K, N + 1, d)
                shift_rows[..., None, :],
            ],
            -2,
        )
        covariance, info = LowRankCovariance.from_scatter(rows, priors["covariance"], reg, nu)
    else:
        covariance, info = DenseCovariance.from_data(
            X, resp, xk, shift_rows, priors["covariance"], reg, nu
        )
    if (info != 0).any():
        raise ValueError(COLLAPSED_MESSAGE)
    return nu, covariance


def m_step(
    X: torch.Tensor,
    resp: torch.Tensor,
    priors: dict,
    dirichlet_process: bool,
    low_rank: bool,
) -> dict:
    """Variational M-step (Bishop 10.51–10.63), in sklearn's order: the fitted-parameter dict."""
    nk, xk = statistics(X, resp)
    a, b = update_weights(nk, priors["weight_concentration"], dirichlet_process)
    beta, means = update_gaussian(nk, xk, priors["mean_precision"], priors["mean"])
    nu, covariance = update_wishart(X, resp, nk, xk, beta, priors, low_rank)
    return {
        "weight_concentration_a": a,
        "weight_concentration_b": b,
        "mean_precision_": beta,
        "means_": means,
        "degrees_of_freedom_": nu,
        "covariance": covariance,
    }


def expected_log_weights(params: dict, dirichlet_process: bool) -> torch.Tensor:
    """``E[log π_k]`` ``(B, K)``: Bishop 10.66, or the stick-breaking expectation
    ``E[log v_k] + Σ_{j<k} E[log(1 − v_j)]`` for the Dirichlet process."""
    a = params["weight_concentration_a"]
    if not dirichlet_process:
        return torch.digamma(a) - torch.digamma(a.sum(-1, keepdim=True))
    b = params["weight_concentration_b"]
    dsum = torch.digamma(a + b)
    cum = torch.cumsum(torch.digamma(b) - dsum, -1)
    return torch.digamma(a) - dsum + torch.cat([torch.zeros_like(cum[..., :1]), cum[..., :-1]], -1)


def expected_log_gaussian(X: torch.Tensor, params: dict) -> torch.Tensor:
    """``E[log N(x_n | μ_k, Λ_k⁻¹)]`` ``(B, N, K)`` with sklearn's constants (Bishop 10.64–10.65).

    ``½ E[log |Λ_k|] − d/(2β_k) − ν_k/2 (x − m_k)ᵀ W_k (x − m_k) − d/2 log 2π``, where
    ``E[log |Λ_k|] = Σ_i ψ((ν_k − i)/2) + d log 2 + log |W_k|`` (10.65) and ``ν_k W_k = Σ_k⁻¹``.
    """
    d = X.shape[-1]
    nu, beta, covariance = (
        params["degrees_of_freedom_"],
        params["mean_precision_"],
        params["covariance"],
    )
    maha = covariance.mahalanobis(X, params["means_"])  # (B, K, N)
    log_gauss = (
        -0.5 * (d * math.log(2 * math.pi) + maha)
        - (covariance.half_logdet() + 0.5 * d * torch.log(nu))[..., None]
    )
    i = torch.arange(d, dtype=nu.dtype, device=nu.device)
    log_lambda = d * math.log(2.0) + torch.digamma(0.5 * (nu[..., None] - i)).sum(-1)
    return (log_gauss + 0.5 * (log_lambda - d / beta)[..., None]).mT


def weighted_log_prob(X: torch.Tensor, params: dict, dirichlet_process: bool) -> torch.Tensor:
    """``log ρ_nk = E[log π_k] + E[log N(x_n | μ_k, Λ_k⁻¹)]`` ``(B, N, K)`` (Bishop 10.46)."""
    return (
        expected_log_gaussian(X, params)
        + expected_log_weights(params, dirichlet_process)[:, None, :]
    )


def e_step(X: torch.Tensor, params: dict, dirichlet_process: bool) -> torch.Tensor:
    """Log responsibilities ``log r_nk`` ``(B, N, K)`` (Bishop 10.49: ρ_nk normalised over k)."""
    wlp = weighted_log_prob(X, params, dirichlet_process)
    return wlp - torch.logsumexp(wlp, -1, keepdim=True)


def lower_bound(log_resp: torch.Tensor, params: dict, dirichlet_process: bool) -> torch.Tensor:
    """sklearn's variational lower bound ``(B,)`` (Bishop 10.70–10.77, up to constant terms).

    The entropy of ``q(Z)`` minus the log normalisers of the Wishart (B.79), Dirichlet / Beta and
    Gaussian factors, as ``BayesianGaussianMixture._compute_lower_bound``.
    """
    nu, beta = params["degrees_of_freedom_"], params["mean_precision_"]
    d = params["means_"].shape[-1]
    half_logdet_w = -params["covariance"].half_logdet() - 0.5 * d * torch.log(nu)  # ½ log|W_k|
    log_wishart = _log_wishart_norm(nu, half_logdet_w, d).sum(-1)
    a = params["weight_concentration_a"]
    if dirichlet_process:
        b = params["weight_concentration_b"]
        log_norm_weight = -(torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(a + b)).sum(-1)
    else:
        log_norm_weight = torch.lgamma(a.sum(-1)) - torch.lgamma(a).sum(-1)
    entropy = -(log_resp.exp() * log_resp).sum((-2, -1))
    return entropy - log_wishart - log_norm_weight - 0.5 * d * torch.log(beta).sum(-1)


def _log_wishart_norm(nu: torch.Tensor, half_logdet_w: torch.Tensor, d: int) -> torch.Tensor:
    """``log B(W, ν)`` (Bishop B.79) without its ``π^{d(d−1)/4}`` factor, from ``½ log|W|``."""
    i = torch.arange(d, dtype=nu.dtype, device=nu.device)
    return -(
        nu * half_logdet_w
        + nu * d * 0.5 * math.log(2.0)
        + torch.lgamma(0.5 * (nu[..., None] - i)).sum(-1)
    )


def evidence_lower_bound(
    bound: torch.Tensor,
    priors: dict,
    n_components: int,
    n_samples: int,
    n_features: int,
    dirichlet_process: bool,
) -> torch.Tensor:
    r"""The complete variational lower bound on ``log p(X)`` ``(B,)`` (Bishop 10.70), in nats, from
    sklearn's ``bound`` ``(B,)`` (:func:`lower_bound`).

    :func:`lower_bound` leaves out terms that depend on the number of components ``K`` and on the
    priors; this adds them back, so that fits with different ``K`` compare: per component the
    normalisers ``log B(W₀, ν₀) + d/2 log β₀`` of the Normal-Wishart prior (Bishop B.79), the
    normaliser of the weight prior (``log Γ(Kα₀) − K log Γ(α₀)`` for the Dirichlet distribution,
    ``K log α₀`` for the ``Beta(1, α₀)`` sticks of the Dirichlet process) and ``−N d/2 log 2π``.
    Right after an M-step with ``reg_covar = 0`` it equals
    ``E_q[log p(X, Z, π, μ, Λ)] − E_q[log q]`` exactly (for ``K = 1`` and the Dirichlet
    distribution: the closed-form log marginal likelihood of a Normal-Wishart model). Under
    data-scaled priors (``mean_prior`` and ``covariance_prior`` from the data), fitting ``c·X``
    shifts it by exactly ``−N d log |c|``. A singular ``W₀⁻¹`` is an improper prior: the bound is
    then meaningless (very negative, ``−inf`` where its Cholesky factorisation fails).

    ``priors["covariance"]`` is ``W₀⁻¹`` ``(B, d, d)`` or ``c`` ``(B,)`` for ``c·I``.
    """
    d, K = n_features, n_components
    nu0, beta0, cov0 = priors["degrees_of_freedom"], priors["mean_precision"], priors["covariance"]
    if cov0.dim() == 1:
        half_logdet_w0 = -0.5 * d * torch.log(cov0)
    else:
        chol, info = torch.linalg.cholesky_ex(cov0)
        half_logdet_w0 = torch.where(
            info == 0, -chol.diagonal(dim1=-2, dim2=-1).log().sum(-1), math.inf
        )
    alpha0 = priors["weight_concentration"]
    if dirichlet_process:
        log_weight_prior = K * math.log(alpha0)
    else:
        log_weight_prior = math.lgamma(K * alpha0) - K * math.lgamma(alpha0)
    per_component = _log_wishart_norm(
        torch.full_like(half_logdet_w0, nu0), half_logdet_w0, d
    ) + 0.5 * d * math.log(beta0)
    constant = K * per_component + log_weight_prior - 0.5 * n_samples * d * math.log(2 * math.pi)
    return bound.to(constant) + constant


def expected_weights(params: dict, dirichlet_process: bool) -> torch.Tensor:
    """``E[π_k]`` ``(B, K)``: ``α_k / Σ α`` (Bishop B.17), or the stick-breaking expectation
    (sklearn's ``weights_``)."""
    a = params["weight_concentration_a"]
    if not dirichlet_process:
        return a / a.sum(-1, keepdim=True)
    b = params["weight_concentration_b"]
    frac = b / (a + b)
    w = (
        a
        / (a + b)
        * torch.cat([torch.ones_like(a[..., :1]), torch.cumprod(frac[..., :-1], -1)], -1)
    )
    return w / w.sum(-1, keepdim=True)
