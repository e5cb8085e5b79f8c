"""Conversion from scikit-learn, and the saved state of a fitted ``BayesianGMM``.

The state is ``(config, tensors)``: a JSON-able dict of hyper-parameters, priors and scalars, and
a flat dict of tensors whose names are those of the saved-model format (``BayesianProMP.save``
stores them as ``bgmm.<name>``): ``weight_concentration_a``/``_b``, ``mean_precision_``,
``means_``, ``degrees_of_freedom_``, ``mean_prior_``, ``covariance_prior_`` (matrix priors) or
``covariance_prior_scale`` ``(B,)`` (priors ``c·I``),
the covariance as ``covariances_`` + ``covariance_cholesky_`` (dense) or ``shift`` + ``factor`` +
``capacitance_cholesky`` (prior + low rank), and ``lower_bound``, ``n_iter``, ``converged``;
the config holds the number of samples ``n_samples``. Files written before the estimator was split into modules have these
names, with a ``c·I`` prior as the number ``config["priors"]["covariance"]`` (``None`` for the
others, and ``covariance_prior=None`` then meant ``"empirical"``) and no ``n_samples``
(``evidence_lower_bound_`` is then NaN).
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np
import torch

from .._validation import DEFAULT_DTYPE
from .covariance import DenseCovariance, LowRankCovariance

__all__ = ["from_sklearn", "from_state", "get_state"]

_SCALARS = ("lower_bound", "n_iter", "converged", "covariance_prior_scale")
_DENSE_KEYS = ("covariances_", "covariance_cholesky_")
_LOW_RANK_KEYS = ("shift", "factor", "capacitance_cholesky")


def from_sklearn(cls: type, model: Any):
    """A ``cls`` (a ``BayesianGMM``) holding the fit of a sklearn ``BayesianGaussianMixture``.

    The covariance factor is recovered from ``precisions_cholesky_`` ``U`` by a triangular solve
    (``L = U⁻ᵀ``), the factor sklearn used internally.
    """
    from sklearn.exceptions import NotFittedError
    from sklearn.mixture import BayesianGaussianMixture

    if not isinstance(model, BayesianGaussianMixture):
        raise TypeError(
            f"model must be a sklearn BayesianGaussianMixture; got {type(model).__name__}"
        )
    if not hasattr(model, "converged_"):
        raise NotFittedError("model must be fitted before conversion")
    if model.covariance_type != "full":
        raise ValueError(f'model.covariance_type must be "full"; got {model.covariance_type!r}')
    names = cls().get_params().keys()
    new = cls(**{k: v for k, v in model.get_params().items() if k in names})

    def t(a: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a, dtype=np.float64))[None]

    u = t(model.precisions_cholesky_)
    eye = torch.eye(u.shape[-1], dtype=u.dtype).expand_as(u)
    dp = model.weight_concentration_prior_type == "dirichlet_process"
    wc = model.weight_concentration_
    d = u.shape[-1]
    cov_prior = model.covariance_prior_
    params = {
        "weight_concentration_a": t(wc[0] if dp else wc),
        "weight_concentration_b": t(wc[1]) if dp else None,
        "mean_precision_": t(model.mean_precision_),
        "means_": t(model.means_),
        "degrees_of_freedom_": t(model.degrees_of_freedom_),
        "covariance": DenseCovariance(
            t(model.covariances_), torch.linalg.solve_triangular(u.mT, eye, upper=False)
        ),
        "mean_prior_": t(model.mean_prior_),
        "covariance_prior_": t(
            cov_prior if np.ndim(cov_prior) == 2 else float(cov_prior) * np.eye(d)
        ),
    }
    priors = {
        "weight_concentration": float(model.weight_concentration_prior_),
        "mean_precision": float(model.mean_precision_prior_),
        "degrees_of_freedom": float(model.degrees_of_freedom_prior_),
        "covariance": params["covariance_prior_"],
    }
    new._set_fitted(
        params,
        priors,
        False,
        torch.tensor([float(model.lower_bound_)], dtype=DEFAULT_DTYPE),
        torch.tensor([int(model.n_iter_)]),
        torch.tensor([bool(model.converged_)]),
        [list(map(float, getattr(model, "lower_bounds_", [])))],
        None,  # sklearn keeps no number of samples
    )
    return new


def get_state(model) -> tuple[dict, dict[str, torch.Tensor]]:
    """``(config, tensors)`` of a fitted ``BayesianGMM``: exact round trip by :func:`from_state`."""
    params = model.get_params()
    for key in ("mean_prior", "covariance_prior"):  # array-valued priors live in the tensors
        if params[key] is not None and not isinstance(params[key], (numbers.Real, str)):
            params[key] = "tensor"
    if not isinstance(params["random_state"], (numbers.Integral, type(None))):
        params["random_state"] = None
    tensors = {k: v.contiguous() for k, v in model._params.items() if isinstance(v, torch.Tensor)}
    tensors.update({k: v.contiguous() for k, v in model._params["covariance"].state().items()})
    if model._covariance_prior_scale is not None:
        tensors["covariance_prior_scale"] = model._covariance_prior_scale.contiguous()
    tensors["lower_bound"] = model._lower_bound
    tensors["n_iter"] = torch.as_tensor(model.n_iter_).reshape(-1)
    tensors["converged"] = torch.as_tensor(model.converged_).reshape(-1)
    config = {
        "params": params,
        "batched": model._batched,
        "priors": {
            "weight_concentration": model.weight_concentration_prior_,
            "mean_precision": model.mean_precision_prior_,
            "degrees_of_freedom": model.degrees_of_freedom_prior_,
        },
        "lower_bounds": model.lower_bounds_ if model._batched else [model.lower_bounds_],
        "n_samples": model._n_samples,
    }
    return config, tensors


def from_state(cls: type, config: dict, tensors: dict[str, torch.Tensor]):
    """The ``cls`` (a ``BayesianGMM``) saved by :func:`get_state`."""
    params = dict(config["params"])
    if "covariance" in config["priors"] and params["covariance_prior"] is None:
        params["covariance_prior"] = "empirical"  # earlier files: None meant sklearn's default
    if params["mean_prior"] == "tensor":
        params["mean_prior"] = tensors["mean_prior_"]
    if params["covariance_prior"] == "tensor":
        params["covariance_prior"] = tensors["covariance_prior_"]
    new = cls(**params)
    fitted = {
        k: v for k, v in tensors.items() if k not in (*_SCALARS, *_DENSE_KEYS, *_LOW_RANK_KEYS)
    }
    fitted.setdefault("weight_concentration_b", None)
    if "factor" in tensors:
        fitted["covariance"] = LowRankCovariance(
            *(tensors[k] for k in _LOW_RANK_KEYS), fitted["degrees_of_freedom_"]
        )
    else:
        fitted["covariance"] = DenseCovariance(*(tensors[k] for k in _DENSE_KEYS))
    lb = tensors["lower_bound"]
    priors = dict(config["priors"])
    scale = tensors.get("covariance_prior_scale")
    if scale is None and isinstance(priors.get("covariance"), numbers.Real):  # earlier files
        scale = torch.full(lb.shape, float(priors["covariance"]), dtype=DEFAULT_DTYPE)
    priors["covariance"] = scale
    new._set_fitted(
        fitted,
        priors,
        config["batched"],
        lb,
        tensors["n_iter"],
        tensors["converged"].to(torch.bool),
        [list(h) for h in config["lower_bounds"]],
        config.get("n_samples"),
    )
    return new
