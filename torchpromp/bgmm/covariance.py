"""The per-component covariance ``Σ_k = W_k⁻¹ / ν_k`` of the variational Wishart (Bishop 10.62).

Two representations with one interface (``half_logdet``, ``mahalanobis``, ``matrix``,
``cholesky``, ``scaled_cholesky``), each holding a leading batch axis ``B`` of data sets and a
component axis ``K``:

- :class:`DenseCovariance`: ``Σ_k`` ``(B, K, d, d)`` and its Cholesky factor;
- :class:`LowRankCovariance`: ``ν_k Σ_k = s_k I + V_kᵀ V_k`` with ``V_k`` ``(B, K, R, d)``, ``R``
  rows  (the data points plus one), used when the covariance prior is ``c·I`` (``c`` per data set)
  and ``R <= d/2``: the
  paper's 30 demonstrations in 300 dimensions then cost ``O(R² d)`` per component instead of
  ``O(d³)``, by the Woodbury identity and the matrix determinant lemma on the capacitance
  ``C_k = s_k I_R + V_k V_kᵀ``. The dense matrices are formed only when asked for.

Both support ``cov[idx]`` (the data sets ``idx``), ``cov[idx] = other``, ``clone`` and ``to``, so
the
VB-EM loop treats them like the other fitted tensors.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import torch

from .._validation import safe_cholesky

__all__ = [
    "DenseCovariance",
    "LowRankCovariance",
    "centred_blocks",
    "component_blocks",
    "half_logdet",
    "per_data_set",
]

#: Elements of a ``(B, k, N, d)`` temporary (doubles: 512 KiB) that the dense E- and M-steps let
#: stay in a core's cache: they take as many components at a time as fit.
CACHE_ELEMENTS = 2**16


def component_blocks(n_components: int, per_component: int) -> list[slice]:
    """Slices of the component axis, each holding at most ``CACHE_ELEMENTS // per_component``
    components (at least one)."""
    size = max(1, CACHE_ELEMENTS // max(1, per_component))
    return [slice(k, min(k + size, n_components)) for k in range(0, n_components, size)]


def centred_blocks(X: torch.Tensor, means: torch.Tensor) -> Iterator[tuple[slice, torch.Tensor]]:
    """``(blk, X − means[:, blk])`` over :func:`component_blocks`: the differences ``(B, k, N, d)`` of
    ``X`` ``(B, N, d)`` to a few of the ``means`` ``(B, K, d)`` at a time, so that they stay in cache."""
    B, N, d = X.shape
    for blk in component_blocks(means.shape[1], B * N * d):
        yield blk, X[:, None] - means[:, blk, None]


def half_logdet(cholesky: torch.Tensor) -> torch.Tensor:
    """``½ log det(L Lᵀ)`` ``(...)`` of a Cholesky factor ``L`` ``(..., d, d)``."""
    return cholesky.diagonal(dim1=-2, dim2=-1).log().sum(-1)


def per_data_set(fn: Callable[[int], torch.Tensor], n: int) -> torch.Tensor:
    """``stack([fn(b) for b in range(n)])`` into one preallocated tensor.

    Data set by data set, the ``(K, d, d)`` temporaries stay in cache, where one ``(B, K, d, d)``
    pass is memory-bound.
    """
    first = fn(0)
    out = first.new_empty((n, *first.shape))
    out[0] = first
    for b in range(1, n):
        out[b] = fn(b)
    return out


class DenseCovariance:
    """``Σ_k`` ``(B, K, d, d)`` stored dense, with its lower Cholesky factor ``L_k``.

    Parameters
    ----------
    matrix: (B, K, d, d)
        ``Σ_k`` (sklearn's ``covariances_``).
    cholesky: (B, K, d, d)
        ``L_k`` with ``Σ_k = L_k L_kᵀ``.
    """

    kind = "dense"

    def __init__(self, matrix: torch.Tensor, cholesky: torch.Tensor) -> None:
        self._matrix = matrix
        self._cholesky = cholesky

    @classmethod
    def from_data(
        cls,
        X: torch.Tensor,
        resp: torch.Tensor,
        means: torch.Tensor,
        shift_rows: torch.Tensor,
        prior: torch.Tensor,
        shift: torch.Tensor,
        nu: torch.Tensor,
    ) -> tuple[DenseCovariance, torch.Tensor]:
        """``Σ_k = (W₀⁻¹ + shift_k I + N_k S_k + v_k v_kᵀ) / ν_k`` (Bishop 10.62) and the Cholesky ``info``.

        ``N_k S_k = Σ_n r_nk (x_n − x̄_k)(x_n − x̄_k)ᵀ`` (10.53) is formed as sklearn does,
        ``(r_k ∘ D_k)ᵀ D_k`` with the centred data ``D_k``, a few components at a time
        (:func:`centred_blocks`).

        Parameters
        ----------
        X: (B, N, d)
        resp: (B, N, K)
            Responsibilities ``r_nk``.
        means: (B, K, d)
            ``x̄_k``.
        shift_rows: (B, K, d)
            ``v_k`` of the mean-shift term of 10.62.
        prior: (B, d, d) or (B,)
            ``W₀⁻¹`` per data set: a matrix, or ``c`` for ``c·I``.
        shift: (B, K)
            Extra diagonal (sklearn's ``N_k · reg_covar``).
        nu: (B, K)
            ``ν_k`` (10.63).
        """
        B, _, d = X.shape
        cov = X.new_empty((B, means.shape[1], d, d))
        for blk, diff in centred_blocks(X, means):
            cov[:, blk] = (resp.mT[:, blk, :, None] * diff).mT @ diff
        cov += shift_rows[..., :, None] * shift_rows[..., None, :]
        if prior.dim() == 3:
            cov += prior[:, None]
            cov.diagonal(dim1=-2, dim2=-1).add_(shift[..., None])
        else:
            cov.diagonal(dim1=-2, dim2=-1).add_((prior[:, None] + shift)[..., None])
        cov /= nu[..., None, None]
        chol, info = torch.linalg.cholesky_ex(cov)
        return cls(cov, chol), info

    def half_logdet(self) -> torch.Tensor:
        """``½ log det Σ_k`` ``(B, K)``."""
        return half_logdet(self._cholesky)

    def mahalanobis(self, X: torch.Tensor, means: torch.Tensor) -> torch.Tensor:
        """``uᵀ Σ_k⁻¹ u`` ``(B, K, N)`` for ``u = x_n − m_k``, ``X`` ``(B, N, d)``, ``means`` ``(B, K, d)``.

        A few components at a time (:func:`centred_blocks`).
        """
        B, N, _ = X.shape
        out = X.new_empty((B, means.shape[1], N))
        for blk, diff in centred_blocks(X, means):
            z = torch.linalg.solve_triangular(
                self._cholesky[:, blk], diff.mT, upper=False
            )  # (B, k, d, N)
            out[:, blk] = z.square().sum(-2)
        return out

    def matrix(self) -> torch.Tensor:
        """``Σ_k`` ``(B, K, d, d)``."""
        return self._matrix

    def cholesky(self) -> torch.Tensor:
        """``L_k`` ``(B, K, d, d)``, ``Σ_k = L_k L_kᵀ``."""
        return self._cholesky

    def scaled_cholesky(self, ratio: torch.Tensor, name: str = "scaled covariance") -> torch.Tensor:
        """Cholesky factor ``(B, K, d, d)`` of ``ratio_k · Σ_k`` for ``ratio`` ``(B, K)`` > 0."""
        return ratio.sqrt()[..., None, None] * self._cholesky

    # ------------------------------------------------------------------ batch bookkeeping
    def __getitem__(self, idx) -> DenseCovariance:
        return DenseCovariance(self._matrix[idx], self._cholesky[idx])

    def __setitem__(self, idx, other: DenseCovariance) -> None:
        self._matrix[idx] = other._matrix
        self._cholesky[idx] = other._cholesky

    def clone(self) -> DenseCovariance:
        return DenseCovariance(self._matrix.clone(), self._cholesky.clone())

    def to(
        self, device: torch.device | None = None, dtype: torch.dtype | None = None
    ) -> DenseCovariance:
        return DenseCovariance(
            self._matrix.to(device=device, dtype=dtype),
            self._cholesky.to(device=device, dtype=dtype),
        )

    def state(self) -> dict[str, torch.Tensor]:
        """The stored tensors under the names of the saved-model format."""
        return {"covariances_": self._matrix, "covariance_cholesky_": self._cholesky}


class LowRankCovariance:
    """``Σ_k = (s_k I + V_kᵀ V_k) / ν_k``, with the Cholesky factor of ``C_k = s_k I_R + V_k V_kᵀ``.

    Parameters
    ----------
    shift: (B, K)
        ``s_k`` > 0 (prior ``c`` plus ``N_k · reg_covar``).
    factor: (B, K, R, d)
        ``V_k``.
    capacitance_cholesky: (B, K, R, R)
        Lower Cholesky factor of ``s_k I_R + V_k V_kᵀ``.
    nu: (B, K)
        ``ν_k``.
    """

    kind = "low_rank"

    def __init__(
        self,
        shift: torch.Tensor,
        factor: torch.Tensor,
        capacitance_cholesky: torch.Tensor,
        nu: torch.Tensor,
    ) -> None:
        self.shift, self.factor, self.capacitance_cholesky, self.nu = (
            shift,
            factor,
            capacitance_cholesky,
            nu,
        )
        self._dense: dict[str, torch.Tensor] = {}

    @classmethod
    def from_scatter(
        cls, rows: torch.Tensor, prior: torch.Tensor, shift: torch.Tensor, nu: torch.Tensor
    ) -> tuple[LowRankCovariance, torch.Tensor]:
        """As :meth:`DenseCovariance.from_data` for a ``c·I`` prior (``prior`` ``(B,)`` holds ``c``),
        from the rows ``(B, K, R, d)`` of ``V_k``: no ``(d, d)`` matrix."""
        s = prior[:, None] + shift
        cap = rows @ rows.mT
        cap.diagonal(dim1=-2, dim2=-1).add_(s[..., None])
        chol, info = torch.linalg.cholesky_ex(cap)
        return cls(s, rows, chol, nu), info

    def half_logdet(self) -> torch.Tensor:
        """``½ log det Σ_k`` ``(B, K)`` by the matrix determinant lemma.

        ``det(s I_d + VᵀV) = s^(d−R) det(s I_R + V Vᵀ)``, and ``Σ_k`` divides by ``ν_k^d``.
        """
        d, r = self.factor.shape[-1], self.factor.shape[-2]
        return 0.5 * ((d - r) * torch.log(self.shift) - d * torch.log(self.nu)) + half_logdet(
            self.capacitance_cholesky
        )

    def mahalanobis(self, X: torch.Tensor, means: torch.Tensor) -> torch.Tensor:
        """``uᵀ Σ_k⁻¹ u`` ``(B, K, N)`` by the Woodbury identity, for ``u = x_n − m_k``, ``X`` ``(B, N, d)``,
        ``means`` ``(B, K, d)``.

        ``(s I + VᵀV)⁻¹ = (I − Vᵀ C⁻¹ V) / s`` with ``C = s I_R + V Vᵀ``.
        """
        diff = X[:, None, :, :] - means[:, :, None, :]
        z = torch.linalg.solve_triangular(
            self.capacitance_cholesky, self.factor @ diff.mT, upper=False
        )  # (B, K, R, N)
        return (
            self.nu[..., None]
            * (diff.square().sum(-1) - z.square().sum(-2))
            / self.shift[..., None]
        )

    def _matrix_of(self, b: int) -> torch.Tensor:
        """``Σ_k`` ``(K, d, d)`` of data set ``b``, a fresh tensor."""
        factor = self.factor[b]
        cov = factor.mT @ factor
        cov.diagonal(dim1=-2, dim2=-1).add_(self.shift[b][..., None])
        cov /= self.nu[b][..., None, None]
        return cov

    def matrix(self) -> torch.Tensor:
        """``Σ_k`` ``(B, K, d, d)``, formed once and cached."""
        if "matrix" not in self._dense:
            self._dense["matrix"] = per_data_set(self._matrix_of, self.factor.shape[0])
        return self._dense["matrix"]

    def cholesky(self) -> torch.Tensor:
        """``L_k`` ``(B, K, d, d)``, formed once and cached.

        Data set by data set; the dense ``Σ_k`` is used only if it was already formed.
        """
        if "cholesky" not in self._dense:
            if "matrix" in self._dense:
                chol = safe_cholesky(self._dense["matrix"], "covariances_")
            else:
                chol = per_data_set(
                    lambda b: safe_cholesky(self._matrix_of(b), "covariances_"),
                    self.factor.shape[0],
                )
            self._dense["cholesky"] = chol
        return self._dense["cholesky"]

    def scaled_cholesky(self, ratio: torch.Tensor, name: str = "scaled covariance") -> torch.Tensor:
        """Cholesky factor ``(B, K, d, d)`` of ``ratio_k · Σ_k`` for ``ratio`` ``(B, K)`` > 0."""
        if "cholesky" in self._dense:
            return ratio.sqrt()[..., None, None] * self._dense["cholesky"]
        return per_data_set(
            lambda b: safe_cholesky(self._matrix_of(b).mul_(ratio[b][:, None, None]), name),
            self.factor.shape[0],
        )

    # ------------------------------------------------------------------ batch bookkeeping
    def __getitem__(self, idx) -> LowRankCovariance:
        return LowRankCovariance(
            self.shift[idx], self.factor[idx], self.capacitance_cholesky[idx], self.nu[idx]
        )

    def __setitem__(self, idx, other: LowRankCovariance) -> None:
        self.shift[idx] = other.shift
        self.factor[idx] = other.factor
        self.capacitance_cholesky[idx] = other.capacitance_cholesky
        self.nu[idx] = other.nu
        self._dense.clear()

    def clone(self) -> LowRankCovariance:
        return LowRankCovariance(
            self.shift.clone(),
            self.factor.clone(),
            self.capacitance_cholesky.clone(),
            self.nu.clone(),
        )

    def to(
        self, device: torch.device | None = None, dtype: torch.dtype | None = None
    ) -> LowRankCovariance:
        new = LowRankCovariance(
            *(
                t.to(device=device, dtype=dtype)
                for t in (self.shift, self.factor, self.capacitance_cholesky, self.nu)
            )
        )
        new._dense = {k: v.to(device=device, dtype=dtype) for k, v in self._dense.items()}
        return new

    def state(self) -> dict[str, torch.Tensor]:
        """The stored tensors under the names of the saved-model format (``ν_k`` is saved apart)."""
        return {
            "shift": self.shift,
            "factor": self.factor,
            "capacitance_cholesky": self.capacitance_cholesky,
        }
