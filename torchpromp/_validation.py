"""Argument checks shared by every layer.

Each helper raises a ``ValueError`` / ``TypeError`` that names the argument and says what would be
valid, so a user never meets a silent NaN or a Cholesky traceback deep inside the linear algebra.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Collection
from typing import Any

import numpy as np
import torch

DEFAULT_DTYPE = torch.float64


def as_float_tensor(
    value: Any,
    name: str,
    *,
    dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
    min_dim: int = 0,
) -> torch.Tensor:
    """Convert ``value`` to a floating tensor without mutating or aliasing-then-writing it.

    Tensors keep their dtype when it is floating (float64 is the library default for everything
    else: numpy arrays, lists, integer tensors).
    """
    if (
        isinstance(value, torch.Tensor)
        and value.is_floating_point()
        and (dtype is None or value.dtype == dtype)
        and (device is None or value.device == device)
        and value.dim() >= min_dim
    ):
        return value  # already what is asked for: no conversion, no dispatch
    if _is_boolean(value):
        raise TypeError(
            f"{name} must hold numbers, not booleans; got a boolean {type(value).__name__}"
        )
    if device is not None:
        device = check_device(device)
    if isinstance(value, torch.Tensor):
        tensor = value
        if tensor.is_complex():
            raise TypeError(f"{name} must be real; got dtype {tensor.dtype}")
        if not tensor.is_floating_point():
            tensor = tensor.to(dtype or DEFAULT_DTYPE)
    elif isinstance(value, (np.ndarray, list, tuple, float, int, np.floating, np.integer)):
        try:
            tensor = torch.as_tensor(np.asarray(value, dtype=np.float64))
        except (TypeError, ValueError) as exc:
            raise TypeError(
                f"{name} must be a numeric array or tensor; got {type(value).__name__}"
            ) from exc
    else:
        raise TypeError(
            f"{name} must be a tensor, numpy array or sequence of numbers; got {type(value).__name__}"
        )
    if (dtype is not None and tensor.dtype != dtype) or (
        device is not None and tensor.device != device
    ):
        tensor = tensor.to(dtype=dtype or tensor.dtype, device=device or tensor.device)
    if tensor.dim() < min_dim:
        raise ValueError(
            f"{name} must have at least {min_dim} dimension(s); got shape {tuple(tensor.shape)}"
        )
    return tensor


def _is_boolean(value: Any) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, torch.Tensor):
        return value.dtype == torch.bool
    if isinstance(value, np.ndarray):
        return value.dtype == np.bool_
    if isinstance(value, (list, tuple)) and value:
        return all(
            isinstance(v, (bool, np.bool_)) for v in np.asarray(value, dtype=object).reshape(-1)
        )
    return False


def check_real(
    value: Any,
    name: str,
    low: float = -np.inf,
    high: float = np.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``value`` as a finite Python ``float`` within ``[low, high]`` (ends open when asked).

    ``bool`` and non-numbers raise a ``TypeError`` naming ``name``; NaN, infinity and values out
    of range a ``ValueError`` naming it and the valid range.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        if isinstance(value, torch.Tensor) and value.numel() == 1 and value.dtype != torch.bool:
            value = value.item()
        else:
            raise TypeError(f"{name} must be a real number; got {type(value).__name__} {value!r}")
    value = float(value)
    lo_ok = value > low if low_open else value >= low
    hi_ok = value < high if high_open else value <= high
    if not (np.isfinite(value) and lo_ok and hi_ok):
        lo_b, hi_b = ("(" if low_open else "["), (")" if high_open else "]")
        raise ValueError(
            f"{name} must be a finite number in {lo_b}{low:g}, {high:g}{hi_b}; got {value!r}"
        )
    return value


def check_int(value: Any, name: str, minimum: int = 0) -> int:
    """``value`` as a Python ``int`` if it is an integer ``>= minimum``, else a ``ValueError``.

    Any ``numbers.Integral`` (``int``, numpy integers) is accepted; ``bool`` is not, so a stray
    ``True`` is never read as a count of one.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def check_iterations(value: Any, name: str) -> tuple[int, ...]:
    """``value``, a collection of iteration numbers ``>= 1``, as a sorted tuple without repeats.

    A string or a single number is a ``TypeError`` (``"5,10"`` is not the collection ``(5, 10)``).
    """
    if isinstance(value, (str, bytes)) or not isinstance(value, Collection):
        raise TypeError(
            f"{name} must be a collection of iteration numbers, e.g. (5, 10); "
            f"got {type(value).__name__}"
        )
    return tuple(sorted({check_int(it, f"{name} entries", 1) for it in value}))


