r"""Certified screening of the pair terms of the fast epistemic bound.

In the Kolchinsky–Tracey bound ``Σ_i π_i H_i − Σ_i π_i log Σ_j π_j exp(−C_ij)`` a pair term whose
``π_j exp(−C_ij)`` is tiny next to ``π_i`` moves the bound by less than rounding. Dropping a set
``J`` of terms from row ``i`` changes the bound by at most
``π_i log(1 + Σ_J y_ij) ≤ Σ_J π_i softplus(log y_ij)`` with ``y_ij = π_j exp(−C_ij) / π_i``, so a
term is *negligible* when ``π_i softplus(log π_j − log π_i − B_ij) ≤ 2⁻⁵² / (K (K − 1))`` for a
lower bound ``B_ij ≤ C_ij`` (tested through its two upper bounds ``π_j exp(−B_ij)`` and
``π_i (max(l, 0) + log 2)``): all negligible terms together move the bound by at most ``2⁻⁵²``
in absolute value. A pair whose two terms are negligible at every query of a block needs no
exact (generalised-eigen) evaluation there.

The lower bound costs one Cholesky factor per pair and direction (plus one triangular solve of a
triangular right-hand side for the pairs that the cruder slope bound below cannot rule out), and O(d_i²) per query and pair. With ``Σ_i = a_i C_i``, ``Σ_j = a_j C_j``, ``s = log(a_j / a_i)`` and
``C̄ = (1−β) C_i + β C_j`` (β = α for ``C_α(p_i, p_j)``, 1 − α for ``C_α(p_j, p_i)``):

- Mahalanobis part: ``(1−β) a_i C_i + β a_j C_j ≼ max(a_i, a_j) C̄``, so
  ``Δᵀ Σ_α⁻¹ Δ ≥ ‖L̄⁻¹ Δ(x)‖² / max(a_i, a_j)``, and ``L̄⁻¹ Δ(x) = L̄⁻¹ [e, F] (1, x)`` is a
  fixed ``d_o × (1 + d_i)`` map, reduced to its triangular QR factor;
- log-determinant part ``D(s) = ½ Σ_m [log(1−β + β e^{s + s_m}) − β (s + s_m)] ≥ 0`` over the
  pencil's log eigenvalues ``s_m`` is convex in ``s``, so it lies above its tangent at ``s = 0``,
  ``D(0) = ½ log|C̄| − ½ (1−β) log|C_i| − ½ β log|C_j|`` and
  ``D′(0) = ½ (1−β) (d_o − tr(C̄⁻¹ C_i))`` (before that slope is computed: above
  ``D(0) − ½ d_o β s`` for s > 0 and ``D(0) + ½ d_o (1−β) s`` for s < 0, since
  ``−½ d_o β < D′ < ½ d_o (1−β)``), and above its Jensen bound
  ``½ d_o [log(1−β + β e^{s + s̄}) − β (s + s̄)]`` with ``s̄ = (log|C_j| − log|C_i|) / d_o``.

Where the components barely overlap over the queries (e.g. random scales of 300 dimensions) every
pair is screened out and a query costs O(K² d_i²); the pairs that matter keep their exact terms.
"""

from __future__ import annotations

import math

import torch

from .._linalg import half_logdet, tril_solve_sq_norm

#: A bound term is dropped where it moves the bound by at most this, all such terms together.
ABS_TOL = 2.0**-52
#: Relative safety margin taken off the lower bounds (their own rounding is ~1e-13).
MARGIN = 1e-8


def _log_mix(beta: float, u: torch.Tensor) -> torch.Tensor:
    """``log(1 − β + β e^u) − β u``, elementwise (≥ 0, convex, 0 at u = 0)."""
    return torch.logaddexp(torch.full_like(u, math.log1p(-beta)), u + math.log(beta)) - beta * u


