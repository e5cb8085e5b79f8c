"""Glue between the layers for one repetition: database, oracle, simulator, model, task cost.

``run_repetition`` is what a worker process executes; everything it needs is rebuilt from plain
settings (the simulator world and the database are cached per process).
"""

from __future__ import annotations

import time
import warnings
from functools import lru_cache

import numpy as np
import torch

from ..active import Learner, goal_marginal, make_modality

__all__ = ["STRATEGY_NAMES", "run_repetition", "initial_indices", "heldout_goals", "code_version"]

#: experiment strategy -> (session strategy, modalities to build)
STRATEGY_NAMES = {
    "il_active": ("imitation", {"imitation": "active"}),
    "il_random": ("imitation", {"imitation": "random"}),
    "il_min_likelihood": ("imitation", {"imitation": "min_likelihood"}),
    "im_active": ("intrinsic", {"intrinsic": "active"}),
    "im_random": ("intrinsic", {"intrinsic": "random"}),
    "choice": ("active", {"imitation": "active", "intrinsic": "active"}),
    "choice_feedback": (
        "active",
        {"imitation": "active", "intrinsic": "active", "goal_feedback": "active"},
    ),
    "random_choice": ("random", {"imitation": "active", "intrinsic": "active"}),
    "random_demos": (None, {}),
    # beyond the paper: Alg 3's look-ahead as the IL / IM rule (and in Alg 3), and the GP baselines of [30]
    "il_lookahead": ("imitation", {"imitation": "lookahead"}),
    "im_lookahead": ("intrinsic", {"intrinsic": "lookahead"}),
    "choice_lookahead": ("active", {"imitation": "lookahead", "intrinsic": "lookahead"}),
    "il_gp_variance": ("imitation", {"imitation": "gp_variance"}),
    "il_gp_nipv": ("imitation", {"imitation": "gp_nipv"}),
}

#: GP strategies -> query rule of ``GPImitationModality`` (their model is a ``GPGoalPolicy``)
_GP_RULES = {"il_gp_variance": "variance", "il_gp_nipv": "nipv"}


@lru_cache(maxsize=2)
def _database(name: str):
    from .. import sim

    return sim.load_database(name)


def _env():
    """This process's simulator (the one ``sim`` reuses for its own serial rollouts)."""
    from ..sim.parallel import shared_env

    return shared_env()


def initial_indices(n_database: int, n: int, seed: int, rep: int) -> np.ndarray:
    """The repetition's random demonstrations: a prefix of a seeded permutation of the database.

    The same for every strategy (paired comparisons), and nested: the first 10 of 30 are the 10
    (Fig 5 compares 10 demos + 20 trials with those 10 + 20 more demos).
    """
    if n > n_database:
        raise ValueError(f"asked for {n} initial demonstrations from a database of {n_database}")
    return np.random.default_rng([seed, rep]).permutation(n_database)[:n]


def _task(settings: dict, db, env):
    """The Panda throw answered by the database oracle and this process's simulator; the oracle."""
    from .. import sim

    oracle = sim.DatabaseOracle(db, exclude_used=settings["exclude_used"])
    return sim.panda_throw_task(demonstrator=oracle, env=env, cost_grid=None), oracle


#: settings that only some modalities take
_MODALITY_SETTINGS = {"intrinsic": ("beta", "density")}


def _modalities(spec: dict, settings: dict, task) -> dict:
    """Modality name -> selection rule  ==>  modality name -> Modality for ``task``."""
    out = {}
    for name, selection in spec.items():
        options = {"alpha": settings["alpha"], "optimizer": settings["optimizer"]}
        options.update({k: settings[k] for k in _MODALITY_SETTINGS.get(name, ())})
        out[name] = make_modality(name, task, selection, **options)
    return out


def heldout_goals(task, n: int, seed: int) -> torch.Tensor:
    """``n`` goals drawn uniformly from the task's goal box, ``(n, q)``: a held-out evaluation set.

    Seeded by the sample's ``seed`` through a stream of its own, so no learner's random or Sobol
    goal coincides with it by construction.
    """
    box = task.goal_bounds.numpy()
    u = np.random.default_rng([int(seed), 0x4E1D]).random((n, box.shape[1]))
    return torch.as_tensor(box[0] + u * (box[1] - box[0]), dtype=torch.float64)