def check_box(
    bounds: Any, name: str = "bounds", dtype: torch.dtype = DEFAULT_DTYPE
) -> torch.Tensor:
    """A box ``(2, q)`` (row 0 the lower, row 1 the upper corner, ``q >= 1``) as a float tensor copy.

    ``ValueError`` naming ``name`` for another shape, non-finite entries or a lower edge that is not
    strictly below the upper one. A ``(q, 2)`` table of ``(lower, upper)`` pairs gets a hint to
    transpose it; for ``q = 2`` both layouts have the same shape, and a pairs table is caught only
    where the ``(2, q)`` reading gives ``lower >= upper``.
    """
    box = as_float_tensor(bounds, name, dtype=dtype)
    if box.dim() != 2 or box.shape[0] != 2 or box.shape[1] == 0:
        hint = ""
        if box.dim() == 2 and box.shape[1] == 2 and box.shape[0] > 0:
            hint = f"; this looks like a ({box.shape[0]}, 2) table of (lower, upper) pairs: pass {name}.T"
        raise ValueError(
            f"{name} must have shape (2, q): row 0 the lower and row 1 the upper limits, q >= 1; "
            f"got shape {tuple(box.shape)}{hint}"
        )
    check_finite(box, name)
    bad = box[0] >= box[1]
    if bad.any():
        hint = ""
        if box.shape[1] == 2 and bool((box[:, 0] < box[:, 1]).all()):
            hint = f" (it looks like a (2, 2) table of (lower, upper) pairs: pass {name}.T)"
        raise ValueError(
            f"{name} must have lower < upper in every dimension (row 0 lower, row 1 upper); "
            f"violated in dimension(s) {bad.nonzero().flatten().tolist()}: {box.tolist()}{hint}"
        )
    return box.clone()


def check_finite(tensor: torch.Tensor, name: str) -> torch.Tensor:
    """Raise ``ValueError`` if ``tensor`` holds NaN or infinity.

    A finite sum proves every entry finite (NaN and ±inf propagate), at a fraction of the cost of
    ``isfinite(tensor).all()``; only a non-finite sum (a bad entry, or finite entries whose sum
    overflows) looks at the entries one by one.
    """
    if tensor.numel() == 0 or math.isfinite(float(tensor.detach().sum())):
        return tensor
    n_bad = int((~torch.isfinite(tensor)).sum())
    if n_bad:
        raise ValueError(
            f"{name} contains {n_bad} NaN or infinite value(s); all entries must be finite"
        )
    return tensor


def check_last_dim(tensor: torch.Tensor, size: int, name: str, what: str = "event size") -> None:
    if tensor.dim() == 0 or tensor.shape[-1] != size:
        raise ValueError(
            f"{name} must have trailing dimension {size} ({what}); got shape {tuple(tensor.shape)}"
        )


def as_index(idx: Any, size: int, name: str = "idx") -> torch.LongTensor:
    """Validate an index set into ``range(size)``: unique, in range, 1-D; negative indices wrap."""
    if isinstance(idx, (list, tuple, range)) and idx and all(type(j) is int for j in idx):
        # a short Python list of ints (the usual case): checked in Python, one tensor made
        if not all(-size <= j < size for j in idx):
            raise ValueError(
                f"{name} has entries out of range for {size} dimensions: valid are -{size} … "
                f"{size - 1}"
            )
        wrapped = [j + size if j < 0 else j for j in idx]
        if len(set(wrapped)) != len(wrapped):
            raise ValueError(f"{name} has repeated entries; each dimension may appear once")
        return torch.tensor(wrapped, dtype=torch.long)
    if isinstance(idx, torch.Tensor):
        if idx.dtype == torch.bool:
            if idx.shape != (size,):
                raise ValueError(
                    f"{name} as a boolean mask must have shape ({size},); got {tuple(idx.shape)}"
                )
            idx = idx.nonzero().flatten()
        elif idx.is_floating_point():
            raise TypeError(f"{name} must hold integers; got dtype {idx.dtype}")
        index = idx.to(torch.long).flatten().cpu()
    else:
        if isinstance(idx, (bool, np.bool_)):
            raise TypeError(f"{name} must be an integer index or a sequence of them, not a boolean")
        if isinstance(idx, (int, np.integer)):
            idx = [int(idx)]
        try:
            array = np.asarray(list(idx) if not isinstance(idx, (range, np.ndarray)) else idx)
        except TypeError as exc:
            raise TypeError(
                f"{name} must be a sequence of integers; got {type(idx).__name__}"
            ) from exc
        if array.size and not np.issubdtype(array.dtype, np.integer):
            raise TypeError(f"{name} must hold integers; got {array.dtype}")
        index = torch.as_tensor(array.astype(np.int64).reshape(-1))
    if index.numel() == 0:
        raise ValueError(f"{name} must name at least one dimension")
    if (index < -size).any() or (index >= size).any():
        raise ValueError(
            f"{name} has entries out of range for {size} dimensions: valid are -{size} … {size - 1}"
        )
    index = torch.where(index < 0, index + size, index)
    if torch.unique(index).numel() != index.numel():
        raise ValueError(f"{name} has repeated entries; each dimension may appear once")
    return index


