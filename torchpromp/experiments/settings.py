"""Settings of the paper's experiments (docs/experiments.md) and their ``--quick`` sizes."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

from .._validation import check_int, check_iterations

__all__ = ["Settings", "FIGURE_NAMES", "OPTIMIZERS", "settings_for"]

FIGURE_NAMES = ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8")
#: Acquisition maximisers, a static copy of ``torchpromp.optim.available_methods()`` (so the command
#: line starts without importing the optimisers; a test keeps the two equal).
OPTIMIZERS = ("gradient", "newton", "botorch", "tpe", "gp-bo", "random")


@dataclass(frozen=True)
class Settings:
    """Everything that determines an experiment's numbers (all of it is written to ``figN.json``).

    Attributes
    ----------
    figure: ``"fig3"`` … ``"fig8"``.
    strategies: experiment strategies (see ``torchpromp.experiments.world.STRATEGY_NAMES``).
    n_init: numbers of initial random demonstrations (one curve per value).
    n_iterations: learning iterations after the initial fit.
    n_reps: repetitions, each with its own seed ``(seed, rep)``.
    database: ``"full"`` (200 place + 260 throw) or ``"small"``.
    optimizer: acquisition maximiser of ``torchpromp.optim``.
    beta, density: Alg 2 density weight and form (docs/design_choices.md#active-learning).
    alpha: Chernoff exponent of the entropy lower bound.
    p_intrinsic: probability of IM in the random-strategy baseline (paper 0.36).
    task_grid: the task-cost grid is ``task_grid × task_grid`` (paper 5); an interior grid of the
        same size (cells' centres, no box edges) is reported too.
    ee_grid: the expected entropy of eq 20 averages over ``ee_grid × ee_grid`` goals.
    eval_every: the task cost is measured at iteration 0, every ``eval_every``-th iteration and the
        last (1 = every iteration; 5 gives the paper's iterations 5/10/15/20 at a quarter of the
        simulation time).
    n_extra_demos: Fig 5's extra random demonstrations (10 + 20 = 30).
    exclude_used: the database oracle never returns a demonstration twice.
    n_basis: RBFs per dimension (paper 30).
    seed: base seed.
    panels: Fig 3's iterations shown.
    """

    figure: str
    strategies: tuple[str, ...]
    n_init: tuple[int, ...] = (2,)
    n_iterations: int = 20
    n_reps: int = 20
    database: str = "full"
    optimizer: str = "gradient"
    beta: float = 1.0
    density: str = "log"
    alpha: float = 0.5
    p_intrinsic: float = 0.36
    task_grid: int = 5
    ee_grid: int = 10
    eval_every: int = 1
    eval_at: tuple[int, ...] | None = None
    heldout_goals: int = 0
    n_extra_demos: int = 20
    exclude_used: bool = False
    n_basis: int = 30
    seed: int = 0
    panels: tuple[int, ...] = (1, 5, 10, 20)
    quick: bool = False

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def repetition_settings(self, strategy: str) -> dict:
        """What one repetition of ``strategy`` depends on: every setting but the figure's list of
        strategies, curves, repetitions and panels, plus whether it records Fig 3's goal marginals.

        A repetition's checkpoint is keyed on this (folder and identity), so raising ``n_reps``
        reuses the repetitions already made, and figures with equal settings share their curves
        (Fig 8's IL only and Fig 4's active IL; Fig 7 and Fig 8's active choice).
        """
        fields = {
            k: v
            for k, v in self.to_dict().items()
            if k not in ("figure", "strategies", "n_init", "n_reps", "panels", "quick")
        }
        if strategy != "random_demos":
            fields.pop("n_extra_demos")
        fields["record_marginal"] = self.figure == "fig3"
        return fields

    def run_key(self, strategy: str, n_init: int) -> str:
        """Checkpoint folder of one (strategy, n_init) curve: shared by figures with equal settings."""
        fields = self.repetition_settings(strategy)
        digest = hashlib.sha1(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:10]
        return f"{strategy}-n{n_init}-{digest}"


_FULL = {
    "fig3": dict(strategies=("il_active",), n_reps=1, n_init=(2,), n_iterations=20),
    "fig4": dict(strategies=("il_active", "il_random", "il_min_likelihood")),
    "fig5": dict(strategies=("im_active", "random_demos"), n_init=(10,), n_iterations=20),
    "fig6": dict(strategies=("im_active", "im_random"), n_init=(5, 10), n_iterations=20),
    "fig7": dict(strategies=("choice",)),
    "fig8": dict(strategies=("choice", "random_choice", "il_active", "im_active")),
}

_QUICK = {
    "fig3": dict(n_iterations=3, panels=(1, 3), task_grid=3),
    "fig4": dict(n_reps=2, n_iterations=3),
    "fig5": dict(n_reps=2, n_init=(4,), n_iterations=2, n_extra_demos=2),
    "fig6": dict(n_reps=2, n_init=(4,), n_iterations=2),
    "fig7": dict(n_reps=2, n_iterations=3),
    "fig8": dict(n_reps=2, n_iterations=3),
}
_QUICK_COMMON = dict(database="small", task_grid=3, ee_grid=5, quick=True)


def settings_for(figure: str, quick: bool = False, **overrides) -> Settings:
    """The paper's settings of ``figure`` (``quick``: tiny sizes for CI), with ``overrides`` applied."""
    if figure not in _FULL:
        valid = ", ".join(FIGURE_NAMES)
        raise ValueError(
            f"figure must be one of {valid} (fig1/fig2 need no learning runs); got {figure!r}"
        )
    params = dict(_FULL[figure])
    if quick:
        params.update(_QUICK_COMMON, **_QUICK[figure])
    params.update({k: v for k, v in overrides.items() if v is not None})
    from ..optim import available_methods

    if params.get("optimizer", "gradient") not in available_methods():
        raise ValueError(
            f"optimizer must be one of {', '.join(available_methods())}; "
            f"got {params['optimizer']!r}"
        )
    for key, low in (
        ("n_reps", 1),
        ("n_iterations", 0),
        ("task_grid", 1),
        ("ee_grid", 1),
        ("eval_every", 1),
        ("n_extra_demos", 0),
        ("n_basis", 1),
        ("seed", 0),
        ("heldout_goals", 0),
    ):
        if key in params:  # counts and seeds: integers (2.5 repetitions or seed -1 mean nothing)
            params[key] = check_int(params[key], key, low)
    if params.get("eval_at") is not None:
        params["eval_at"] = check_iterations(params["eval_at"], "eval_at")
        if not params["eval_at"]:
            raise ValueError("eval_at must name at least one iteration >= 1, e.g. (5, 10, 15, 20)")
    settings = Settings(figure=figure, **params)
    _check_learning_settings(settings)
    return settings


def _check_learning_settings(settings: Settings) -> None:
    """Reject bad strategies / Alg-2 settings here, not later inside every worker process."""
    from ..active import check_acquisition_options
    from .world import STRATEGY_NAMES

    unknown = [s for s in settings.strategies if s not in STRATEGY_NAMES]
    if unknown:
        raise ValueError(
            f"strategies must be among {', '.join(STRATEGY_NAMES)}; got unknown {unknown}"
        )
    check_acquisition_options(alpha=settings.alpha, beta=settings.beta, density=settings.density)
    if not 0.0 <= settings.p_intrinsic <= 1.0:
        raise ValueError(f"p_intrinsic must lie in [0, 1]; got {settings.p_intrinsic!r}")
