r"""Fast batched epistemic entropy lower bound of a conditional Student-t mixture
(docs/concepts.md#conditioning-a-t-mixture).

Conditioning component k of a Student-t mixture on ``x^i`` (input indices ``idx``, ``d_i`` of them)
leaves the Schur complement ``C_k = S^{oo} − S^{oi} S^{ii⁻¹} S^{io}`` independent of the query;
only the scalar ``δ_k(x) = (x − m^i_k)ᵀ S_k^{ii⁻¹} (x − m^i_k)``, the mean and the weight change.
The moment-matched epistemic part is ``N(μ_k(x), a_k(x) C_k)`` with
``a_k(x) = δ_k(x) / (ν_k + d_i − 2)``. For a pair (i, j) the generalised eigendecomposition
``C_j v = λ C_i v`` (computed once) turns ``(1−α) a_i C_i + α a_j C_j`` into a diagonal matrix in a
fixed basis, so the Chernoff term of each pair costs O(d_o) per query after the mean map, and the
whole bound O(K² d_o) per query (for few inputs; O(K² d_o d_i) otherwise) with no per-query
factorisation. The per-pair sums are in :mod:`torchpromp.entropy._pairs`. A pair's
eigendecomposition is computed only when some query needs it: a certified lower bound of its
Chernoff terms (one Cholesky factor per pair, :mod:`torchpromp.entropy._screen`) rules out the
pairs that move the bound by less than ``2⁻⁵²`` in all, which on components far apart (many
outputs) is every pair. The per-model work is cached with the mixture
(:func:`prepare_epistemic_lower_bound`), so functional calls and the acquisitions share it.
"""

from __future__ import annotations

import copy
import math
import weakref

import torch

from .._shapes import broadcast_shapes
from .._threads import one_thread
from .._validation import (
    as_float_tensor,
    as_index,
    check_finite,
    check_int,
    check_last_dim,
    check_positive,
    complement_index,
    safe_cholesky,
)
from ..distributions import DELTA_FLOOR
from .._linalg import exp_or_inf, half_logdet, log1p_ratio, scale_exponent, schur_blocks
from ..distributions.student_t import student_t_log_density
from ._gaussian import LOG_2PI_E, check_alpha, kolchinsky_tracey
from ._pairs import PairTerms
from ._screen import PairScreen
from .bounds import lower_bound

__all__ = [
    "EpistemicLowerBound",
    "epistemic_lower_bound",
    "prepare_epistemic_lower_bound",
    "naive_epistemic_lower_bound",
]

#: Default floor on δ, the same as ``StudentTMixture.condition``'s (``DELTA_FLOOR``).
DEFAULT_EPS = DELTA_FLOOR
#: Target size (numbers) of a block's per-pair work tensors when ``block_size`` is not given:
#: ≈512 queries at K = 5, d_o = 298 (fastest there), ≈128 at K = 10 or d_o = 1000.
BLOCK_ELEMENTS = 1_600_000
#: With ``compress=None`` a bound compresses its pair sums to a few poles (``_pairs.RationalFit``)
#: once it has been asked for this many queries in all (the call that crosses it included): the
#: measured break-even on K = 5, d = 300 models with 2 inputs whose pairs are all evaluated, one
#: thread — 4,700 on a quiet core, ≈3,000 under load (docs/design_choices.md); a call of at least
#: ``COMPRESS_AFTER`` queries that compresses first pays it back within the call.
COMPRESS_AFTER = 5000
#: Divergence given to a pair term the screen rules out: ``exp(−SKIPPED) = 0`` as for +inf, but
#: finite, so that a zero-weight component's row stays ``0 · finite``.
SKIPPED = 1e300


def _tri_solve(tril: torch.Tensor, rhs: torch.Tensor) -> torch.Tensor:
    return torch.linalg.solve_triangular(tril, rhs, upper=False)


def _check_eps(eps) -> float:
    if isinstance(eps, bool) or not (
        isinstance(eps, (int, float)) and math.isfinite(eps) and eps > 0
    ):
        raise ValueError(f"eps must be a positive finite number (floor on δ); got {eps!r}")
    return float(eps)


