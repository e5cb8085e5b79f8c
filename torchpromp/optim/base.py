"""Shared machinery of the acquisition optimisers: box validation, evaluation tracking, result type,
and the registry through which a method plugs into :func:`maximize`.

Every method maximises the same objective ``f: (n, q) -> (n,)`` over a box ``bounds (2, q)``
(row 0 lower, row 1 upper). Methods never return a candidate themselves: every point they look at
goes through a :class:`TrackedObjective`, which counts evaluations, records the best value against
the number of evaluations and keeps the best point seen. The result is therefore always a point
that was actually evaluated, and its value is exactly ``f`` there.
"""

from __future__ import annotations

import inspect
import itertools
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator, NamedTuple, Protocol

import torch
from torch.quasirandom import SobolEngine

from .._validation import check_box, check_device, check_int

__all__ = [
    "OptimizationResult",
    "History",
    "TrackedObjective",
    "validate_bounds",
    "box_corners",
    "register_method",
    "available_methods",
    "maximize",
    "check_stopping",
    "sobol_starts",
    "trailing_starts",
    "unit_value_and_grad",
]

Objective = Callable[[torch.Tensor], torch.Tensor]

#: Largest dimension ``q`` for which the ``2^q`` box corners are evaluated by default.
MAX_CORNER_DIM = 4


class History(NamedTuple):
    """Best value found against the evaluation count, one entry per call of the objective.

    Attributes
    ----------
    evaluations: (m,) int64
        Cumulative number of evaluated points after each call.
    values: (m,) float64
        Best objective value seen so far (``-inf`` until a finite value was seen).
    seconds: (m,) float64
        Wall time since the optimiser started.
    """

    evaluations: torch.Tensor
    values: torch.Tensor
    seconds: torch.Tensor


@dataclass(frozen=True, eq=False)
class OptimizationResult:
    """Best point found by an acquisition optimiser.

    Unpacks as ``x_best, f_best = result``.

    Attributes
    ----------
    x: (q,)
        The best evaluated point, inside the box.
    value:
        ``f(x)`` as a Python float.
    n_evaluations:
        Total number of points at which ``f`` was evaluated (gradient evaluations included).
    history:
        :class:`History` of the best value against the evaluation count.
    method:
        Name of the method that produced the result.
    """

    x: torch.Tensor
    value: float
    n_evaluations: int
    history: History
    method: str

    def __repr__(self) -> str:
        return (
            f"OptimizationResult(method={self.method!r}, x={self.x.tolist()}, "
            f"value={self.value!r}, n_evaluations={self.n_evaluations})"
        )

    def __iter__(self) -> Iterator[Any]:
        return iter((self.x, self.value))

    def __len__(self) -> int:
        return 2

    def __getitem__(self, index: int) -> Any:
        return (self.x, self.value)[index]


def validate_bounds(bounds: Any) -> torch.Tensor:
    """Check a box and return it as a float64 ``(2, q)`` tensor (row 0 lower, row 1 upper).

    A ``(q, 2)`` table of ``(lower, upper)`` pairs is rejected with a hint to transpose it. For
    ``q = 2`` the two layouts have the same shape; the ``(2, q)`` reading is the one used, and a
    pairs table is caught only when that reading gives ``lower >= upper`` (e.g.
    ``sim.GOAL_SPACE``; pass ``torch.tensor(GOAL_SPACE).T``).

    Raises
    ------
    ValueError
        If the shape is not ``(2, q)`` with ``q >= 1``, an entry is not finite, or
        ``lower >= upper`` in some dimension; if the box would live on a device that does not
        exist here (``cuda`` without CUDA: a list under ``torch.set_default_device("cuda")``) or
        holds no values (``meta``).
    """
    if isinstance(bounds, torch.Tensor):
        device = bounds.device
    else:  # a list or array becomes a tensor on torch's default device
        try:
            device = torch.get_default_device()
        except (AssertionError, RuntimeError):  # torch: "Torch not compiled with CUDA enabled"
            raise ValueError(
                "bounds would be a tensor on torch's default device, a CUDA device, but "
                "torch.cuda.is_available() is False (no GPU, or a CPU-only torch build); "
                "torch.set_default_device('cpu') or pass bounds as a cpu tensor"
            ) from None
    check_device(device, "the device of bounds")
    if device.type == "meta":
        raise ValueError("bounds must hold values: a cpu or cuda tensor, not a meta tensor")
    return check_box(bounds, "bounds", torch.float64)


def box_corners(bounds: torch.Tensor) -> torch.Tensor:
    """All ``2^q`` corners of a validated box ``(2, q)``, as a ``(2^q, q)`` tensor."""
    q = bounds.shape[1]
    choice = torch.tensor(list(itertools.product((0, 1), repeat=q)), device=bounds.device)
    return bounds.gather(0, choice)


def corners_enabled(corners: bool | None, q: int) -> bool:
    """Resolve a ``corners`` option: ``None`` means "when ``q <= MAX_CORNER_DIM``"."""
    return q <= MAX_CORNER_DIM if corners is None else bool(corners)


