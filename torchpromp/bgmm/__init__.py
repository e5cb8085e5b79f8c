"""Variational Bayesian Gaussian mixture in torch (Bishop §10.2), a scikit-learn estimator.

:class:`BayesianGMM` mirrors :class:`sklearn.mixture.BayesianGaussianMixture` with
``covariance_type="full"``: the same hyper-parameters and defaults (but ``covariance_prior`` and
``reg_covar``, which by default follow the data's scale, so that a fit does not depend on the
data's units: docs/concepts.md#priors-and-units), the same update order
(initial M-step from responsibilities, then E-step / M-step / lower bound per iteration, stop when
the bound changes by less than ``tol``), the same lower bound, the same initialisations (sklearn's
``KMeans`` / ``kmeans_plusplus`` / ``RandomState`` draws) and the same fitted attribute names —
so the two agree to rounding from the same initial responsibilities. It is a scikit-learn
estimator (``BaseEstimator``, ``DensityMixin``): ``clone``, ``Pipeline`` and ``GridSearchCV`` work.

What it adds:

- **batched fitting**: ``fit(X)`` with ``X`` of shape ``(B, N, d)`` fits ``B`` independent data
  sets in one call (every fitted tensor gets a leading ``B``), equal to fitting them one by one;
- :meth:`BayesianGMM.predictive`: the posterior predictive, a mixture of multivariate Student-t
  (Bishop 10.81, paper eq 6–7 with the corrected scale of ``docs/concepts.md``);
- ``evidence_lower_bound_``, the complete variational bound on ``log p(X)`` (comparable across
  ``n_components``);
- :meth:`BayesianGMM.from_sklearn` to convert a fitted sklearn model;
- ``warm_start`` continuing from the previous fit, as sklearn does (Alg 3 refits);
- ``fit(X, init_resp=...)`` to start from given responsibilities;
- :meth:`BayesianGMM.to` to move a fitted model to another device or dtype.

Modules: :mod:`~torchpromp.bgmm.vb` (the VB updates, Bishop 10.46–10.77),
:mod:`~torchpromp.bgmm.covariance` (dense and prior + low-rank ``W_k⁻¹``),
:mod:`~torchpromp.bgmm.initialisation` (sklearn's initial responsibilities),
:mod:`~torchpromp.bgmm.estimator` (the estimator) and :mod:`~torchpromp.bgmm.state`
(sklearn conversion, saved state). Importing this package imports scikit-learn;
``import torchpromp`` does not (``torchpromp.BayesianGMM`` is loaded on first use).

Notation (sklearn ↔ Bishop): ``mean_precision_`` = β_k, ``means_`` = m_k, ``degrees_of_freedom_``
= ν_k, ``covariances_`` = (ν_k W_k)⁻¹, ``precisions_`` = ν_k W_k, ``weight_concentration_`` = α_k
(Dirichlet) or the stick-breaking Beta parameters (γ_k1, γ_k2) (Dirichlet process).

Examples
--------
>>> import torch, torchpromp as tp
>>> X = torch.randn(40, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
>>> bgmm = tp.BayesianGMM(n_components=2, random_state=0).fit(X)
>>> bgmm.predictive().log_prob(X[:2]).shape
torch.Size([2])
"""

from .estimator import BayesianGMM

__all__ = ["BayesianGMM"]
