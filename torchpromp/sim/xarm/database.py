"""Cached demonstration databases of the xArm reaching task.

The same file format, atomic writes, checksums and resumable chunked generation as the Panda
database (:mod:`torchpromp.sim.database`); the demonstrations come from
:class:`~torchpromp.sim.xarm.oracle.XArmOracle` for goals drawn uniformly over the goal box.

Examples
--------
>>> from torchpromp.sim.xarm.database import generate_xarm_database
>>> db = generate_xarm_database(3, seed=0, progress=False)
>>> db.trajectories.shape, db.goals.shape, bool(db.errors.max() < 1e-3)
(torch.Size([3, 90, 9]), torch.Size([3, 3]), True)
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch

from ..._validation import check_int
from ..database import FORMAT_VERSION, Database, cache_dir, cached_database, generate_in_chunks
from .env import GOAL_LOWER, GOAL_UPPER, N_JOINTS, XArmReachEnv
from .oracle import ORACLE_VERSION, reach_trajectory

__all__ = ["XARM_PRESETS", "generate_xarm_database", "load_xarm_database", "sample_reach_goals"]

XARM_PRESETS = {"full": {"n": 200, "seed": 0}, "small": {"n": 16, "seed": 1}}
"""Settings of the named xArm databases: ``"full"`` (≈1 min to generate) and ``"small"`` (seconds)."""


def sample_reach_goals(n: int, seed: int) -> np.ndarray:
    """``(n, 3)`` goals drawn uniformly over the goal box with ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(check_int(seed, "seed"))
    return rng.uniform(GOAL_LOWER, GOAL_UPPER, size=(check_int(n, "n"), 3))


def generate_xarm_database(
    n: int,
    seed: int = 0,
    *,
    chunk_size: int = 25,
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool = True,
) -> Database:
    """Generate ``n`` reaching demonstrations for goals of :func:`sample_reach_goals`.

    Deterministic from ``seed``: each demonstration is planned by itself (no batching), so the
    result does not depend on ``chunk_size``. Serial: one demonstration takes ≈0.1–0.2 s.

    Parameters
    ----------
    n:
        Number of demonstrations (``>= 1``).
    seed:
        Seed of the goal draws.
    chunk_size, checkpoint_dir, progress:
        Demonstrations per checkpoint, the folder of resumable checkpoints (``None``: none), and
        whether to show a tqdm progress bar.
    """
    started = time.perf_counter()
    n = check_int(n, "n", 1)
    targets = sample_reach_goals(n, seed)
    env = XArmReachEnv()
    settings = {
        "task": "xarm-reach",
        "seed": seed,
        "n": n,
        "chunk_size": chunk_size,
        "oracle_version": ORACLE_VERSION,
    }

    def make_chunk(chunk: list[int]) -> dict[str, np.ndarray]:
        commands = np.stack([reach_trajectory(targets[i]) for i in chunk])
        return {"states": np.stack([env.rollout_numpy(c) for c in commands]), "commands": commands}

    arrays = generate_in_chunks(
        n,
        make_chunk,
        settings,
        chunk_size=chunk_size,
        checkpoint_dir=checkpoint_dir,
        progress=progress,
        desc="xArm demonstrations",
    )
    env.close()
    states = torch.from_numpy(arrays["states"])
    meta = {
        "task": "xarm-reach",
        "generation_seconds": time.perf_counter() - started,
        "oracle_version": ORACLE_VERSION,
    }
    return Database(
        states,
        states[:, -1, N_JOINTS:].clone(),
        np.array(["reach"] * n),
        torch.from_numpy(targets),
        torch.from_numpy(arrays["commands"]),
        seed,
        meta,
    )


def _cache_path(name: str) -> Path:
    return cache_dir() / f"xarm_{name}_v{FORMAT_VERSION}_seed{XARM_PRESETS[name]['seed']}.npz"


def load_xarm_database(name: str = "small", *, progress: bool = True) -> Database:
    """Load a named xArm database, generating and caching it in
    :func:`~torchpromp.sim.database.cache_dir` on first use.

    Parameters
    ----------
    name:
        ``"small"`` (16 demonstrations, seed 1, seconds to generate) or ``"full"`` (200, seed 0,
        about a minute). A cached file that is corrupt or made by another ``ORACLE_VERSION`` is
        regenerated with a warning.
    progress:
        Show a progress bar while generating.
    """
    if name not in XARM_PRESETS:
        raise ValueError(f"name must be one of {sorted(XARM_PRESETS)}; got {name!r}")
    preset, target = XARM_PRESETS[name], _cache_path(name)

    def generate() -> Database:
        return generate_xarm_database(
            preset["n"],
            preset["seed"],
            checkpoint_dir=target.with_suffix(".chunks"),
            progress=progress,
        )

    return cached_database((target,), ORACLE_VERSION, generate)