def sobol_starts(
    objective: TrackedObjective,
    bounds: torch.Tensor,
    seed: int,
    raw_samples: int,
    num_restarts: int,
    corners: bool | None,
) -> torch.Tensor:
    """Starts of a multi-start local method, in unit-cube coordinates ``(k, q)``.

    ``raw_samples`` points of a scrambled Sobol sequence (seeded), plus the ``2^q`` box corners
    where :func:`corners_enabled`, are evaluated in one batch; the best ``num_restarts`` of them
    are returned, best first.
    """
    for name, value in (("raw_samples", raw_samples), ("num_restarts", num_restarts)):
        if int(value) < 1:
            raise ValueError(f"{name} must be >= 1; got {value}")
    q = bounds.shape[1]
    pool = SobolEngine(q, scramble=True, seed=seed).draw(int(raw_samples), dtype=torch.float64)
    pool = pool.to(bounds.device)
    if corners_enabled(corners, q):
        unit = torch.stack([torch.zeros_like(bounds[0]), torch.ones_like(bounds[0])])
        pool = torch.cat([pool, box_corners(unit)])
    values = objective.evaluate(torch.lerp(bounds[0], bounds[1], pool))
    return pool[values.topk(min(int(num_restarts), pool.shape[0])).indices]


def check_stopping(max_iter: int, xtol: float, ftol: float) -> None:
    """Raise ``ValueError`` unless ``max_iter >= 0``, ``xtol > 0`` and ``ftol >= 0`` (the local
    methods' stopping options)."""
    if int(max_iter) < 0 or not xtol > 0 or not ftol >= 0:
        raise ValueError(f"need max_iter >= 0, xtol > 0, ftol >= 0; got {max_iter}, {xtol}, {ftol}")


def trailing_starts(
    values: torch.Tensor, gains: torch.Tensor, iterations_left: int
) -> torch.Tensor:
    """Starts that cannot catch up with the best one at their current rate of ascent.

    Parameters
    ----------
    values: (k,)
        Current value of every start.
    gains: (k, m)
        Each start's last ``m`` accepted gains (``inf`` where not yet seen).
    iterations_left:
        Iterations the method has left.

    Returns
    -------
    torch.Tensor: (k,) bool
        True where the value plus the fastest recent gain, kept up for every iteration left,
        stays below the best value.
    """
    pace = gains.amax(-1).clamp_min(0.0)
    return values + iterations_left * pace < values.max()


def unit_value_and_grad(
    objective: TrackedObjective, bounds: torch.Tensor, u: torch.Tensor, method: str
) -> tuple[torch.Tensor, torch.Tensor]:
    """``f`` and its gradient with respect to unit-cube coordinates ``u (n, q)`` -> ``(n,), (n, q)``.

    Non-finite gradient entries (``f = -inf`` regions) become 0. ``method`` names the caller in
    the error for an objective without an autograd graph.
    """
    u = u.detach().requires_grad_(True)
    with torch.enable_grad():
        value = objective(torch.lerp(bounds[0], bounds[1], u))
        if not value.requires_grad:
            raise TypeError(
                f"method {method!r} needs f to be differentiable in torch (its output "
                "has no autograd graph); use method='tpe' or 'random' otherwise"
            )
        (grad,) = torch.autograd.grad(value.sum(), u, allow_unused=True)
    grad = (
        torch.zeros_like(u)
        if grad is None
        else torch.nan_to_num(grad, nan=0.0, posinf=0.0, neginf=0.0)
    )
    return value.detach(), grad


class TrackedObjective:
    """Wrap ``f`` so that every evaluation is checked, counted and remembered.

    Calling it with ``x (n, q)`` returns ``f(x) (n,)`` unchanged (gradients flow), after checking
    the shape and that no value is NaN or ``+inf``; ``-inf`` is allowed and ranks last.

    Parameters
    ----------
    f:
        The objective, ``(n, q) -> (n,)``.
    bounds: (2, q)
        The validated box (only its ``q``, dtype and device are used here).
    """

    def __init__(self, f: Objective, bounds: torch.Tensor) -> None:
        if not callable(f):
            raise TypeError(f"f must be callable (n, q) -> (n,); got {type(f).__name__}")
        self.f = f
        self.bounds = bounds
        self.n_evaluations = 0
        self.best_x: torch.Tensor | None = None
        self.best_value = -float("inf")
        self._evaluations: list[int] = []
        self._values: list[float] = []
        self._seconds: list[float] = []
        self._start = time.perf_counter()

    @property
    def q(self) -> int:
        return self.bounds.shape[1]

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 2 or x.shape[1] != self.q:
            raise ValueError(f"objective input must have shape (n, {self.q}); got {tuple(x.shape)}")
        values = self.f(x)
        if not isinstance(values, torch.Tensor):
            raise TypeError(
                f"f must return a torch.Tensor of shape (n,); got {type(values).__name__}"
            )
        if values.shape != (x.shape[0],):
            raise ValueError(
                f"f must map (n, q) -> (n,); for input {tuple(x.shape)} it returned shape "
                f"{tuple(values.shape)}"
            )
        if not bool((values < float("inf")).all()):  # NaN and +inf both fail the comparison
            raise ValueError(
                "f returned NaN or +inf; the objective must be finite (or -inf) in the box"
            )
        self._record(x.detach(), values.detach())
        return values

    def _record(self, x: torch.Tensor, values: torch.Tensor) -> None:
        self.n_evaluations += x.shape[0]
        if values.numel():
            best = int(values.argmax())
            if float(values[best]) > self.best_value or self.best_x is None:
                self.best_value = float(values[best])
                self.best_x = x[best].clone()
        self._evaluations.append(self.n_evaluations)
        self._values.append(self.best_value)
        self._seconds.append(time.perf_counter() - self._start)

    def evaluate(self, x: torch.Tensor, *, grad: bool = False) -> torch.Tensor:
        """Evaluate at ``x (n, q)``, without building a graph unless ``grad`` is true."""
        with torch.set_grad_enabled(grad):
            return self(x)

    def history(self) -> History:
        return History(
            torch.tensor(self._evaluations, dtype=torch.int64),
            torch.tensor(self._values, dtype=torch.float64),
            torch.tensor(self._seconds, dtype=torch.float64),
        )


