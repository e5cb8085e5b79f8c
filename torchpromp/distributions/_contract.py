"""The ``torch.distributions`` contract shared by the package's distributions: validation that
follows torch's global default, value and sample-shape checks, infinite values, ``.to()``."""

from __future__ import annotations

import numbers

import torch
from torch.distributions import Distribution

from .._shapes import broadcast_shapes
from .._validation import as_float_tensor


def resolve_validate(validate_args: bool | None) -> bool:
    """``validate_args``, or torch's global default when None
    (``torch.distributions.Distribution.set_default_validate_args``)."""
    if validate_args is None:
        return bool(Distribution._validate_args)
    if not isinstance(validate_args, bool):
        raise TypeError(f"validate_args must be True, False or None; got {validate_args!r}")
    return validate_args


def check_df(df: torch.Tensor, name: str = "df") -> None:
    """Degrees of freedom: positive and finite. ``df = inf`` (the Gaussian limit) is rejected."""
    if torch.isnan(df).any() or (df <= 0).any():
        raise ValueError(
            f"{name} must be > 0 (degrees of freedom); got minimum {float(df.min()):.6g}"
        )
    if torch.isinf(df).any():
        raise ValueError(
            f"{name} must be finite: df = inf (the Gaussian limit) is not accepted; use "
            "GaussianMixture or torch.distributions.MultivariateNormal for it (any "
            "finite df, up to 1e300 and beyond, is evaluated exactly)"
        )


def check_sample_shape(sample_shape) -> torch.Size:
    """``sample_shape`` as a ``torch.Size`` of non-negative integers, else a ValueError."""
    if isinstance(sample_shape, numbers.Integral) and not isinstance(sample_shape, bool):
        sample_shape = (sample_shape,)
    try:
        shape = torch.Size(sample_shape)
    except TypeError as exc:
        raise ValueError(
            f"sample_shape must be a tuple of non-negative integers; got {sample_shape!r}"
        ) from exc
    if any(n < 0 for n in shape):
        raise ValueError(
            f"sample_shape must be a tuple of non-negative integers; got {tuple(shape)}"
        )
    return shape


def check_value(dist: Distribution, value, like: torch.Tensor) -> torch.Tensor:
    """``value`` as a tensor of ``like``'s dtype/device whose shape broadcasts with
    ``batch_shape + event_shape`` (ValueError otherwise); with validation on, also inside the
    support (no NaN), as torch checks it."""
    value = as_float_tensor(value, "value", dtype=like.dtype, device=like.device, min_dim=1)
    d = dist.event_shape[0]
    if value.shape[-1] != d:
        raise ValueError(
            f"value must have trailing dimension {d} (the event size); "
            f"got shape {tuple(value.shape)}"
        )
    try:
        broadcast_shapes(value.shape[:-1], dist.batch_shape)
    except RuntimeError as exc:
        raise ValueError(
            f"value of shape {tuple(value.shape)} does not broadcast with batch_shape + "
            f"event_shape = {tuple(dist.batch_shape) + (d,)}"
        ) from exc
    if dist._validate_args and value.numel():  # torch's support check fails on empty values
        dist._validate_sample(value)
    return value


def split_infinite(value: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
    """``(value with ±inf rows set to 0, mask (...) of those rows)``; mask None when there are none.
    A row holding an infinite entry (and no NaN) has density 0, log density −inf."""
    inf = torch.isinf(value)
    if not bool(inf.any()):
        return value, None
    rows = inf.any(-1) & ~torch.isnan(value).any(-1)
    return torch.where(rows.unsqueeze(-1), 0.0, value), rows


def parse_to(*args, **kwargs) -> tuple[torch.device | None, torch.dtype | None]:
    """``(device, dtype)`` of a ``.to(...)`` call (as ``torch.Tensor.to`` takes them); a CUDA (or
    other accelerator) device that is not available is a clear ValueError."""
    device, dtype, _, _ = torch._C._nn._parse_to(*args, **kwargs)
    if dtype is not None and not dtype.is_floating_point:
        raise ValueError(
            f"dtype must be a floating-point dtype (float64 is the default); got {dtype}"
        )
    if device is not None and device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"device={str(device)!r} was asked for but CUDA is not available here "
            "(torch.cuda.is_available() is False); use device='cpu'"
        )
    return device, dtype
