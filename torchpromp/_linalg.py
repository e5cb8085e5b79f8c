"""Batched linear-algebra helpers of the distributions and the entropy bounds (no explicit inverses anywhere)."""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from ._shapes import broadcast_shapes
from ._validation import safe_cholesky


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
        shape = broadcast_shapes(batch, rhs_batch)
        scale_tril = scale_tril.expand(*shape, *scale_tril.shape[-2:])
        rhs = rhs.expand(*shape, rhs.shape[-1])
        return torch.linalg.solve_triangular(scale_tril, rhs.unsqueeze(-1), upper=False).squeeze(-1)
    if n_lead == 0:  # one vector per factor
        return torch.linalg.solve_triangular(scale_tril, rhs.unsqueeze(-1), upper=False).squeeze(-1)
    lead = rhs_batch[:n_lead]
    cols = rhs.reshape(-1, *rhs.shape[n_lead:]).movedim(0, -1)  # (*B, d, Q)
    out = torch.linalg.solve_triangular(scale_tril, cols, upper=False)
    return out.movedim(-1, 0).reshape(*lead, *rhs.shape[n_lead:])


def add_rowvec_matmul(base: torch.Tensor, rows: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor:
    """``base + rows @ matrix`` for a batch of row vectors, in one pass.

    Parameters
    ----------
    base: (*B, m)
    rows: (*Q, *B, n)
    matrix: (*B, n, m)
        Extra leading (query) dimensions ``Q`` of ``rows`` become the rows of one matrix product
        per ``B`` element (a strided view of the result is returned), instead of one
        vector-matrix product per query.

    Returns
    -------
    torch.Tensor: (*Q, *B, m)
    """
    batch = matrix.shape[:-2]
    rows_batch = rows.shape[:-1]
    n_lead = len(rows_batch) - len(batch)
    if n_lead < 0 or rows_batch[n_lead:] != batch or base.shape[:-1] != batch:
        return base + (rows.unsqueeze(-2) @ matrix).squeeze(-2)
    lead, (n, m) = rows_batch[:n_lead], matrix.shape[-2:]
    stacked = (
        rows.reshape(-1, *rows.shape[n_lead:])
        .movedim(0, -2)
        .reshape(-1, rows.shape[:n_lead].numel(), n)
    )
    out = torch.baddbmm(base.reshape(-1, 1, m), stacked, matrix.reshape(-1, n, m))  # (B, Q, m)
    return out.reshape(*batch, -1, m).movedim(-2, 0).reshape(*lead, *batch, m)


def mahalanobis(scale_tril: torch.Tensor, diff: torch.Tensor) -> torch.Tensor:
    """Squared Mahalanobis distance ``diffᵀ (L Lᵀ)^{-1} diff`` -> (*Q, *B)."""
    return tril_solve(scale_tril, diff).pow(2).sum(-1)


#: Inputs whose largest entry exceeds ``2**SAFE_EXPONENT`` are scaled by an exact power of two
#: before squares are formed, so Mahalanobis terms of any finite input never overflow into NaN.
SAFE_EXPONENT = 64


class Whitened(NamedTuple):
    """``L⁻¹(x − loc)`` with its squared norm, overflow-safe (see :func:`whiten`)."""

    white: torch.Tensor  #: ``2^-k L⁻¹(x − loc)`` (*Q, *B, d)
    exponent: torch.Tensor | None  #: ``k`` (*Q, *B), None where no input needed scaling
    maha: torch.Tensor  #: ``δ = ‖L⁻¹(x − loc)‖²`` (*Q, *B); ``inf`` where δ overflows
    log_maha: torch.Tensor  #: ``log δ`` (*Q, *B), finite wherever δ > 0 and L⁻¹x is finite


def scale_exponent(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Binary exponent ``k >= 0`` that brings the entries of ``x`` along ``dim`` to ``≤ 2^64``."""
    exponent = torch.frexp(x.detach().abs().amax(dim)).exponent
    return (exponent - SAFE_EXPONENT).clamp_min(0)


def whiten(scale_tril: torch.Tensor, x: torch.Tensor, loc: torch.Tensor) -> Whitened:
    """Whitened residuals and squared Mahalanobis distances of ``x`` (*Q, *B, d) to ``loc`` (*B, d).

    While ``δ`` is finite this is ``tril_solve(L, x − loc)``; otherwise ``x`` and ``loc`` are scaled
    by ``2^-k`` (exact) before the solve, so that ``log δ`` and ``2^k`` times the whitened vector
    stay representable for any finite input.
    """
    white = tril_solve(scale_tril, x - loc)
    maha = white.pow(2).sum(-1)
    # a finite sum proves every δ finite (one reduction); a non-finite one is looked at entry-wise
    if math.isfinite(float(maha.detach().sum())) or bool(torch.isfinite(maha).all()):
        return Whitened(white, None, maha, maha.clamp_min(torch.finfo(maha.dtype).tiny).log())
    finite = torch.isfinite(maha)
    # rescale where δ overflowed from finite inputs; a NaN / infinite input keeps its result
    finite = finite | ~(torch.isfinite(x).all(-1) & torch.isfinite(loc).all(-1))
    k = torch.maximum(scale_exponent(x), scale_exponent(loc)).expand(maha.shape)
    k = torch.where(finite, 0, k)
    t = torch.ldexp(torch.ones_like(maha), -k).unsqueeze(-1)
    white = torch.where(finite.unsqueeze(-1), white, tril_solve(scale_tril, x * t - loc * t))
    tiny = torch.finfo(maha.dtype).tiny
    log_maha = white.pow(2).sum(-1).clamp_min(tiny).log() + (2.0 * math.log(2.0)) * k.to(maha.dtype)
    return Whitened(white, k, torch.where(finite, maha, exp_or_inf(log_maha)), log_maha)


def exp_or_inf(log_x: torch.Tensor) -> torch.Tensor:
    """``exp(log_x)``, a constant ``inf`` where it overflows (so its gradient stays finite)."""
    safe = ~(log_x >= math.log(torch.finfo(log_x.dtype).max))  # NaN stays NaN
    value = torch.where(safe, log_x, 0.0).exp()
    return torch.where(safe, value, torch.full_like(value, math.inf))


def log1p_ratio(maha: torch.Tensor, log_maha: torch.Tensor, df: torch.Tensor) -> torch.Tensor:
    """``log(1 + δ/ν)``, also where ``δ`` or ``δ/ν`` overflows (then from ``log δ − log ν``)."""
    ratio = maha / df
    finite = torch.isfinite(ratio)
    if bool(finite.all()):
        return torch.log1p(ratio)
    big = torch.where(finite, 0.0, log_maha - torch.log(df))  # safe values in the unused branch
    return torch.where(
        finite,
        torch.log1p(torch.where(finite, ratio, 0.0)),
        torch.logaddexp(torch.zeros_like(big), big),
    )


def half_logdet(scale_tril: torch.Tensor) -> torch.Tensor:
    """``½ log|L Lᵀ|`` of a Cholesky factor -> (...)."""
    return scale_tril.diagonal(dim1=-2, dim2=-1).log().sum(-1)


def gram(factor: torch.Tensor) -> torch.Tensor:
    """``F Fᵀ`` (symmetrised exactly)."""
    out = factor @ factor.transpose(-1, -2)
    return 0.5 * (out + out.transpose(-1, -2))


#: Column blocks of the triangular products below: ~0.4 of a dense product's flops at d = 300.
TRIANGULAR_BLOCKS = 4


def _column_blocks(n: int) -> list[tuple[int, int]]:
    edges = [round(n * b / TRIANGULAR_BLOCKS) for b in range(TRIANGULAR_BLOCKS + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def tril_gram(tril: torch.Tensor) -> torch.Tensor:
    """``L Lᵀ`` of lower-triangular ``L (..., n, n)`` (symmetrised exactly), skipping its zeros.

    Column block ``[c0, c1)`` of ``L`` is zero above row ``c0``, so it adds ``B Bᵀ`` with
    ``B = L[c0:, c0:c1]`` to the trailing block ``[c0:, c0:]`` only: about 0.4 of the flops of
    :func:`gram` for a few blocks. Only the lower triangle of ``L`` is read.
    """
    n = tril.shape[-1]
    if n < 64:  # small: one product is cheaper than the block calls
        return gram(tril.tril())
    out = torch.zeros(tril.shape, dtype=tril.dtype, device=tril.device)
    for c0, c1 in _column_blocks(n):
        block = tril[..., c0:, c0:c1].tril()  # rows c0.. of columns c0..c1, lower part
        out[..., c0:, c0:] += block @ block.mT
    return 0.5 * (out + out.mT)


def tril_solve_sq_norm(tril: torch.Tensor, rhs_tril: torch.Tensor) -> torch.Tensor:
    """``‖L⁻¹ M‖_F²`` for lower-triangular ``L, M (..., n, n)`` -> ``(...)``, skipping zeros.

    ``L⁻¹ M`` is lower triangular: its column block ``[c0, c1)`` solves
    ``L[c0:, c0:] X = M[c0:, c0:c1]`` (the rows above ``c0`` are 0), ~0.4 of a full solve's flops.
    """
    n = tril.shape[-1]
    total = torch.zeros(tril.shape[:-2], dtype=tril.dtype, device=tril.device)
    for c0, c1 in _column_blocks(n):
        x = torch.linalg.solve_triangular(
            tril[..., c0:, c0:], rhs_tril[..., c0:, c0:c1].tril(), upper=False
        )
        total = total + x.square().sum((-2, -1))
    return total


def _as_span(index: torch.Tensor) -> slice | None:
    """``index`` as a slice where it is an ascending run of consecutive integers, else None."""
    n = index.numel()
    if n == 0:
        return None
    first, last = int(index[0]), int(index[-1])
    if last - first + 1 != n or (n > 1 and not bool((index[1:] > index[:-1]).all())):
        return None
    return slice(first, last + 1)


def sub_matrix(matrix: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
    """``matrix[..., rows, :][..., :, cols]`` for index tensors: a view where both are runs of
    consecutive indices (the usual blocks; no copy), else a copy. Callers must not write to it."""
    r, c = _as_span(rows), _as_span(cols)
    if r is not None and c is not None:
        return matrix[..., r, c]
    return matrix.index_select(-2, rows).index_select(-1, cols)


def schur_blocks(
    scale: torch.Tensor,
    i: torch.Tensor,
    o: torch.Tensor,
    name: str = "input block of the scale",
    factor: bool = True,
):
    """The query-independent pieces of conditioning a scale on the dimensions ``i`` (outputs ``o``).

    Parameters
    ----------
    scale: (..., d, d)
    i, o: index tensors of the input and output dimensions
    name:
        How an input block that is not positive definite is named in the error.
    factor:
        Also factor the Schur complement (``schur_tril`` is None otherwise).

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
    if not factor:
        return tril_i, white, schur, None
    schur_tril = safe_cholesky(0.5 * (schur + schur.mT), "conditional scale (Schur complement)")
    return tril_i, white, schur, schur_tril