class Method(Protocol):
    """An optimiser: evaluates ``objective`` inside ``bounds``; the tracker keeps the best point."""

    def __call__(
        self, objective: TrackedObjective, bounds: torch.Tensor, *, seed: int, **options: Any
    ) -> None: ...


_METHODS: dict[str, Method] = {}


def register_method(name: str) -> Callable[[Method], Method]:
    """Decorator that makes an optimiser available as ``maximize(..., method=name)``.

    The decorated function has the signature ``fn(objective, bounds, *, seed, **options) -> None``
    and must evaluate only points inside ``bounds`` and only through ``objective``.
    """

    def decorator(fn: Method) -> Method:
        _METHODS[name] = fn
        return fn

    return decorator


def available_methods() -> tuple[str, ...]:
    """Names accepted by ``maximize(method=...)``."""
    return tuple(_METHODS)


def _check_options(name: str, fn: Method, options: dict[str, Any]) -> None:
    params = inspect.signature(fn).parameters
    valid = [
        p
        for p, spec in params.items()
        if spec.kind is inspect.Parameter.KEYWORD_ONLY and p != "seed"
    ]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise TypeError(
            f"method {name!r} got unknown option(s) {unknown}; valid options are {valid}"
        )


def maximize(
    f: Objective, bounds: Any, method: str = "newton", seed: int = 0, **options: Any
) -> OptimizationResult:
    """Maximise ``f: (n, q) -> (n,)`` over the box ``bounds (2, q)``.

    Parameters
    ----------
    f:
        Objective mapping a batch of points ``(n, q)`` to values ``(n,)``; it must be
        differentiable in torch for ``"newton"``, ``"gradient"`` and ``"botorch"``. It receives
        float64 tensors on the device of ``bounds``.
    bounds: (2, q)
        Box, row 0 lower and row 1 upper limits (see :func:`validate_bounds`).
    method:
        One of :func:`available_methods`: ``"newton"`` (default, batched multi-start projected
        Newton ascent with finite-difference Hessians; for boxes of a few dimensions),
        ``"gradient"`` (batched multi-start projected gradient ascent; any dimension),
        ``"botorch"`` (``botorch.optim.optimize_acqf``), ``"tpe"`` (hyperopt TPE, 100
        evaluations as in the paper), ``"gp-bo"`` (BoTorch GP + log expected improvement,
        black-box, 100 evaluations), ``"random"`` (uniform random search). Each call of ``f`` in
        ``"newton"`` holds ``2q + 1`` points per start and candidate; above about 8 dimensions
        ``"gradient"`` is the cheaper local method.
    seed:
        Seed of every random choice; the same seed gives the same result.
    **options:
        Method-specific options (see each method's docstring).

    Returns
    -------
    OptimizationResult
        Unpacks as ``x_best (q,), f_best (float)``.

    Examples
    --------
    >>> import torch
    >>> from torchpromp import optim
    >>> f = lambda x: -((x - 0.3) ** 2).sum(-1)
    >>> x_best, f_best = optim.maximize(f, torch.tensor([[0.0, 0.0], [1.0, 1.0]]))
    >>> torch.allclose(x_best, torch.tensor([0.3, 0.3], dtype=torch.float64), atol=1e-4)
    True
    """
    if method not in _METHODS:
        raise ValueError(f"unknown method {method!r}; valid methods are {list(_METHODS)}")
    seed = check_int(seed, "seed")
    box = validate_bounds(bounds)
    fn = _METHODS[method]
    _check_options(method, fn, options)
    objective = TrackedObjective(f, box)
    fn(objective, box, seed=seed, **options)
    if objective.best_x is None:
        # a broken plug-in, not the user's fault
        raise RuntimeError(f"method {method!r} evaluated no point")
    if objective.best_value == -float("inf"):
        raise ValueError("f is -inf at every evaluated point; no maximum can be located")
    return OptimizationResult(
        objective.best_x, objective.best_value, objective.n_evaluations, objective.history(), method
    )
