"""Batched linear-algebra helpers for the distributions (no explicit inverses anywhere)."""

from __future__ import annotations

import torch

from .._validation import safe_cholesky


def tril_solve(scale_tril: torch.Tensor, rhs: torch.Tensor) -> torch.Tensor:
    """``L^{-1} rhs`` for a batch of vectors.

    Parameters
    ----------
    scale_tril: (*B, d, d)
    rhs: (*Q, *B, d)
        Extra leading (query / sample) dimensions ``Q`` are moved into the columns of one triangular
        solve per factor, so ``L`` is never copied once per query.

    Returns
    -------
    torch.Tensor: (*Q, *B, d)
    """
    batch = scale_tril.shape[:-2]
    rhs_batch = rhs.shape[:-1]
    n_lead = len(rhs_batch) - len(batch)
    if n_lead < 0 or rhs_batch[n_lead:] != batch:
        shape = torch.broadcast_shapes(batch, rhs_batch)
        scale_tril = scale_tril.expand(*shape, *scale_tril.shape[-2:])
        rhs = rhs.expand(*shape, rhs.shape[-1])
        return torch.linalg.solve_triangular(scale_tril, rhs.unsqueeze(-1), upper=False).squeeze(-1)
    lead = rhs_batch[:n_lead]
    cols = rhs.reshape(-1, *rhs.shape[n_lead:]).movedim(0, -1)  # (*B, d, Q)
    out = torch.linalg.solve_triangular(scale_tril, cols, upper=False)
    return out.movedim(-1, 0).reshape(*lead, *rhs.shape[n_lead:])


def mahalanobis(scale_tril: torch.Tensor, diff: torch.Tensor) -> torch.Tensor:
    """Squared Mahalanobis distance ``diffᵀ (L Lᵀ)^{-1} diff`` -> (*Q, *B)."""
    return tril_solve(scale_tril, diff).pow(2).sum(-1)


def half_logdet(scale_tril: torch.Tensor) -> torch.Tensor:
    """``½ log|L Lᵀ|`` of a Cholesky factor -> (...)."""
    return scale_tril.diagonal(dim1=-2, dim2=-1).log().sum(-1)


def gram(factor: torch.Tensor) -> torch.Tensor:
    """``F Fᵀ`` (symmetrised exactly)."""
    out = factor @ factor.transpose(-1, -2)
    return 0.5 * (out + out.transpose(-1, -2))


def sub_matrix(matrix: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
    """``matrix[..., rows, :][..., :, cols]`` for index tensors."""
    return matrix.index_select(-2, rows).index_select(-1, cols)


def schur_blocks(scale: torch.Tensor, i: torch.Tensor, o: torch.Tensor, name: str = "input block of the scale"):
    """The query-independent pieces of conditioning a scale on the dimensions ``i`` (outputs ``o``).

    Parameters
    ----------
    scale: (..., d, d)
    i, o: index tensors of the input and output dimensions
    name:
        How an input block that is not positive definite is named in the error.

    Returns
    -------
    tril_i: (..., d_i, d_i)
        Cholesky factor ``L_i`` of ``S^{ii}``.
    white: (..., d_i, d_o)
        ``L_i⁻¹ S^{io}``.
    schur, schur_tril: (..., d_o, d_o)
        The Schur complement ``S^{oo} − S^{oi} S^{ii⁻¹} S^{io}`` and the Cholesky factor of its symmetrised form.
    """
    tril_i = safe_cholesky(sub_matrix(scale, i, i), name)
    white = torch.linalg.solve_triangular(tril_i, sub_matrix(scale, i, o), upper=False)
    schur = sub_matrix(scale, o, o) - white.mT @ white
    schur_tril = safe_cholesky(0.5 * (schur + schur.mT), "conditional scale (Schur complement)")
    return tril_i, white, schur, schur_tril