def complement_index(idx: torch.Tensor, size: int) -> torch.LongTensor:
    mask = torch.ones(size, dtype=torch.bool)
    mask[idx] = False
    return mask.nonzero().flatten()


#: A Cholesky pivot whose square is below ``CHOLESKY_RTOL`` times its diagonal entry marks the
#: matrix as singular up to round-off (see :func:`safe_cholesky`).
CHOLESKY_RTOL = 1e-13


def cholesky_failed(
    matrix: torch.Tensor, factor: torch.Tensor, info: torch.Tensor, rtol: float = CHOLESKY_RTOL
) -> torch.Tensor:
    """Which of ``torch.linalg.cholesky_ex(matrix) = (factor, info)`` are not to be trusted (...):
    the factorisation failed, or a pivot's square is below ``rtol`` times its diagonal entry.

    One mask for both, so one host sync decides: where the factorisation failed its pivots are
    not trusted, and ``info`` flags the matrix anyway.
    """
    pivots = factor.diagonal(dim1=-2, dim2=-1).square()
    return (pivots <= rtol * matrix.diagonal(dim1=-2, dim2=-1).abs()).any(-1) | (info != 0)


def safe_cholesky(matrix: torch.Tensor, name: str, rtol: float = CHOLESKY_RTOL) -> torch.Tensor:
    """Cholesky factor with a clear error for matrices that are not (numerically) positive definite.

    Besides a failed factorisation, a pivot whose square is below ``rtol`` times the matching
    diagonal entry (the matrix is singular up to round-off, e.g. ``A S Aᵀ`` with a rank-deficient
    ``A``) is rejected: its inverse would be dominated by round-off.
    """
    factor, info = torch.linalg.cholesky_ex(matrix)
    failed = cholesky_failed(matrix, factor, info, rtol)
    if bool(failed.any()):
        raise ValueError(
            f"{name} is not symmetric positive definite (singular or indefinite in "
            f"{int(failed.sum())} of {failed.numel()} matrices); add a small ridge / reg_covar"
        )
    return factor


def check_scale_tril(scale_tril: torch.Tensor, name: str = "scale_tril") -> None:
    """A valid Cholesky factor: square, lower triangular, positive finite diagonal."""
    if scale_tril.dim() < 2 or scale_tril.shape[-1] != scale_tril.shape[-2]:
        raise ValueError(
            f"{name} must be a (..., d, d) matrix; got shape {tuple(scale_tril.shape)}"
        )
    check_finite(scale_tril, name)
    diag = scale_tril.diagonal(dim1=-2, dim2=-1)
    if (diag <= 0).any():
        raise ValueError(
            f"{name} must have a strictly positive diagonal (a Cholesky factor of a positive-definite scale)"
        )
    if not torch.equal(scale_tril, scale_tril.tril()):
        raise ValueError(f"{name} must be lower triangular")


def check_positive(value: torch.Tensor, name: str, strict: bool = True, above: float = 0.0) -> None:
    check_finite(value, name)
    bad = (value <= above) if strict else (value < above)
    if bad.any():
        rel = ">" if strict else ">="
        raise ValueError(f"{name} must be {rel} {above}; got minimum {float(value.min()):.6g}")


def check_probability_vector(
    weights: torch.Tensor, name: str = "weights", atol: float = 1e-6
) -> None:
    check_finite(weights, name)
    if (weights < 0).any():
        raise ValueError(f"{name} must be non-negative")
    total = weights.sum(-1)
    if not torch.allclose(total, torch.ones_like(total), atol=atol):
        raise ValueError(
            f"{name} must sum to one along the last (component) axis; got sums in "
            f"[{float(total.min()):.6g}, {float(total.max()):.6g}]"
        )


def check_device(device: Any, name: str = "device") -> torch.device | None:
    """``device`` as a ``torch.device`` (``None`` stays ``None``), with a clear error where it does not exist.

    ``"cuda"`` without a CUDA build or GPU (and ``"mps"`` without Metal) raises a ``ValueError``
    that says so, instead of torch's assertion deep inside a tensor operation.
    """
    if device is None:
        return None
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(
            f"{name} must be a torch.device or a string such as 'cpu' or 'cuda:0'; got {device!r}"
        ) from exc
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"{name}={device!r} needs CUDA, but torch.cuda.is_available() is False "
                "(no GPU, or a CPU-only torch build); use 'cpu'"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(
                f"{name}={device!r}: only {torch.cuda.device_count()} CUDA device(s) exist"
            )
    elif dev.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(
            f"{name}={device!r} needs Apple's Metal (MPS), which is not available; use 'cpu'"
        )
    return dev


def check_float_dtype(dtype: Any, name: str = "dtype") -> torch.dtype | None:
    """A floating ``torch.dtype`` (``None`` stays ``None``), else a ``TypeError``."""
    if dtype is None:
        return None
    if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
        raise TypeError(
            f"{name} must be a floating torch.dtype such as torch.float64; got {dtype!r}"
        )
    return dtype