def _mixture_sources(mix) -> tuple[torch.Tensor, ...]:
    """The tensors the bound reads from ``mix``: log-weights (or weights), df, loc, scale (or
    scale_tril), as the mixture stores them."""
    for name in ("df", "loc"):
        if not hasattr(mix, name):
            raise TypeError(
                f"mix must be a StudentTMixture (weights, df, loc, scale_tril); it has no '{name}'"
            )
    weights = mix.log_weights if hasattr(mix, "log_weights") else mix.weights
    return weights, mix.df, mix.loc, mix.scale if hasattr(mix, "scale") else mix.scale_tril


def _mixture_tensors(mix):
    """``log_weights (*B, K), df (*B, K), loc (*B, K, d), scale (*B, K, d, d)`` broadcast to one batch."""
    log_w, df, loc, scale = _mixture_sources(mix)
    if not hasattr(mix, "log_weights"):
        log_w = torch.log(log_w)
    if not hasattr(mix, "scale"):
        scale = scale @ scale.mT
    for tensor, name in ((df, "mix.df"), (loc, "mix.loc"), (scale, "mix.scale")):
        check_finite(tensor, name)
    d = loc.shape[-1]
    batch = broadcast_shapes(log_w.shape, df.shape, loc.shape[:-1], scale.shape[:-2])
    return tuple(
        t.detach()
        for t in (
            log_w.expand(batch),
            df.expand(batch).to(loc.dtype),
            loc.expand(*batch, d),
            scale.expand(*batch, d, d),
        )
    )