class PairScreen:
    """Per-pair data of the lower bounds ``B_ij ≤ C_ij`` and the negligibility test.

    Parameters
    ----------
    schur: (*B, K, d_o, d_o)
        The components' Schur complements ``C_k`` (only their lower triangles are read).
    tril_c, half_logdet_c: (*B, K, d_o, d_o), (*B, K)
        Their Cholesky factors and ``½ log|C_k|``.
    offset, gain: (*B, K, d_o), (*B, K, d_o, d_i)
        Conditional means ``μ_k(x) = offset_k + gain_k x`` (``x`` centred).
    pair_i, pair_j: (P,)
        The pairs ``i < j``.
    alpha:
        Chernoff exponent.
    """

    def __init__(self, schur, tril_c, half_logdet_c, offset, gain, pair_i, pair_j, alpha: float):
        self.pair_i, self.pair_j, self.alpha = pair_i, pair_j, alpha
        K, d_o = schur.shape[-3], schur.shape[-1]
        self.d_out, self._tril_c = d_o, tril_c
        self.log_tol = math.log(ABS_TOL) - math.log(max(1, K * (K - 1)))
        h_i, h_j = half_logdet_c.index_select(-1, pair_i), half_logdet_c.index_select(-1, pair_j)
        self.s_bar = 2.0 * (h_j - h_i) / d_o  # (*B, P)
        #: per direction β: (β, R (*B, P, r, 1 + d_i), D(0) (*B, P), D'(0) (*B, P), usable
        #: (*B, P) or None where all are, the P factors L̄); D'(0) is NaN until :meth:`_refine`
        self.directions = []
        for beta in (alpha,) if alpha == 0.5 else (alpha, 1.0 - alpha):
            parts = [
                self._pair(schur, offset, gain, int(i), int(j), beta)
                for i, j in zip(pair_i.tolist(), pair_j.tolist())
            ]
            r, half_logdet_bar, ok = (
                torch.stack([q[k] for q in parts], -3 if k == 0 else -1) for k in range(3)
            )
            d0 = half_logdet_bar - (1.0 - beta) * h_i - beta * h_j
            slope = torch.full_like(d0, math.nan)
            ok = ok & d0.isfinite()
            self.directions.append(
                (beta, r, d0, slope, None if ok.all() else ok, [q[3] for q in parts])
            )
        #: pairs whose tangent slopes D'(0) are known (shared with restricted copies)
        self.refined = torch.zeros(pair_i.shape, dtype=torch.bool, device=pair_i.device)

    @staticmethod
    def _pair(schur, offset, gain, i: int, j: int, beta: float):
        """``R`` of ``L̄⁻¹ [e, F]``, ``½ log|C̄|``, whether ``C̄`` factored and ``L̄``, for
        ``C̄ = (1−β) C_i + β C_j`` (its lower triangle is what the Cholesky reads)."""
        tril_bar, info = torch.linalg.cholesky_ex(
            torch.lerp(schur[..., i, :, :], schur[..., j, :, :], beta)
        )
        ok = info == 0  # a pencil mean that does not factor is never screened out
        if not bool(ok.all()):
            eye = torch.eye(tril_bar.shape[-1], dtype=tril_bar.dtype, device=tril_bar.device)
            tril_bar = torch.where(ok[..., None, None], tril_bar, eye)
        # Δ_ij(x) = [e, F] (1, x): e the offsets' difference, F the gains'
        lift = torch.cat(
            [
                (offset[..., i, :] - offset[..., j, :]).unsqueeze(-1),
                gain[..., i, :, :] - gain[..., j, :, :],
            ],
            -1,
        )
        r = torch.linalg.qr(torch.linalg.solve_triangular(tril_bar, lift, upper=False), mode="r").R
        return r, half_logdet(tril_bar), ok, tril_bar

    def _refine(self, ps: list[int]) -> None:
        """Compute the tangent slopes ``D′(0) = ½ (1−β) (d_o − tr(C̄⁻¹ C_i))`` of pairs ``ps``
        (one triangular solve each), in place."""
        for beta, _, _, slope, _, trils in self.directions:
            for p in ps:
                tril_i = self._tril_c[..., int(self.pair_i[p]), :, :]
                trace = tril_solve_sq_norm(trils[p], tril_i)  # ‖L̄⁻¹ L_i‖² = tr(C̄⁻¹ C_i)
                slope[..., p] = 0.5 * (1.0 - beta) * (self.d_out - trace)
            self.refined[ps] = True

    def restricted(self, shift: torch.Tensor, a: torch.Tensor) -> "PairScreen":
        """The screen for queries ``z`` with ``x = shift + a z``: shift (*B, d_i), a (*B, d_i, q)."""
        lift = torch.cat(
            [
                torch.cat(
                    [torch.ones_like(shift[..., :1]), torch.zeros_like(a[..., 0, :])], -1
                ).unsqueeze(-2),
                torch.cat([shift.unsqueeze(-1), a], -1),
            ],
            -2,
        ).unsqueeze(-3)  # (*B, 1, 1 + d_i, 1 + q)
        out = object.__new__(PairScreen)
        out.__dict__.update(self.__dict__)
        out.directions = [(b, r @ lift, *rest) for b, r, *rest in self.directions]
        return out

    def lower_bounds(self, xc: torch.Tensor, log_a: torch.Tensor) -> list:
        """``[(β, B (*B, P, N))]``: lower bounds of the Chernoff terms of every pair, direction β
        (``C_α(p_i, p_j)`` for β = α, ``C_α(p_j, p_i)`` for β = 1 − α; one entry for α = ½), at
        centred queries xc (*B, d_q, N) with log scale factors log_a (*B, K, N); −inf where a
        pencil mean did not factor."""
        la_i, la_j = log_a.index_select(-2, self.pair_i), log_a.index_select(-2, self.pair_j)
        s = la_j - la_i  # (*B, P, N)
        inv_max_a = torch.exp(-torch.maximum(la_i, la_j))
        feats = torch.cat([torch.ones_like(xc[..., :1, :]), xc], -2).unsqueeze(-3)
        c = 0.5 * self.alpha * (1.0 - self.alpha)
        out = []
        for beta, r, d0, slope, ok, _ in self.directions:
            maha = c * (r @ feats).square().sum(-2) * inv_max_a
            jensen = 0.5 * self.d_out * _log_mix(beta, s + self.s_bar.unsqueeze(-1))
            # the tangent at 0 where D'(0) is known, else D'(s) ∈ (−½ d_o β, ½ d_o (1−β))
            slope_or_bound = torch.where(
                self.refined.unsqueeze(-1),
                slope.unsqueeze(-1),
                torch.where(s > 0, -0.5 * self.d_out * beta, 0.5 * self.d_out * (1.0 - beta)),
            )
            tangent = d0.unsqueeze(-1) + slope_or_bound * s
            lb = maha + torch.maximum(jensen, tangent).clamp_min(0.0)
            lb = lb - MARGIN * (1.0 + maha + jensen + tangent.abs())
            out.append((beta, lb if ok is None else torch.where(ok.unsqueeze(-1), lb, -math.inf)))
        return out

    def needed(self, xc: torch.Tensor, log_a: torch.Tensor, log_pi: torch.Tensor) -> torch.Tensor:
        """Which pairs have a term that is not negligible at some query: xc (*B, d_q, N) centred
        queries, log_a and normalised log weights log_pi (*B, K, N) -> (P,) bool. Pairs the
        slope bound cannot rule out get their tangent slopes first (:meth:`_refine`)."""
        need = self._needed(xc, log_a, log_pi)
        unknown = (need & ~self.refined).nonzero().flatten().tolist()
        if unknown:
            self._refine(unknown)
            need = self._needed(xc, log_a, log_pi)
        return need

    def _needed(self, xc, log_a, log_pi) -> torch.Tensor:
        lp_i, lp_j = log_pi.index_select(-2, self.pair_i), log_pi.index_select(-2, self.pair_j)
        need = torch.zeros(self.pair_i.shape, dtype=torch.bool, device=self.pair_i.device)
        for beta, lb in self.lower_bounds(xc, log_a):
            if self.alpha == 0.5:
                rows = ((lp_i, lp_j), (lp_j, lp_i))
            elif beta == self.alpha:
                rows = ((lp_i, lp_j),)  # C_α(p_i, p_j): row i
            else:
                rows = ((lp_j, lp_i),)  # C_α(p_j, p_i): row j
            for lp_row, lp_other in rows:
                # π_row softplus(l) ≤ π_other e^{-B} and ≤ π_row (max(l, 0) + log 2)
                bad = ~(lp_other - lb <= self.log_tol)  # NaN counts as needed
                if bool(bad.any()):
                    l_pos = (lp_other - lp_row - lb).clamp_min(0.0)
                    bad &= ~(lp_row + torch.log(l_pos + math.log(2.0)) <= self.log_tol)
                    need |= bad.movedim(-2, 0).reshape(need.numel(), -1).any(-1)
        return need
