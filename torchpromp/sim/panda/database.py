"""The Panda's demonstration database: oracle demos generated from a seed, cached on disk
(docs/simulator.md#the-demonstration-database).

The files are those of :mod:`torchpromp.sim.database` (versioned, checksummed, written
atomically, generated in resumable chunks). ``"small"`` ships with the package; ``"full"`` (the
paper's 200 placing + 260 throwing demonstrations) is generated on first use and cached.

Examples
--------
>>> from torchpromp.sim import load_database
>>> db = load_database("small")
>>> db.trajectories.shape[1:], db.goals.shape[1], sorted(set(db.kinds.tolist()))
(torch.Size([639, 10]), 2, ['place', 'throw'])
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..._validation import check_int
from ..database import (
    FORMAT_VERSION,
    Database,
    cache_dir,
    cached_database,
    generate_in_chunks,
    read_database,
)
from ..parallel import parallel_map, shared_env
from .constants import GOAL_SPACE
from .oracle import ORACLE_VERSION, is_placeable, place_with_fallback, sample_style, shoot

__all__ = ["PRESETS", "generate_database", "load_database", "sample_goals"]

PRESETS = {
    "full": {"n_place": 200, "n_throw": 260, "seed": 0, "dtype": "float64"},
    "small": {"n_place": 12, "n_throw": 12, "seed": 1, "dtype": "float32"},
}
"""Settings of the named databases (the paper's 200 + 260, and a small one for tests)."""
_PACKAGED = Path(__file__).resolve().parent / "data"
_THROW_TOL, _MAX_SHOTS = 0.005, 8


# ------------------------------------------------------------------------------- generation
def sample_goals(n_place: int, n_throw: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Goals drawn uniformly over :data:`GOAL_SPACE`: the first ``n_place`` placeable ones and the
    first ``n_throw`` others. Returns ``(goals (N, 2), kinds (N,))``, places first."""
    rng = np.random.default_rng(seed)
    (x_lo, x_hi), (y_lo, y_hi) = GOAL_SPACE
    place, throw = [], []
    for _ in range(1000):
        if len(place) >= n_place and len(throw) >= n_throw:
            break
        batch = np.c_[rng.uniform(x_lo, x_hi, 256), rng.uniform(y_lo, y_hi, 256)]
        ok = is_placeable(torch.from_numpy(batch)).numpy()
        place.extend(batch[ok])
        throw.extend(batch[~ok])
    else:
        raise RuntimeError(
            f"found only {len(place)} placeable / {len(throw)} other goals in 256000 draws"
        )
    goals = np.concatenate(
        [np.reshape(place[:n_place], (-1, 2)), np.reshape(throw[:n_throw], (-1, 2))]
    )
    return goals, np.array(["place"] * n_place + ["throw"] * n_throw)


def _plan_task(seed: int, index: int, goal: np.ndarray, kind: str) -> tuple[str, Any]:
    """The worker job for one demo. Placing movements are planned here, in the calling process:
    their IK runs in torch, whose last bits depend on the process's thread set-up, and the
    database must not depend on ``n_workers``."""
    style = sample_style(kind, np.random.default_rng([seed, index]), goal)
    if kind == "place":
        return "rollout", place_with_fallback(torch.from_numpy(goal), style)
    return "throw", (goal, style)


def _demo_task(task: tuple[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Worker job: a planned placing movement to roll out, or a throw to shoot.
    Returns ``(states (T, 10), commands (T, 7))``."""
    kind, payload = task
    env = shared_env()
    if kind == "rollout":
        return env.rollout_numpy(payload), payload
    demo = shoot(env, payload[0], payload[1], _THROW_TOL, _MAX_SHOTS)
    return demo.states, demo.commands


def generate_database(
    n_place: int,
    n_throw: int,
    seed: int = 0,
    *,
    n_workers: int | None = None,
    chunk_size: int = 20,
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool = True,
) -> Database:
    """Generate ``n_place`` placing and ``n_throw`` throwing demonstrations with the oracle.

    Deterministic from ``seed`` (each demo's style is seeded by ``(seed, index)``, so the result
    does not depend on ``n_workers`` or ``chunk_size``).

    Parameters
    ----------
    n_place, n_throw:
        Number of demonstrations of each kind (placeable goals / the rest of the goal space).
    seed:
        Seed of the goal and style draws.
    n_workers:
        Worker processes (``None``: one per core; 1: serial).
    chunk_size:
        Demonstrations per checkpoint.
    checkpoint_dir:
        Folder for chunk checkpoints; chunks already there (same settings, verified) are reused,
        so an interrupted generation resumes. ``None``: no checkpoints.
    progress:
        Show a tqdm progress bar.
    """
    started = time.perf_counter()
    n_place, n_throw = check_int(n_place, "n_place"), check_int(n_throw, "n_throw")
    if n_place + n_throw == 0:
        raise ValueError("n_place + n_throw must be at least 1")
    chunk_size = check_int(chunk_size, "chunk_size") or 1
    goals, kinds = sample_goals(n_place, n_throw, seed)
    settings = {
        "seed": seed,
        "n_place": n_place,
        "n_throw": n_throw,
        "chunk_size": chunk_size,
        "oracle_version": ORACLE_VERSION,
    }

    def make_chunk(chunk: list[int]) -> dict[str, np.ndarray]:
        jobs = [_plan_task(seed, i, goals[i], str(kinds[i])) for i in chunk]
        results = parallel_map(_demo_task, jobs, n_workers)
        return {
            "states": np.stack([r[0] for r in results]),
            "commands": np.stack([r[1] for r in results]),
        }

    arrays = generate_in_chunks(
        len(goals),
        make_chunk,
        settings,
        chunk_size=chunk_size,
        checkpoint_dir=checkpoint_dir,
        progress=progress,
    )
    trajectories = torch.from_numpy(arrays["states"])
    meta = {
        "generation_seconds": time.perf_counter() - started,
        "n_workers": n_workers,
        "oracle_version": ORACLE_VERSION,
    }
    return Database(
        trajectories,
        trajectories[:, -1, 7:9].clone(),
        kinds,
        torch.from_numpy(goals),
        torch.from_numpy(arrays["commands"]),
        seed,
        meta,
    )


# ---------------------------------------------------------------------------------- loading
def _cache_path(name: str, folder: Path | None = None) -> Path:
    preset = PRESETS[name]
    return (folder or cache_dir()) / f"{name}_v{FORMAT_VERSION}_seed{preset['seed']}.npz"


def load_database(
    name: str | os.PathLike = "full", *, n_workers: int | None = None, progress: bool = True
) -> Database:
    """Load a named database, generating and caching it on first use, or read a file.

    Parameters
    ----------
    name:
        ``"full"`` (200 place + 260 throw, seed 0, cached in :func:`cache_dir`; generating it
        takes minutes), ``"small"`` (12 + 12, seed 1, shipped with the package), or the path of
        a ``.npz`` file written by :func:`save_database` (verified strictly). A named database
        made by another ``ORACLE_VERSION`` is regenerated.
    n_workers, progress:
        Passed to :func:`generate_database` when the database must be generated.
    """
    if not isinstance(name, (str, os.PathLike)):
        raise TypeError(
            f"name must be one of {sorted(PRESETS)} or the path of a .npz file; got "
            f"{type(name).__name__}"
        )
    if isinstance(name, str) and name in PRESETS:
        preset = PRESETS[name]
        target = _cache_path(name)

        def generate() -> Database:
            return generate_database(
                preset["n_place"],
                preset["n_throw"],
                preset["seed"],
                n_workers=n_workers,
                checkpoint_dir=target.with_suffix(".chunks"),
                progress=progress,
            )

        return cached_database(
            (_PACKAGED / f"{name}.npz", target), ORACLE_VERSION, generate, preset["dtype"]
        )
    if isinstance(name, str) and not name.endswith(".npz") and os.sep not in name:
        raise ValueError(
            f"name must be one of {sorted(PRESETS)} or a path to a .npz file; got {name!r}"
        )
    return read_database(name)
