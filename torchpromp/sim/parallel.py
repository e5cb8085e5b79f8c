"""Rollouts of many movements in forked worker processes, one pybullet client each.

Workers are forked once and kept (a ``ProcessPoolExecutor`` per worker count, closed by
:func:`close_pools` or at exit; a pool with a dead worker is replaced); each builds its own :class:`PandaThrowEnv` on first use
and runs with BLAS/OpenMP limited to one thread
(docs/design_choices.md#engineering: two OpenMP runtimes on two cores otherwise run 10–130x
slower). Every rollout restores the same initial world state, so results equal serial
rollouts' up to the rare history effect of a reused client (:class:`PandaThrowEnv`).
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

import numpy as np
import torch

from .._validation import check_int
from .panda.env import PandaThrowEnv, check_joint_trajectory

__all__ = ["close_pools", "default_workers", "parallel_map", "rollout_many", "shared_env"]

T = TypeVar("T")
R = TypeVar("R")

_POOLS: dict[int, ProcessPoolExecutor] = {}
_ENV: PandaThrowEnv | None = None


def shared_env() -> PandaThrowEnv:
    """This process's reusable environment (built on first use)."""
    global _ENV
    if _ENV is None:
        _ENV = PandaThrowEnv()
    return _ENV


def _init_worker() -> None:
    global _ENV
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    torch.set_num_threads(1)
    _ENV = None  # never touch a client inherited from the parent


def _rollout_one(joint_traj: np.ndarray) -> np.ndarray:
    return shared_env().rollout_numpy(joint_traj)


def default_workers(n_tasks: int) -> int:
    """Workers used when ``n_workers=None``: one per available core, at most one per task."""
    cores = (
        len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    )
    return max(1, min(cores, n_tasks))


def _pool(n_workers: int) -> ProcessPoolExecutor:
    pool = _POOLS.get(n_workers)
    if pool is None:
        pool = ProcessPoolExecutor(
            n_workers, mp_context=multiprocessing.get_context("fork"), initializer=_init_worker
        )
        _POOLS[n_workers] = pool
    return pool


def close_pools(wait: bool = True) -> None:
    """End this process's rollout worker pools; the next parallel call forks new ones.

    A process that ran parallel rollouts calls this before it exits (a repetition's worker does,
    :func:`torchpromp.experiments.run_tasks`): idle pool workers otherwise keep it waiting.
    ``wait=False`` returns without joining the workers (used at interpreter exit).
    """
    pools = list(_POOLS.values())
    _POOLS.clear()
    for pool in pools:
        pool.shutdown(wait=wait, cancel_futures=True)


atexit.register(close_pools, wait=False)


def parallel_map(fn: Callable[[T], R], items: Iterable[T], n_workers: int | None = None) -> list[R]:
    """``[fn(x) for x in items]`` in the forked worker pool (in order); serial for 1 worker.

    ``fn`` must be a module-level function; inside it, :func:`shared_env` is the worker's client.
    A pool whose worker died (crash, OOM kill) is replaced and the batch rerun once.
    """
    items = list(items)
    if n_workers is None:
        n_workers = default_workers(len(items))
    n_workers = check_int(n_workers, "n_workers", 1)
    if n_workers == 1 or len(items) <= 1:
        return [fn(x) for x in items]
    try:
        return list(_pool(n_workers).map(fn, items))
    except BrokenProcessPool:
        _POOLS.pop(n_workers).shutdown(wait=False, cancel_futures=True)
        return list(_pool(n_workers).map(fn, items))


def rollout_many(joint_trajs: Any, n_workers: int | None = None) -> torch.Tensor:
    """Execute several movements: (n, T, 7) -> (n, T, 10) float64, in parallel.

    Parameters
    ----------
    joint_trajs: (n, T, 7)
        Joint trajectories, validated and clipped to the joint limits as in
        :meth:`PandaThrowEnv.rollout`.
    n_workers:
        Worker processes (``None``: one per core, at most ``n``; ``1``: serial in this process).
    """
    trajs = check_joint_trajectory(joint_trajs, "joint_trajs", batched=True)
    states = parallel_map(_rollout_one, list(trajs), n_workers)
    return (
        torch.from_numpy(np.stack(states))
        if states
        else torch.empty(0, trajs.shape[1], 10, dtype=torch.float64)
    )
