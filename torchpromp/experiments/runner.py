"""Parallel, resumable, shareable repetitions: one verified checkpoint per finished repetition.

A ``Job`` names a function and its keyword arguments; its result (a JSON-serialisable dict) is
written atomically to ``Job.path`` together with the task, the code version and a content hash
(:mod:`torchpromp.experiments.checkpoints`). A rerun reuses every intact checkpoint of the same
task and code version; a damaged, foreign or stale one is set aside with a
:class:`~torchpromp.experiments.checkpoints.CheckpointWarning` and recomputed, so it never blocks
a run.

Each task runs under a file lock (``.<name>.lock`` beside its checkpoint), so several processes
sharing one output folder share the work: a repetition another process is computing is waited
for, not repeated. By default every repetition runs in a fresh worker process (``isolate``), so
its result does not depend on what ran before it in the same process: serial, parallel and
resumed runs agree bit for bit.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

from filelock import FileLock, Timeout

from .._io import atomic_write
from .._progress import Progress
from .._validation import check_int
from .checkpoints import (
    CheckpointProblem,
    code_version,
    read_checkpoint,
    set_aside,
    task_identity,
    write_checkpoint,
)

__all__ = ["Job", "ExperimentInterrupted", "run_tasks", "write_json", "BACKENDS"]

BACKENDS = ("joblib", "ray")
_RETRIES = 2  # a repetition whose worker process died is rerun this many times


class ExperimentInterrupted(RuntimeError):
    """Raised when a run stops early on purpose (``stop_after``); finished checkpoints are kept."""


@dataclass(frozen=True)
class Job:
    """One repetition: ``fn(**kwargs)`` -> JSON-serialisable dict, checkpointed at ``path``.

    (Called ``Task`` before; that name is a deprecated alias — a :class:`torchpromp.Task`
    describes a learning task.)
    """

    fn: Callable[..., dict]
    kwargs: dict = field(default_factory=dict)
    path: Path = Path("job.json")


def write_json(path: Path, payload) -> None:
    """Write ``payload`` as JSON atomically (temporary file in the same folder + ``os.replace``)."""
    import json

    with atomic_write(path) as handle:
        handle.write(json.dumps(payload, indent=1, allow_nan=True))


def _compute(fn: Callable[..., dict], kwargs: dict) -> dict:
    """Worker body: one BLAS / torch thread (two OpenMP runtimes fight otherwise,
    docs/design_choices.md#engineering)."""
    import torch
    from threadpoolctl import threadpool_limits

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(1):
            return fn(**kwargs)
    finally:
        torch.set_num_threads(threads)


def _tagged(i: int, fn: Callable[..., dict], kwargs: dict) -> tuple[int, dict]:
    return i, _compute(fn, kwargs)


def _lock(path: Path) -> FileLock:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return FileLock(path.with_name(f".{path.name}.lock"))


def _reuse(task: Job, identity: dict, version: str, repair: bool) -> dict | None:
    """The checkpointed result, or ``None``; with ``repair`` a bad checkpoint is set aside."""
    try:
        return read_checkpoint(Path(task.path), identity, version)
    except FileNotFoundError:
        return None
    except CheckpointProblem as problem:
        if repair:
            set_aside(Path(task.path), problem)
        return None


# ------------------------------------------------------------------------------ executors
def _run_inline(tasks: Sequence[Job], claims: Iterator[int], jobs: int):
    for i in claims:
        yield i, _compute(tasks[i].fn, tasks[i].kwargs)


def _run_joblib(tasks: Sequence[Job], claims: Iterator[int], jobs: int):
    from joblib import Parallel, delayed

    yield from Parallel(n_jobs=jobs, return_as="generator_unordered")(
        delayed(_tagged)(i, tasks[i].fn, tasks[i].kwargs) for i in claims)


def _run_isolated(tasks: Sequence[Job], claims: Iterator[int], jobs: int):
    """Every task in a fresh process forked from a clean fork server; a dead worker's task is rerun."""
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([__name__])  # torch imported once, in the fork server
    attempts: dict[int, int] = {}
    retry: list[int] = []

    def next_claim() -> int | None:
        return retry.pop() if retry else next(claims, None)

    while True:
        broken = False
        with ProcessPoolExecutor(jobs, mp_context=context, max_tasks_per_child=1) as pool:
            futures: dict = {}
            while True:
                while len(futures) < jobs and not broken:
                    i = next_claim()
                    if i is None:
                        break
                    futures[pool.submit(_compute, tasks[i].fn, tasks[i].kwargs)] = i
                if not futures:
                    return
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for future in done:
                    i = futures.pop(future)
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        attempts[i] = attempts.get(i, 0) + 1
                        if attempts[i] > _RETRIES:
                            raise RuntimeError(
                                f"the worker process of {tasks[i].path} died {attempts[i]} times; a "
                                "script that runs repetitions must guard its top level with "
                                "`if __name__ == '__main__':` (each repetition runs in a fresh "
                                "process)") from None
                        retry.append(i)
                        broken = True
                        continue
                    yield i, result
                if broken:
                    for i in futures.values():  # all futures of a broken pool fail
                        retry.append(i)
                    break


def _run_ray(tasks: Sequence[Job], claims: Iterator[int], jobs: int):
    try:
        import ray
    except ImportError as exc:
        raise ValueError("backend 'ray' needs the optional dependency ray: pip install 'torchpromp[ray]'") from exc
    if not ray.is_initialized():
        ray.init(num_cpus=jobs)
    # max_calls=1: a fresh worker process per repetition; max_retries: a dead worker's task reruns
    remote = ray.remote(max_calls=1, max_retries=_RETRIES)(_compute)
    pending: dict = {}
    while True:
        while len(pending) < jobs:
            i = next(claims, None)
            if i is None:
                break
            pending[remote.remote(tasks[i].fn, tasks[i].kwargs)] = i
        if not pending:
            return
        done, _ = ray.wait(list(pending), num_returns=1)
        yield pending.pop(done[0]), ray.get(done[0])


def run_tasks(tasks: Sequence[Job], jobs: int = 1, backend: str = "joblib", desc: str = "repetitions",
              stop_after: int | None = None, progress: bool = True, isolate: bool = True) -> list[dict]:
    """Run every task that has no valid checkpoint; return all results in task order.

    Parameters
    ----------
    tasks:
        The repetitions.
    jobs:
        Worker processes run at once.
    backend:
        ``"joblib"`` (local processes) or ``"ray"`` (a cluster; optional dependency; each task in
        a fresh worker, retried if its worker dies).
    stop_after:
        Stop after this many *new* repetitions finished (simulates an interruption; raises
        ``ExperimentInterrupted`` with the finished checkpoints on disk).
    progress:
        Show a progress bar with ETA (refreshed every second, also between repetitions).
    isolate:
        Run each repetition in a fresh process (local backend), so results do not depend on the
        order or grouping of repetitions. ``False``: in this process (``jobs=1``) or a reused
        joblib worker pool; faster for tiny tasks, but not bit-reproducible across groupings.

    Notes
    -----
    A checkpoint that is damaged, foreign (another task, settings or format) or stale (another
    code version) is renamed to ``<name>.<reason>-<ns>`` with a ``CheckpointWarning`` and the
    repetition is recomputed: results of different code versions are never mixed.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}; got {backend!r}")
    jobs = check_int(jobs, "jobs", 1)
    if stop_after is not None:
        stop_after = check_int(stop_after, "stop_after", 0)
    if not isinstance(isolate, bool):
        raise TypeError(f"isolate must be True or False; got {isolate!r}")
    version = code_version()
    identities = [task_identity(t.fn, t.kwargs) for t in tasks]
    results: list[dict | None] = [_reuse(t, ident, version, False) for t, ident in zip(tasks, identities)]
    pending = [i for i, r in enumerate(results) if r is None]
    if stop_after is not None:
        pending = pending[:stop_after]
    if backend == "ray":
        execute = _run_ray
    elif isolate:
        execute = _run_isolated
    else:
        execute = _run_inline if jobs == 1 else _run_joblib
    held: dict[int, FileLock] = {}
    bar = Progress(len(tasks), desc=desc, unit="repetition", disable=not progress or not pending,
                   initial=len(tasks) - len(pending))  # ticks between repetitions too
    bar.stage(f"{len(pending)} to run on {jobs} worker(s)")
    try:
        while pending:
            busy: list[int] = []

            def claims(todo: list[int], busy: list[int]) -> Iterator[int]:
                for i in todo:
                    lock = _lock(tasks[i].path)
                    try:
                        lock.acquire(blocking=False)
                    except Timeout:
                        busy.append(i)  # another process is computing it
                        continue
                    results[i] = _reuse(tasks[i], identities[i], version, True)
                    if results[i] is not None:  # finished by another process meanwhile
                        lock.release()
                        bar.advance()
                        continue
                    held[i] = lock
                    yield i

            for i, result in execute(tasks, claims(pending, busy), jobs):
                results[i] = write_checkpoint(Path(tasks[i].path), identities[i], result, version)
                held.pop(i).release()
                bar.advance()
            pending = []
            for i in busy:  # wait for the other process, then take over what it left undone
                with _lock(tasks[i].path):
                    results[i] = _reuse(tasks[i], identities[i], version, True)
                if results[i] is None:
                    pending.append(i)
                else:
                    bar.advance()
    finally:
        for lock in held.values():
            lock.release()
        bar.close()
    missing = sum(r is None for r in results)
    if missing:
        raise ExperimentInterrupted(f"stopped with {missing} of {len(tasks)} repetitions left; "
                                    "rerun the same command to resume")
    return results  # type: ignore[return-value]


def __getattr__(name: str):
    if name == "Task":
        import warnings

        warnings.warn("torchpromp.experiments.runner.Task is deprecated; it is now called Job "
                      "(torchpromp.Task describes a learning task)", DeprecationWarning,
                      stacklevel=2)
        return Job
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