class EpistemicLowerBound:
    r"""Entropy lower bound of the epistemic part of ``mix`` conditioned on ``x^{idx}``, many queries.

    ``EpistemicLowerBound(mix, idx)(x)`` equals
    ``lower_bound(mix.condition(idx, x, part="epistemic").moment_match(), alpha)`` (to ~1e-12),
    but the per-model work (input Choleskies, gains, Schur complements and their factors, the
    pair screen) is done once here, and a pair's generalised eigendecomposition once when a query
    first needs it. A query costs O(K² d_i²) for the screen, plus, for the pairs it cannot rule
    out, O(K² d_o) and the O(K d_o d_i) mean map — O(K² G) with G ≤ d_o the number of distinct
    generalised eigenvalues of a pair, which is small for BGMM predictives (shared prior part;
    equal eigenvalues are merged, see ``_pairs``). The screened-out terms move the bound by at
    most ``2⁻⁵²`` in all (absolute). The result is differentiable in ``x`` only: the model's
    tensors are detached here (use :func:`naive_epistemic_lower_bound` for gradients with
    respect to the mixture's parameters).

    Parameters
    ----------
    mix:
        ``StudentTMixture`` (needs ``log_weights``/``weights``, ``df``, ``loc`` and ``scale`` or
        ``scale_tril``), batch ``B``, ``K`` components, ``d`` dims.
    idx:
        Conditioned (input) dimensions, any order; the outputs are the rest, in increasing order.
    alpha:
        Chernoff exponent in (0, 1).
    eps:
        Floor on ``δ_k(x)`` in the epistemic scale ``δ/(ν+d_i−2)·C`` (δ = 0 at ``x = m_k^i``, where the
        epistemic covariance vanishes and its log-determinant would be −∞). ``δ`` is a
        dimensionless Mahalanobis distance, so the floor is scale-free; the conditional weights use
        the unfloored δ. Below the floor the bound is constant in x (zero gradient).
    block_size:
        Queries processed at a time; default (None) chosen from the problem size so that a
        block's per-pair work tensors hold about ``BLOCK_ELEMENTS`` numbers (≈512 queries at
        K = 5 and 300 outputs, fewer for more components or outputs, more where the pair sums
        were merged or compressed). Memory is O(block · K² · G).
    compress:
        Whether to compress each pair's two sums over ``G > 64`` distinct generalised eigenvalues
        (general scales, few inputs) to a few poles, validated to ``1e-12`` relative
        (``_pairs.RationalFit``): a one-off cost per evaluated pair (≈6–12 ms at d = 300, one
        thread) that makes its queries ≈5× cheaper. ``None`` (default): once the bound has been
        asked for ``COMPRESS_AFTER`` queries in all (5,000; the measured break-even is ≈3,000 on
        a model where every pair is evaluated), the call that crosses it included; ``True``: as
        the pairs' terms are built; ``False``: never. Both paths agree to ~1e-12.

    Notes
    -----
    Set-up, queries and their backward pass run on one intra-op thread (their parallel
    regions are too small to pay and stall where another process holds a core; see
    docs/design_choices.md, 'Threads'). Build a bound per model through
    :func:`prepare_epistemic_lower_bound` to share it with the functional calls.

    Raises
    ------
    ValueError
        If some ``ν_k + d_i ≤ 2`` (moment matching the conditional needs df > 2), if ``idx`` is
        invalid or leaves no output dimension, or if a scale block is not positive definite.
    """

    def __init__(
        self,
        mix,
        idx,
        alpha: float = 0.5,
        eps: float = DEFAULT_EPS,
        block_size: int | None = None,
        compress: bool | None = None,
    ) -> None:
        self.alpha = check_alpha(alpha)
        if compress not in (None, True, False):
            raise ValueError(
                f"compress must be None (after COMPRESS_AFTER queries), True or False; got {compress!r}"
            )
        #: None while the compression waits for ``COMPRESS_AFTER`` queries; then True / False
        self._compress, self._auto_compress = compress, compress is None
        self.n_queries = 0  #: queries answered so far (for the automatic compression)
        self.eps = _check_eps(eps)
        self._block_size = None if block_size is None else check_int(block_size, "block_size", 1)
        log_w, df, loc, scale = _mixture_tensors(mix)
        d = loc.shape[-1]
        self.idx = as_index(idx, d, "idx").to(loc.device)
        out = complement_index(self.idx.cpu(), d).to(loc.device)
        if out.numel() == 0:
            raise ValueError(f"idx must leave at least one output dimension; it names all {d}")
        self.d_in, self.d_out = self.idx.numel(), out.numel()
        self.d_query = self.d_in
        self._plane = None
        self._check_df(df)
        self.batch_shape = log_w.shape[:-1]
        with one_thread():  # small LAPACK calls: see torchpromp._threads
            self._setup(log_w, df, loc, scale, out)

    def _check_df(self, df: torch.Tensor) -> None:
        bad = (df + self.d_in <= 2).nonzero()
        if bad.numel():
            where = tuple(int(i) for i in bad[0])
            raise ValueError(
                f"component {where[-1]}"
                + (f" of batch element {where[:-1]}" if len(where) > 1 else "")
                + f" has df {float(df[where]):.6g}: moment matching the conditional needs df + len(idx) > 2 "
                f"(df > {2 - self.d_in} for {self.d_in} conditioned dimension(s))"
            )

    def _setup(self, log_w, df, loc, scale, out) -> None:
        i, o = self.idx, out
        self.tril_in, white, schur, _ = schur_blocks(
            scale, i, o, "mix.scale[idx, idx]", factor=False
        )  # white = L_i⁻¹ S^{io}
        # the Cholesky reads the lower triangle: no symmetrised copy (a strided pass) needed
        tril_c = safe_cholesky(schur, "conditional scale (Schur complement)")
        gain = torch.linalg.solve_triangular(
            self.tril_in.mT, white, upper=True
        ).mT  # S^{oi} S^{ii⁻¹}
        self.loc_in = loc.index_select(-1, i)  # (*B, K, d_i)
        # μ_k(x) = offset_k + G_k (x − centre): the pair sums expand squares in x − centre, so a
        # centre inside the data keeps them free of cancellation when inputs sit far from the origin
        self.centre = self.loc_in.mean(-2)  # (*B, d_i)
        offset = loc.index_select(-1, o) + (
            gain @ (self.centre.unsqueeze(-2) - self.loc_in).unsqueeze(-1)
        ).squeeze(-1)
        self.df_post = df + self.d_in  # ν_k + d_i
        self.log_w = torch.log_softmax(log_w, -1)
        # the input marginal's log density at δ = 0; a query adds −½ (ν + d_i) log1p(δ/ν)
        self.log_norm = student_t_log_density(
            df, torch.zeros_like(df), half_logdet(self.tril_in), self.d_in
        )
        self.df = df
        self.half_logdet_c = half_logdet(tril_c)  # ½ log|C_k|
        K = log_w.shape[-1]
        self.pair_i, self.pair_j = torch.triu_indices(K, K, 1, device=loc.device)
        self._components = (tril_c, gain, offset)  # what a pair's exact terms are built from
        #: pair -> its generalised eigen data (λ, e, F), computed when a query first needs the
        #: pair and shared with the restricted copies (``on_affine_inputs``)
        self._exact: dict[int, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}
        self._affine = None  # (shift, directions) of a restricted copy
        self._terms: tuple = ((), None)  # (pairs, their PairTerms, pair_i, pair_j, positions)
        self._screen = (
            PairScreen(
                schur,
                tril_c,
                self.half_logdet_c,
                offset,
                gain,
                self.pair_i,
                self.pair_j,
                self.alpha,
            )
            if K > 1
            else None
        )

    @property
    def block_size(self) -> int:
        """Queries per block: the ``block_size`` given, else about ``BLOCK_ELEMENTS`` numbers in
        a block's per-pair tensors (exact pairs × values per pair + screened pairs, × queries),
        within [64, 2048]."""
        if self._block_size is not None:
            return self._block_size
        terms = self._terms[1]
        exact = 0 if terms is None else len(self._terms[0]) * (terms.n_values + 8)
        per_query = max(1, math.prod(self.batch_shape) * (exact + 8 * self.pair_i.numel()))
        return min(2048, max(64, BLOCK_ELEMENTS // per_query))

    @property
    def pairs(self) -> PairTerms | None:
        """The exact pair terms of every pair (None for one component), built on first access.

        Queries build them only for the pairs that some query needs (see
        :mod:`torchpromp.entropy._screen`); this property builds all of them, e.g. to inspect
        their merged or compressed sums."""
        return self._pair_terms(tuple(range(self.pair_i.numel())))[1]

    def _pair_data(self, ps: tuple[int, ...]):
        """``(λ, e, F)`` of the pairs ``ps`` stacked on the pair axis: eigenvalues λ of
        ``L_i⁻¹ C_j L_i⁻ᵀ = U Λ Uᵀ`` and the mean difference map
        ``Uᵀ L_i⁻¹ (μ_i(x) − μ_j(x)) = e + F x`` (of ``z`` in a restricted copy)."""
        missing = [p for p in ps if p not in self._exact]
        if missing:
            tril_c, gain, offset = self._components
            sel = torch.tensor(missing, device=self.pair_i.device)
            pi, pj = self.pair_i[sel], self.pair_j[sel]
            tril_i = tril_c.index_select(-3, pi)
            # L_i⁻¹ C_j L_i⁻ᵀ = X Xᵀ with X = L_i⁻¹ L_j: one triangular solve and a product per pair
            half = _tri_solve(tril_i, tril_c.index_select(-3, pj))
            lam, basis = torch.linalg.eigh(half @ half.mT)
            check_positive(
                lam, "generalised eigenvalues of the Schur complements (scales too ill-conditioned)"
            )
            rot = basis.mT
            gain_p = rot @ _tri_solve(tril_i, gain.index_select(-3, pi) - gain.index_select(-3, pj))
            diff = (offset.index_select(-2, pi) - offset.index_select(-2, pj)).unsqueeze(-1)
            e = (rot @ _tri_solve(tril_i, diff)).squeeze(-1)
            for n, p in enumerate(missing):
                self._exact[p] = (lam[..., n, :], e[..., n, :], gain_p[..., n, :, :])
        lam, e, gain_p = (
            torch.stack([self._exact[p][k] for p in ps], dim)
            for k, dim in ((0, -2), (1, -2), (2, -3))
        )
        if self._affine is not None:
            shift, a = self._affine
            e, gain_p = e + (gain_p @ shift).squeeze(-1), gain_p @ a.unsqueeze(-3)
        return lam, e, gain_p

    def _pair_terms(self, ps: tuple[int, ...]) -> tuple:
        """``(ps, PairTerms, pair_i, pair_j, positions)`` of the pairs ``ps`` (sorted), rebuilt
        when ``ps`` changes; ``positions`` index the flattened (K, K) matrix (pairs ij, then ji)."""
        if self._terms[0] != ps or (ps and self._terms[1] is None):
            if not ps:
                self._terms = ((), None)
            else:
                sel = torch.tensor(ps, device=self.pair_i.device)
                pi, pj = self.pair_i[sel], self.pair_j[sel]
                K = self.log_w.shape[-1]
                terms = PairTerms(*self._pair_data(ps), compress=self._compress is True)
                self._terms = (ps, terms, pi, pj, torch.cat([pi * K + pj, pj * K + pi]))
        return self._terms

    def _count(self, n: int) -> None:
        """Add ``n`` queries to the count; compress the pair sums once it reaches ``COMPRESS_AFTER``
        (``compress=None`` only; a failed compression keeps the exact sums and is not retried)."""
        self.n_queries += n
        if self._compress is None and self.n_queries >= COMPRESS_AFTER:
            self._compress = True
            terms = self._terms[1]
            if terms is not None and terms.compressible:  # rebuilt compressed when next used
                self._terms = (self._terms[0], None)

    def on_affine_inputs(self, offset, directions) -> "EpistemicLowerBound":
        r"""The bound along the affine input set ``x = offset + directions @ z``, as a bound of ``z``.

        Equal to ``self(offset + z @ directions.T)`` (to rounding), but a query costs O(K q²) for
        the Mahalanobis distances and O(K² G q²) for the pairs instead of O(K d_i²) and
        O(K² d_o d_i): ``δ_k`` is a quadratic and every mean an affine function of ``z``, whose
        coefficients are computed here once. This is Alg 2's search in the PCA plane of the
        robot weights (``d_i = 7 M``, ``q = 2``).

        Parameters
        ----------
        offset: (d_i,) or (*B, d_i)
            A point of the input set.
        directions: (d_i, q) or (*B, d_i, q)
            Its directions (any rank; ``q <= 4`` takes the quadratic pair path).

        Returns
        -------
        EpistemicLowerBound
            A bound whose queries are ``z (..., q)``; this one is unchanged.
        """
        if self._plane is not None:
            raise ValueError(
                "this bound is already restricted to an affine input set; restrict the original"
            )
        like = self.loc_in
        b = check_finite(
            as_float_tensor(offset, "offset", dtype=like.dtype, device=like.device, min_dim=1),
            "offset",
        )
        a = check_finite(
            as_float_tensor(
                directions, "directions", dtype=like.dtype, device=like.device, min_dim=2
            ),
            "directions",
        )
        check_last_dim(b, self.d_in, "offset", "number of conditioned dimensions len(idx)")
        if a.shape[-2] != self.d_in or a.shape[-1] < 1:
            raise ValueError(
                f"directions must be (..., {self.d_in}, q) with q >= 1 (one column per direction); "
                f"got shape {tuple(a.shape)}"
            )
        b = b.expand(*self.batch_shape, self.d_in)
        a = a.expand(*self.batch_shape, *a.shape[-2:])
        with one_thread():
            return self._restricted(b, a)

    def _restricted(self, b: torch.Tensor, a: torch.Tensor) -> "EpistemicLowerBound":
        """The restricted copy for checked ``b (*B, d_i)``, ``a (*B, d_i, q)``."""
        # δ_k(z) = ‖L_k⁻¹(b − m_k) + L_k⁻¹ A z‖² = c_k + ‖Qᵀ L_k⁻¹(b − m_k) + T z‖²  with  L_k⁻¹ A = Q T
        white_b = _tri_solve(
            self.tril_in, (b.unsqueeze(-2) - self.loc_in).unsqueeze(-1)
        )  # (*B, K, d_i, 1)
        q_factor, t_factor = torch.linalg.qr(
            _tri_solve(self.tril_in, a.unsqueeze(-3))
        )  # (*B, K, d_i, q), (…, q, q)
        projected = q_factor.mT @ white_b  # (*B, K, q, 1)
        rest = (white_b - q_factor @ projected).squeeze(-1).pow(2).sum(-1)  # (*B, K)
        # pairs: y = e + F (x − centre) = e + F (b + A z_c − centre) + F A (z − z_c), z_c the input
        # means' least-squares point in the plane (keeps the pair sums free of cancellation)
        z_centre = torch.linalg.lstsq(a, (self.centre - b).unsqueeze(-1)).solution.squeeze(
            -1
        )  # (*B, q)
        shift = b + (a @ z_centre.unsqueeze(-1)).squeeze(-1) - self.centre  # (*B, d_i)
        restricted = copy.copy(self)  # shares the pairs' eigen data (self._exact)
        restricted.d_query, restricted.centre = a.shape[-1], z_centre
        restricted._plane = (rest, projected.squeeze(-1), t_factor)
        restricted._affine = (shift.unsqueeze(-2).unsqueeze(-1), a)
        restricted._screen = self._screen and self._screen.restricted(shift, a)
        restricted._terms = ((), None)
        restricted._compress, restricted.n_queries = (
            (None if self._auto_compress else self._compress),
            0,
        )
        return restricted

    def _delta(self, xt: torch.Tensor, t: torch.Tensor | None = None) -> torch.Tensor:
        """Mahalanobis distances ``δ_k`` of queries ``xt (*B, d_q, N)`` to the input means
        -> (*B, K, N); with a query scale ``t (*B, 1, N)`` the queries are ``t x`` and the
        result is ``t² δ_k``."""
        if self._plane is None:
            loc = self.loc_in.unsqueeze(-1)
            if t is not None:
                loc = loc * t.unsqueeze(-3)
            resid = xt.unsqueeze(-3) - loc  # (*B, K, d_i, N)
            return _tri_solve(self.tril_in, resid).pow(2).sum(-2)
        rest, projected, t_factor = self._plane
        rest, projected = rest.unsqueeze(-1), projected.unsqueeze(-1)
        if t is not None:
            rest, projected = rest * t.square(), projected * t.unsqueeze(-3)
        return rest + (projected + t_factor @ xt.unsqueeze(-3)).pow(2).sum(-2)

    def _block(self, xt: torch.Tensor) -> torch.Tensor:
        """Bound for one block of queries laid out as ``xt (*B, d_q, N)`` -> (*B, N)."""
        # queries beyond 2^64 are scaled by t = 2^-k (exact), so no square overflows: δ, the means'
        # differences and the scales a_k all grow as x², the Chernoff quadratic terms stay finite
        k = scale_exponent(xt, -2).unsqueeze(-2)  # (*B, 1, N)
        t = torch.ldexp(torch.ones_like(xt[..., :1, :]), -k) if bool((k > 0).any()) else None
        if t is not None:
            xt = xt * t
        delta = self._delta(xt, t)  # (*B, K, N)
        log_delta = delta.clamp_min(torch.finfo(delta.dtype).tiny).log()  # finite, safe grad
        if t is not None:
            log_delta = log_delta + (2.0 * math.log(2.0)) * k.to(delta.dtype)
        if t is not None:
            delta = exp_or_inf(log_delta)  # may be inf
        df, df_post = self.df.unsqueeze(-1), self.df_post.unsqueeze(-1)
        log_pi = torch.log_softmax(
            self.log_w.unsqueeze(-1)
            + self.log_norm.unsqueeze(-1)
            - 0.5 * df_post * log1p_ratio(delta, log_delta, df),
            -2,
        )
        log_a = log_delta.clamp_min(math.log(self.eps)) - torch.log(df_post - 2.0)  # Σ_k = a_k C_k
        entropy = 0.5 * self.d_out * (LOG_2PI_E + log_a) + self.half_logdet_c.unsqueeze(-1)
        centre = self.centre.unsqueeze(-1)
        xc = xt - (centre if t is None else centre * t)
        K = self.log_w.shape[-1]
        # pair terms the screen cannot rule out get their exact values, the others SKIPPED
        # (they move the bound by at most 2⁻⁵² in all, see torchpromp.entropy._screen)
        ps = self._needed_pairs(xc, log_a, log_pi, t)
        if not ps:  # Σ_i π_i (H_i − log π_i), as kolchinsky_tracey gives it (a zero weight adds 0)
            finite_log_pi = log_pi.clamp_min(torch.finfo(log_pi.dtype).min)
            return (log_pi.exp() * (entropy - finite_log_pi)).sum(-2)
        flat = torch.full(
            (*log_pi.shape[:-2], K * K, xt.shape[-1]), SKIPPED, dtype=xt.dtype, device=xt.device
        )
        flat[..., :: K + 1, :] = 0.0
        _, terms, pi, pj, position = self._pair_terms(ps)
        log_ai = log_a.index_select(-2, pi)  # (*B, P, N)
        log_r = log_a.index_select(-2, pj) - log_ai
        if t is not None:
            log_ai = log_ai - (2.0 * math.log(2.0)) * k.to(delta.dtype)  # that of t² a_i
        betas = (self.alpha,) if self.alpha == 0.5 else (self.alpha, 1.0 - self.alpha)
        size = self.block_size  # a block sized before these terms were built is split
        parts = [
            [
                terms.chernoff(
                    xc[..., n : n + size],
                    log_ai[..., n : n + size],
                    log_r[..., n : n + size],
                    self.alpha,
                    beta,  # C_α(p_i, p_j), then C_α(p_j, p_i)
                    None if t is None else t[..., n : n + size],
                )
                for n in range(0, xt.shape[-1], size)
            ]
            for beta in betas
        ]
        c_ij, c_ji = (torch.cat(parts[min(b, len(betas) - 1)], -1) for b in (0, 1))
        flat = flat.index_copy(-2, position, torch.cat([c_ij, c_ji], -2))
        return kolchinsky_tracey(log_pi, entropy, flat.unflatten(-2, (K, K)), dim=-2)

    def _needed_pairs(self, xc, log_a, log_pi, t) -> tuple[int, ...]:
        """The pairs to evaluate exactly for this block: those built already plus those with a
        term the screen cannot rule out (every pair for scaled, i.e. huge, queries)."""
        P = self.pair_i.numel()
        if t is not None:
            return tuple(range(P))
        if P == 0:
            return ()
        with torch.no_grad():
            need = self._screen.needed(xc, log_a, log_pi)
        if not bool(need.any()):
            return ()
        built = self._terms[0]
        wanted = set(need.nonzero().flatten().tolist())
        return built if wanted <= set(built) else tuple(sorted(wanted | set(built)))

    def __call__(self, x) -> torch.Tensor:
        """Bound at queries ``x (..., d_i)`` (``(..., q)`` after ``on_affine_inputs``; ``...``
        broadcasts with the mixture's batch) -> (...)."""
        x = as_float_tensor(x, "x", dtype=self.loc_in.dtype, device=self.loc_in.device, min_dim=1)
        check_finite(x, "x")
        what = (
            "number of conditioned dimensions len(idx)"
            if self._plane is None
            else "number of directions q"
        )
        check_last_dim(x, self.d_query, "x", what)
        shape = broadcast_shapes(x.shape[:-1], self.batch_shape)
        flat = x.expand(*shape, self.d_query).reshape(-1, *self.batch_shape, self.d_query)
        if flat.shape[0] == 0:
            return torch.empty(shape, dtype=x.dtype, device=x.device)
        with one_thread():
            self._count(flat.shape[0])
        if torch.is_grad_enabled() and flat.requires_grad:
            return _OneThreadGradient.apply(flat, self._evaluate).reshape(shape)
        return self._evaluate(flat).reshape(shape)

    def _evaluate(self, flat: torch.Tensor) -> torch.Tensor:
        """Bound at ``flat (N, *B, d_q)`` -> (N, *B), block by block on one thread (a block's ops
        are too small for parallel regions to pay on a busy machine)."""
        with one_thread():
            out, start = [], 0
            while start < flat.shape[0]:  # the size follows the pair terms built so far
                size = self.block_size
                out.append(self._block(flat[start : start + size].movedim(0, -1)).movedim(-1, 0))
                start += size
            return torch.cat(out)


class _OneThreadGradient(torch.autograd.Function):
    """``fn(x)`` whose backward pass runs on one intra-op thread, as its forward pass does.

    The forward pass records ``fn``'s graph on a detached ``x`` and the backward pass
    differentiates it inside :func:`~torchpromp._threads.one_thread` (the autograd engine would
    run those small ops with the caller's threads). With ``create_graph`` (higher derivatives)
    ``fn`` is recomputed from ``x`` itself, so the gradient stays differentiable.
    """

    @staticmethod
    def forward(ctx, x, fn):
        inner = x.detach().requires_grad_()
        with torch.enable_grad():
            out = fn(inner)
        ctx.fn, ctx.inner, ctx.out = fn, inner, out
        ctx.save_for_backward(x)
        return out.detach()

    @staticmethod
    def backward(ctx, grad):
        if torch.is_grad_enabled():  # create_graph: a differentiable recomputation from x
            (x,) = ctx.saved_tensors
            with torch.enable_grad():
                out = ctx.fn(x)
            return torch.autograd.grad(
                out, x, grad, create_graph=True, allow_unused=True, materialize_grads=True
            )[0], None
        with one_thread():  # retain_graph: a caller's retained outer graph can run this again
            return torch.autograd.grad(
                ctx.out,
                ctx.inner,
                grad,
                retain_graph=True,
                allow_unused=True,
                materialize_grads=True,
            )[0], None


#: Prepared bounds per mixture (weak keys: an entry goes with its mixture), then per
#: ``(idx, alpha, eps)``: ``(stamp, bound)``, the stamp holding the storage, in-place version
#: counter, shape, dtype and device of each tensor the bound read from the mixture.
_PREPARED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def prepare_epistemic_lower_bound(
    mix, idx, alpha: float = 0.5, eps: float = DEFAULT_EPS
) -> EpistemicLowerBound:
    """The :class:`EpistemicLowerBound` of ``mix`` and ``idx``, built once and cached with the mixture.

    The cache is keyed on the mixture object (weakly: the entry is freed with the mixture) and on
    ``(idx in the order given, alpha, eps)``. An entry is rebuilt when a tensor the bound reads
    (``mix.log_weights`` or ``weights``, ``df``, ``loc``, ``scale`` or ``scale_tril``) has been
    replaced or changed in place since (its storage or torch's version counter moved); a new or
    ``.to()``-moved mixture, another index set, ``alpha`` or ``eps`` gets its own entry. Every
    functional call and the acquisitions in :mod:`torchpromp.active` share these entries, so
    the per-model set-up (≈20–60 ms on a K = 5, d = 300 model, one thread), the pairs'
    eigendecompositions (when first needed) and the pole compression (after ``COMPRESS_AFTER``
    queries in all) are paid once per model. A mixture that
    cannot be weakly referenced is prepared on every call.

    Parameters
    ----------
    mix, idx, alpha, eps:
        As for :class:`EpistemicLowerBound` (default block size and compression).

    Returns
    -------
    EpistemicLowerBound
        The shared bound (do not restrict or mutate it expecting a private copy:
        :meth:`EpistemicLowerBound.on_affine_inputs` returns a new one and leaves it unchanged).
    """
    sources = _mixture_sources(mix)
    try:  # the index as given (validated when the bound is built): a hit costs no index checks
        idx = tuple(idx.tolist() if isinstance(idx, torch.Tensor) else idx)
        key = (idx, check_alpha(alpha), _check_eps(eps))
        hash(key)
        entries = _PREPARED.setdefault(mix, {})
    except (
        TypeError
    ):  # an index that is no sequence of integers, or a mixture not weak-referenceable
        return EpistemicLowerBound(mix, idx, alpha, eps)
    # inference tensors keep no version counter (they can only change inside inference mode)
    stamp = tuple(
        (t.data_ptr(), None if t.is_inference() else t._version, tuple(t.shape), t.dtype, t.device)
        for t in sources
    )
    cached = entries.get(key)
    if cached is None or cached[0] != stamp:
        cached = entries[key] = (stamp, EpistemicLowerBound(mix, idx, alpha, eps))
    return cached[1]


def epistemic_lower_bound(
    mix, idx, x, alpha: float = 0.5, eps: float = DEFAULT_EPS
) -> torch.Tensor:
    """``prepare_epistemic_lower_bound(mix, idx, alpha, eps)(x)``: x (..., len(idx)) -> (...).

    The per-model set-up is cached with ``mix`` (see :func:`prepare_epistemic_lower_bound` for
    when it is rebuilt), so repeated calls on the same mixture cost only their queries; the pair
    sums of a general model are compressed once ``COMPRESS_AFTER`` queries have been asked for.
    Differentiable in ``x`` only (the mixture's tensors are detached).
    """
    return prepare_epistemic_lower_bound(mix, idx, alpha, eps)(x)


def naive_epistemic_lower_bound(
    mix, idx, x, alpha: float = 0.5, eps: float = DEFAULT_EPS
) -> torch.Tensor:
    """Reference path: ``lower_bound(mix.condition(idx, x, "epistemic", eps).moment_match(), alpha)``.

    One Cholesky per query, pair and component; O(K² d_o³) per query and memory
    O(batch · K² · d_o²). The slow reference the fast path is tested against; differentiable in
    every input, the mixture's parameters included.
    """
    return lower_bound(mix.condition(idx, x, part="epistemic", eps=eps).moment_match(), alpha)