def _evaluator(settings: dict, record_marginal: bool, task):
    from .. import sim

    n = settings["task_grid"]
    n_heldout = settings.get("heldout_goals", 0)
    heldout = heldout_goals(task, n_heldout, settings["seed"]) if n_heldout else None

    def evaluate(model) -> dict:
        """Task cost on the n × n grid (paper), on its interior grid (cell centres, no corners) and on
        the held-out random goals (if any)."""
        out = {}
        if n > 0:
            out["task_cost"] = float(sim.task_cost(model, grid=n, env=_env()).mean)
            out["task_cost_interior"] = float(
                sim.task_cost(model, grid=n, env=_env(), interior=True).mean
            )
        if heldout is not None:
            out["task_cost_heldout"] = float(sim.task_cost(model, env=_env(), goals=heldout).mean)
        if record_marginal:
            marginal = goal_marginal(model, task)
            out["goal_marginal"] = {
                "weights": marginal.weights.tolist(),
                "loc": marginal.loc.tolist(),
                "scale": marginal.scale.tolist(),
                "df": marginal.df.tolist(),
            }
            out["demo_goals"] = task.goal_of(model.basis.trajectory(model.weights_)).tolist()
        return out

    return evaluate


def _records_marginal(settings: dict) -> bool:
    """Whether the repetition records Fig 3's goal marginals (``Settings.repetition_settings`` says
    so; a full ``Settings.to_dict()`` by its figure)."""
    return bool(settings.get("record_marginal", settings.get("figure") == "fig3"))


def run_repetition(settings: dict, strategy: str, n_init: int, rep: int) -> dict:
    """One repetition of one strategy -> ``{"records": [...], "init": [...], "seconds": ...}``.

    Movements leaving the joint limits are clipped by the simulator; instead of printing its
    warnings, their number is recorded (``joint_limit_warnings``): such movements are data.
    """
    from ..sim import JointLimitWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", JointLimitWarning)
        result = _run_repetition(settings, strategy, n_init, rep)
    result["joint_limit_warnings"] = sum(issubclass(w.category, JointLimitWarning) for w in caught)
    for w in caught:
        if not issubclass(w.category, JointLimitWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return result


def code_version() -> str:
    """Package version + hash of the package's files (see ``experiments.checkpoints.code_version``)."""
    from .checkpoints import code_version as _code_version

    return _code_version()


def _run_repetition(settings: dict, strategy: str, n_init: int, rep: int) -> dict:
    from ..basis import RBFBasis
    from ..promp import PAPER_MODEL, BayesianProMP

    start = time.perf_counter()
    db = _database(settings["database"])
    task, oracle = _task(settings, db, _env())
    basis = RBFBasis(n_basis=settings["n_basis"], n_steps=task.n_steps)
    seed = int(np.random.default_rng([settings["seed"], rep]).integers(2**31 - 1))
    n_first = n_init + (settings["n_extra_demos"] if strategy == "random_demos" else 0)
    init = initial_indices(len(db.goals), n_first, settings["seed"], rep)
    trajs = torch.as_tensor(np.asarray(db.trajectories)[init], dtype=torch.float64)

    def make_model(data):
        return BayesianProMP(basis, blocks=dict(task.blocks), random_state=seed, **PAPER_MODEL).fit(
            data
        )

    session_strategy, spec = STRATEGY_NAMES[strategy]
    if strategy in _GP_RULES:
        from ..active import GPGoalPolicy, GPImitationModality

        def make_model(data):  # noqa: F811 - the GP baselines regress goal -> weights instead
            return GPGoalPolicy(basis, task.blocks, task.robot, task.goal, seed=seed).fit(data)

        modalities = {
            "imitation": GPImitationModality(
                oracle, task.goal_bounds, _GP_RULES[strategy], settings["optimizer"]
            )
        }
    else:
        modalities = _modalities(spec, settings, task)
    oracle.used.extend(init.tolist())  # only matters with exclude_used
    records = (
        Learner(
            task,
            trajs,
            modalities,
            session_strategy or "active",
            make_model=make_model,
            n_iterations=0 if session_strategy is None else settings["n_iterations"],
            evaluate=_evaluator(settings, _records_marginal(settings), task),
            seed=seed,
            p_intrinsic=settings["p_intrinsic"],
            goal_grid=task.grid(settings["ee_grid"]),
            evaluate_every=settings.get("eval_every", 1),
            evaluate_at=settings.get("eval_at"),
        )
        .run()
        .records
    )
    return {
        "strategy": strategy,
        "n_init": n_init,
        "rep": rep,
        "seed": seed,
        "init": init.tolist(),
        "records": records,
        "seconds": time.perf_counter() - start,
        "code_version": code_version(),
    }
