r"""Per-query pairwise Chernoff terms of the fast epistemic bound, in the pairs' eigenbases.

For a pair ``i < j`` whitened by ``chol(C_i)`` and rotated by the eigenvectors of
``L_i⁻¹ C_j L_i⁻ᵀ = U Λ Uᵀ``, the two moment-matched epistemic components are
``N(0, a_i I)`` and ``N(y(x), a_j Λ)`` with ``y(x) = e + F x``. With ``r = a_j / a_i`` and
``u_m = (1−β) + β r λ_m`` (β = α for C_α(p_i, p_j), β = 1−α for C_α(p_j, p_i)):

``C = α(1−α)/2 · Σ_m y_m² / (a_i u_m) + ½ [Σ_m log u_m − β (d_o log r + Σ_m log λ_m)]``.

Only the two sums over m cost O(d_o) per query and pair. Two evaluations of them:

- few inputs (d_i ≤ 4): ``y_m² = Q_m · φ(x)`` with quadratic features ``φ(x) = (1, x, x_a x_b)``,
  so ``Σ_m y_m² / u_m = φ(x) · (Q @ (1/u))`` is a matrix product; ``Σ log u_m`` is the log of
  products over chunks of 8 (one log per 8 terms). A custom autograd function recomputes ``1/u``
  in the backward pass instead of storing it, so memory stays O(block · P) with gradients.
  Eigenvalues equal to ~1e-10 (relative) are merged first: Schur complements sharing a prior part
  (a BGMM predictive: prior + low-rank scatter) leave a few distinct values out of d_o. Values
  left single still go into chunk products; only repeated ones take a log each, times their
  multiplicity (a low-rank-plus-ridge pair: ~80 single values and one shared ridge value). Where
  many distinct values remain (general scales) and the caller asks for it (``compress=True``),
  both sums, functions of the one scalar ``t = s / c`` per pair and query, are compressed into a
  few poles (see :class:`RationalFit`), validated to ``RATIONAL_RTOL``;
- otherwise (many inputs and many distinct values): plain tensor operations on ``y(x)``.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .._threads import one_thread

CHUNK = 8
#: Generalised eigenvalues within this relative distance of a group's first are merged; each term
#: of ``Σ y²/u`` then moves by at most that (relative) and ``Σ log u`` only to second order.
#: Rounding spreads equal eigenvalues of a 300-D pair by ~1e-11.
CLUSTER_RTOL = 1e-10
#: Chunk products are used while ``CHUNK · |log u|`` stays below this fraction of log(finfo.max).
LOG_MARGIN = 0.8
MAX_QUADRATIC_INPUTS = 4
#: Pairs with more distinct eigenvalues than this can be compressed to a few poles.
RATIONAL_MIN_VALUES = 64
#: Numbers of poles tried, in order; the first that meets ``RATIONAL_RTOL`` is kept.
RATIONAL_POLES = (24, 32, 40, 48)
#: Largest error of a compressed sum allowed on the validation grid, relative to the sum of the
#: absolute values of its terms (``Σ_m |q_m| / u_m``; ``Σ_m log u_m`` for the log sum) — the scale
#: of the rounding error of the uncompressed sums themselves.
RATIONAL_RTOL = 1e-12
#: The fit covers ``t`` from ``10^-DECADES / λ_max`` to ``10^DECADES / λ_min``; beyond, both the
#: sums and their compressions reduce to their (matched) leading asymptotic terms.
RATIONAL_DECADES = 8.0
#: Fit points (log-spaced ``t``); validation takes twice as many, between and beyond them.
RATIONAL_GRID = 150


def _log_t_grid(
    lam_lo: torch.Tensor, lam_hi: torch.Tensor, w: torch.Tensor, decades: float
) -> torch.Tensor:
    """``t`` at relative positions ``w (n,)`` of the fitted log range: (B, 1) -> (B, n)."""
    start = -torch.log(lam_hi) - decades * math.log(10.0)
    stop = -torch.log(lam_lo) + decades * math.log(10.0)
    return torch.exp(start + w * (stop - start))


def _terms(t: torch.Tensor, lam: torch.Tensor):
    """``1/(1 + tλ)`` and ``log(1 + tλ)``: t (B, n), lam (B, G) -> 2 × (B, n, G)."""
    tl = t.unsqueeze(-1) * lam.unsqueeze(-2)
    return (1.0 + tl).reciprocal(), torch.log1p(tl)


class RationalFit:
    r"""Few-pole compression of ``Σ_m q_fm / (1 + t λ_m)`` and ``Σ_m log(1 + t λ_m)``, all ``t > 0``.

    Both are Stieltjes-type functions of ``t`` with poles at ``−1/λ_m`` on the negative axis, so
    a few poles ``μ_j`` (Chebyshev-spaced in ``log λ`` over ``[λ_min, λ_max]``) with residues
    fitted by weighted least squares on a log-spaced grid of ``t`` approximate them to near
    rounding: ``Σ_j ρ_fj / (1 + t μ_j)`` and ``Σ_j ρ^log_j log(1 + t μ_j)``. The exact sums on the
    fit and validation grids are computed once here; :meth:`fit` tries a number of poles.

    Parameters
    ----------
    lam: (B, G)
        Positive eigenvalues of each pair.
    q: (B, F, G)
        Numerators.
    """

    def __init__(self, lam: torch.Tensor, q: torch.Tensor) -> None:
        f64 = torch.float64
        self.lam, self.q = lam.to("cpu", f64), q.to("cpu", f64)
        self.lo, self.hi = self.lam.amin(-1, keepdim=True), self.lam.amax(-1, keepdim=True)
        self.grids = []
        for w in (
            torch.linspace(0.0, 1.0, RATIONAL_GRID, dtype=f64),
            # validation: between and beyond the fitted points
            torch.linspace(-0.05, 1.05, 2 * RATIONAL_GRID + 1, dtype=f64),
        ):
            t = _log_t_grid(self.lo, self.hi, w, RATIONAL_DECADES)
            inv, logs = _terms(t, self.lam)  # (B, T, G)
            self.grids.append(
                (
                    t,
                    (inv @ self.q.mT).mT,
                    (inv @ self.q.abs().mT).mT,  # (B, F, T)
                    logs.sum(-1),
                )
            )  # (B, T)

    def fit(self, n_poles: int):
        """``mu (B, n), rho (B, F, n), rho_log (B, n), error``: ``error`` is the largest error on
        the validation grid relative to the sum of the absolute values of the terms, over every
        function and pair (with the rounding amplification of the residues)."""
        v = torch.sin(0.5 * math.pi * torch.linspace(-1.0, 1.0, n_poles, dtype=torch.float64))
        mu = torch.exp(torch.log(self.lo) + 0.5 * (v + 1.0) * torch.log(self.hi / self.lo))
        t, value, scale, log_sum = self.grids[0]
        basis_inv, basis_log = _terms(t, mu)  # (B, T, n)
        weight = scale.reciprocal().unsqueeze(-1)  # (B, F, T, 1)
        rho = torch.linalg.lstsq(
            basis_inv.unsqueeze(-3) * weight, value.unsqueeze(-1) * weight, driver="gelsd"
        ).solution.squeeze(-1)  # (B, F, n)
        rho_log = torch.linalg.lstsq(
            basis_log / log_sum.unsqueeze(-1),
            torch.ones_like(log_sum).unsqueeze(-1),
            driver="gelsd",
        ).solution.squeeze(-1)  # (B, n)
        t, value, scale, log_sum = self.grids[1]
        basis_inv, basis_log = _terms(t, mu)
        err_inv = ((rho @ basis_inv.mT - value).abs() / scale).amax()
        err_log = ((basis_log @ rho_log.unsqueeze(-1)).squeeze(-1) - log_sum).abs() / log_sum
        # rounding in the compressed sums: residues much larger than the terms would amplify it
        amp = ((rho.abs() @ basis_inv.mT) / scale).amax()
        error = max(
            float(err_inv), float(err_log.amax()), float(amp) * torch.finfo(torch.float64).eps
        )
        return mu, rho, rho_log, error


def _log_sum(
    u: torch.Tensor, n_single: int, counts: torch.Tensor | None, log_bound: float
) -> torch.Tensor:
    """``Σ_m n_m log u_m`` over axis -2 (..., G, N) -> (..., N): the first ``n_single`` values
    (a multiple of CHUNK, each n_m = 1) by one log per chunk of CHUNK products when they stay
    inside float64 range; the rest weighted by ``counts (..., 1, G − n_single)``."""
    single, repeated = u[..., :n_single, :], u[..., n_single:, :]
    if CHUNK * log_bound > LOG_MARGIN * math.log(torch.finfo(u.dtype).max):
        total = single.log().sum(-2)
    else:
        total = single.unflatten(-2, (-1, CHUNK)).prod(-2).log_().sum(-2)
    if counts is not None:
        total = total + (counts @ repeated.log()).squeeze(-2)
    return total


class _QuadraticPairSums(torch.autograd.Function):
    """``(Σ_m n_m log(c + s λ_m), Q @ (1/(c + s λ)))``, differentiable in ``s`` only.

    s (..., P, 1, N), lam (..., P, G, 1), q and q_lam (..., P, F, G), lam_counts (..., P, 1, G)
    (``n_m λ_m``); the first ``n_single`` values have n_m = 1, the others ``counts``
    (..., P, 1, G − n_single) or there are none (None) -> (..., P, N), (..., P, F, N).
    ``1/u`` is recomputed in the backward pass rather than stored.
    """

    @staticmethod
    def forward(ctx, s, c: float, lam, lam_max: float, q, q_lam, lam_counts, n_single: int, counts):
        u = (lam * s).add_(c)
        log_bound = (
            max(abs(math.log(c)), math.log(c + float(s.max()) * lam_max)) if s.numel() else 0.0
        )
        log_sum = _log_sum(u, n_single, counts, log_bound)
        moments = q @ u.reciprocal_()
        ctx.save_for_backward(s, lam, q_lam, lam_counts)
        ctx.c = c
        return log_sum, moments

    @staticmethod
    def backward(ctx, grad_log_sum, grad_moments):
        s, lam, q_lam, lam_counts = ctx.saved_tensors
        with one_thread():  # as the forward pass (torchpromp._threads)
            w = (lam * s).add_(ctx.c).reciprocal_()
            grad_s = grad_log_sum.unsqueeze(-2) * (lam_counts @ w)
            grad_s = grad_s - (grad_moments * (q_lam @ w.mul_(w))).sum(-2, keepdim=True)
        return grad_s, None, None, None, None, None, None, None, None


def cluster_eigenvalues(lam: torch.Tensor, rtol: float = CLUSTER_RTOL) -> torch.Tensor:
    """Group index of each ascending eigenvalue (..., d_o) -> (..., d_o) long.

    A group starts at an eigenvalue and takes every following one within ``rtol`` of it
    (relative). Schur complements that share a prior part (BGMM predictives: prior + low-rank
    scatter) have generalised eigenvalues equal up to rounding on most directions.
    """
    rows = lam.detach().reshape(-1, lam.shape[-1]).cpu().numpy()
    ids = np.zeros(rows.shape, dtype=np.int64)
    for r, row in enumerate(rows):
        group, start = 0, row[0] if row.size else 0.0
        for m in range(1, row.size):
            if row[m] > start * (1.0 + rtol):
                group, start = group + 1, row[m]
            ids[r, m] = group
    return torch.as_tensor(ids, device=lam.device).reshape(lam.shape)


def _quadratic_features(xt: torch.Tensor, t: torch.Tensor | None = None) -> torch.Tensor:
    """``(1, x, x_a x_b for a ≤ b)``: xt (..., d_i, N) -> (..., F, N); with a query scale
    ``t (..., 1, N)`` (queries given as ``t x``) those of ``t y(x)``: ``(t², t · t x, …)``."""
    a, b = torch.triu_indices(xt.shape[-2], xt.shape[-2], device=xt.device)
    one, linear = (torch.ones_like(xt[..., :1, :]), xt) if t is None else (t.square(), xt * t)
    return torch.cat([one, linear, xt[..., a, :] * xt[..., b, :]], -2)


class PairTerms:
    """Fixed data of all pairs and their per-query Chernoff terms.

    Parameters
    ----------
    lam: (..., P, d_o)
        Generalised eigenvalues of each pair (positive).
    offset, gain: (..., P, d_o), (..., P, d_o, d_i)
        ``y(x) = offset + gain @ x`` in the pair's eigenbasis.
    compress:
        Compress the sums to a few poles where more than ``RATIONAL_MIN_VALUES`` distinct values
        remain (``compressible``); they stay exact if no pole count meets ``RATIONAL_RTOL``.
    """

    def __init__(
        self, lam: torch.Tensor, offset: torch.Tensor, gain: torch.Tensor, compress: bool = False
    ) -> None:
        self.d_out, d_in = gain.shape[-2], gain.shape[-1]
        self.sum_log_lam = lam.log().sum(-1).unsqueeze(-1)  # (..., P, 1)
        self.compressed = False
        groups = cluster_eigenvalues(lam)
        n_groups = int(groups.max()) + 1 if groups.numel() else 0
        many = n_groups > RATIONAL_MIN_VALUES
        if many and compress:
            n_groups = min(n_groups, RATIONAL_POLES[0])  # the cost if compression succeeds
        n_features = 1 + d_in + d_in * (d_in + 1) // 2
        # quadratic features pay off with few inputs, or (many inputs) with few distinct values:
        # per query and pair it costs ~n_groups (F + 3), the plain path d_o (d_i + 3)
        self.quadratic = d_in <= MAX_QUADRATIC_INPUTS or n_groups * (
            n_features + 3
        ) < self.d_out * (d_in + 3)
        #: whether ``compress=True`` would try the pole compression (quadratic path, many values)
        self.compressible = self.quadratic and many
        if self.quadratic:
            self._setup_quadratic(lam, offset, gain, groups, compress)
        else:
            self.lam, self.offset, self.gain = lam.unsqueeze(-1), offset.unsqueeze(-1), gain
            self.n_values = self.d_out

    def _setup_quadratic(self, lam, offset, gain, groups, compress: bool) -> None:
        d_in = gain.shape[-1]
        a, b = torch.triu_indices(d_in, d_in, device=gain.device)
        cross = torch.where(a == b, 1.0, 2.0).to(gain.dtype)
        q = torch.cat(
            [
                offset.unsqueeze(-1).square(),
                2.0 * offset.unsqueeze(-1) * gain,
                cross * gain[..., a] * gain[..., b],
            ],
            -1,
        ).mT  # (..., P, F, d_o)
        self.lam_max = float(lam.max()) if lam.numel() else 0.0
        n_groups = int(groups.max()) + 1 if groups.numel() else 0
        #: coefficient of log c in Σ log u that the stored poles leave out (padding, compression)
        self.log_c_coef: float | torch.Tensor = 0.0
        if compress and n_groups > RATIONAL_MIN_VALUES and self._setup_rational(lam, q):
            return
        if n_groups < self.d_out:
            self._store_merged(lam, q, groups, n_groups)
        else:
            # no merging: pad to a multiple of CHUNK with λ = 0 (u = c, corrected for) and zero moments
            n_pad = -self.d_out % CHUNK
            self.n_single, self.counts = self.d_out + n_pad, None
            self.log_c_coef = -float(n_pad)
            lam, q = (torch.nn.functional.pad(t, (0, n_pad)) for t in (lam, q))
            self._store(lam, q, n_groups)

    def _store_merged(self, lam, q, groups, n_groups) -> None:
        """Merged eigenvalues: each group's mean λ (first-order exact for Σ log u), summed moments
        and multiplicity. Per pair, groups of one value come first (padded with λ = 0, u = c,
        corrected for, to a multiple of CHUNK that every pair shares), then repeated groups
        (padded with count 0)."""
        counts = torch.zeros_like(lam[..., :n_groups]).scatter_add(-1, groups, torch.ones_like(lam))
        lam_g = torch.zeros_like(counts).scatter_add(-1, groups, lam) / counts.clamp_min(1.0)
        q_g = torch.zeros_like(q[..., :n_groups]).scatter_add(
            -1, groups.unsqueeze(-2).expand_as(q), q
        )
        single = counts == 1.0
        n_single = int(single.sum(-1).max()) if single.numel() else 0
        n_single -= n_single % -CHUNK
        n_repeated = int((counts > 1.0).sum(-1).max()) if counts.numel() else 0
        # a stable sort puts each pair's single groups first, repeated next, unused (count 0) last
        key = torch.where(single, 0, torch.where(counts > 1.0, 1, 2))
        order = torch.sort(key, dim=-1, stable=True).indices
        lam_g, counts, key = (t.gather(-1, order) for t in (lam_g, counts, key))
        q_g = q_g.gather(-1, order.unsqueeze(-2).expand_as(q_g))
        n_single_p = (key == 0).sum(-1, keepdim=True)  # (..., P, 1)
        n_repeated_p = (key == 1).sum(-1, keepdim=True)
        pos = torch.arange(n_single + n_repeated, device=lam.device)
        # slot j < n_single holds the pair's j-th single group, slot n_single + r its r-th repeated one
        is_single_slot = pos < n_single
        valid = torch.where(is_single_slot, pos < n_single_p, pos - n_single < n_repeated_p)
        src = torch.where(is_single_slot, pos, pos - n_single + n_single_p)
        src = torch.where(valid, src, 0)
        lam_s = torch.where(valid, lam_g.gather(-1, src), 0.0)
        counts_s = torch.where(valid, counts.gather(-1, src), 0.0)
        q_s = torch.where(
            valid.unsqueeze(-2),
            q_g.gather(-1, src.unsqueeze(-2).expand(*q_g.shape[:-1], pos.numel())),
            0.0,
        )
        self.n_single = n_single
        self.log_c_coef = -(n_single - n_single_p).to(lam.dtype)  # padded single slots
        self.counts = counts_s[..., n_single:].unsqueeze(-2) if n_repeated else None
        self._store(lam_s, q_s, n_groups)

    def _setup_rational(self, lam, q) -> bool:
        """Compress every pair's sums to a few poles (:class:`RationalFit`); False (and
        nothing set) if no pole count in ``RATIONAL_POLES`` meets ``RATIONAL_RTOL``."""
        batch, G, F = lam.shape[:-1], lam.shape[-1], q.shape[-2]
        fit = RationalFit(lam.reshape(-1, G), q.reshape(-1, F, G))
        for n in (n for n in RATIONAL_POLES if 2 * n <= G):  # worth it only with far fewer poles
            mu, rho, rho_log, error = fit.fit(n)
            if error <= RATIONAL_RTOL:
                break
        else:
            return False
        mu, rho, rho_log = (t.to(dtype=lam.dtype, device=lam.device) for t in (mu, rho, rho_log))
        self.compressed, self.rational_error = True, error
        # Σ_m log u_m = d_o log c + Σ_m log(1 + tλ_m) ≈ Σ_j ρ_j log(c + sμ_j) + (d_o − Σ_j ρ_j) log c
        self.n_single, self.counts = 0, rho_log.reshape(*batch, 1, n)
        self.log_c_coef = self.d_out - self.counts.sum(-1)  # (..., P, 1)
        self._store(mu.reshape(*batch, n), rho.reshape(*batch, F, n), n)
        return True

    def _store(self, lam, q, n_values) -> None:
        self.q, self.n_values = q, n_values
        self.lam = lam.unsqueeze(-1)
        self.q_lam = q * lam.unsqueeze(-2)
        counts = torch.ones_like(lam[..., : self.n_single])
        if self.counts is not None:
            counts = torch.cat([counts, self.counts.squeeze(-2)], -1)
        self.lam_counts = (lam * counts).unsqueeze(-2)

    def _sums(
        self, xt: torch.Tensor, s: torch.Tensor, c: float, t: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``Σ_m log u_m`` and ``Σ_m y_m² / u_m`` with ``u = c + s λ``:
        s (..., P, 1, N) -> 2 × (..., P, N).

        With a query scale ``t`` (..., 1, N) the queries are ``t x`` and the second sum is that of
        ``(t y_m)²`` (overflow-safe for huge queries)."""
        if self.quadratic:
            log_sum, moments = _QuadraticPairSums.apply(
                s,
                c,
                self.lam,
                self.lam_max,
                self.q,
                self.q_lam,
                self.lam_counts,
                self.n_single,
                self.counts,
            )
            quad = (_quadratic_features(xt, t).unsqueeze(-3) * moments).sum(-2)
            return log_sum + self.log_c_coef * math.log(c), quad
        u = self.lam * s + c
        offset = self.offset if t is None else self.offset * t.unsqueeze(-3)
        y2 = (offset + self.gain @ xt.unsqueeze(-3)).square()
        return u.log().sum(-2), (y2 / u).sum(-2)

    def chernoff(
        self,
        xt: torch.Tensor,
        log_ai: torch.Tensor,
        log_r: torch.Tensor,
        alpha: float,
        beta: float,
        t: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Chernoff-α term of every pair for queries xt (..., d_i, N), in the direction β -> (..., P, N).

        ``log_ai``, ``log_r``: (..., P, N) log scale factor of the first component and log ratio r.
        ``t`` (..., 1, N): optional query scale (queries given as ``t x``; ``log_ai`` then that of
        ``t² a_i``), see :meth:`_sums`.
        """
        log_sum, quad = self._sums(xt, (beta * log_r.exp()).unsqueeze(-2), 1.0 - beta, t)
        return 0.5 * alpha * (1.0 - alpha) * quad * torch.exp(-log_ai) + 0.5 * (
            log_sum - beta * (self.d_out * log_r + self.sum_log_lam)
        )
