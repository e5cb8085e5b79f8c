"""BoTorch's ``optimize_acqf`` (multi-start L-BFGS-B) on the objective wrapped as an acquisition
function. BoTorch is imported only when this method runs."""

from __future__ import annotations

import warnings

import torch

from .base import TrackedObjective, box_corners, corners_enabled, register_method

__all__ = ["botorch_optimize"]


def _acquisition(objective: TrackedObjective):
    """A model-free BoTorch ``AcquisitionFunction`` whose ``forward(X (b, 1, q)) -> (b,)``."""
    from botorch.acquisition import AcquisitionFunction
    from botorch.utils.transforms import t_batch_mode_transform

    class ObjectiveAcquisition(AcquisitionFunction):
        def __init__(self) -> None:
            super().__init__(model=None)

        @t_batch_mode_transform(expected_q=1)
        def forward(self, X: torch.Tensor) -> torch.Tensor:  # noqa: N803 - BoTorch's name
            # shape b, not b x 1: BoTorch 0.18 fails later on the latter
            # (docs/design_choices.md#engineering)
            return objective(X.squeeze(-2))

    return ObjectiveAcquisition()


@register_method("botorch")
def botorch_optimize(
    objective: TrackedObjective,
    bounds: torch.Tensor,
    *,
    seed: int,
    num_restarts: int = 8,
    raw_samples: int = 256,
    maxiter: int = 200,
    corners: bool | None = None,
) -> None:
    """``botorch.optim.optimize_acqf`` with ``q = 1``.

    Parameters
    ----------
    num_restarts, raw_samples:
        ``optimize_acqf``'s multi-start settings.
    maxiter:
        L-BFGS-B iterations per joint restart run.
    corners:
        Also evaluate the ``2^q`` box corners; default when ``q <= 4``.

    Notes
    -----
    The global torch RNG is seeded with ``seed`` inside a ``fork_rng`` block (BoTorch draws its
    raw samples from it), so the caller's random state is left untouched.
    """
    try:
        from botorch.exceptions.warnings import OptimizationWarning
        from botorch.optim import optimize_acqf
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("method 'botorch' needs botorch: pip install 'torchpromp[bo]'") from exc
    if int(num_restarts) < 1 or int(raw_samples) < int(num_restarts):
        raise ValueError(
            f"need 1 <= num_restarts <= raw_samples; got {num_restarts}, {raw_samples}"
        )
    devices = [bounds.device] if bounds.device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices), warnings.catch_warnings():
        # a restart that stops at maxiter is normal here: the tracker keeps the best point anyway
        warnings.simplefilter("ignore", OptimizationWarning)
        torch.manual_seed(seed)
        optimize_acqf(
            _acquisition(objective),
            bounds=bounds,
            q=1,
            num_restarts=int(num_restarts),
            raw_samples=int(raw_samples),
            options={"maxiter": int(maxiter)},
        )
    if corners_enabled(corners, bounds.shape[1]):
        objective.evaluate(box_corners(bounds))
