"""Parallel, resumable repetitions: one JSON checkpoint per finished repetition.

A ``Job`` names a function and its keyword arguments; its result (a JSON-serialisable dict) is
written atomically (temporary file + ``os.replace``) to ``Job.path`` by the worker that ran it, so
an interrupted run loses at most the repetitions in flight and a rerun skips every finished one.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from .._io import atomic_write
from .._progress import Progress
from .._validation import check_int

__all__ = ["Job", "ExperimentInterrupted", "run_tasks", "write_json", "BACKENDS"]

BACKENDS = ("joblib", "ray")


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
    with atomic_write(path) as handle:
        handle.write(json.dumps(payload, indent=1, allow_nan=True))


def _execute(task: Job) -> dict:
    """Worker body: one BLAS / torch thread (two OpenMP runtimes fight otherwise,
    docs/design_choices.md#engineering)."""
    import torch
    from threadpoolctl import threadpool_limits

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(1):
            result = task.fn(**task.kwargs)
    finally:
        torch.set_num_threads(threads)
    write_json(task.path, result)
    return result


def _load(path: Path) -> dict:
    return json.loads(Path(path).read_text())


def _run_joblib(tasks: Sequence[Job], jobs: int):
    from joblib import Parallel, delayed

    if jobs == 1:
        return (_execute(t) for t in tasks)
    return Parallel(n_jobs=jobs, return_as="generator_unordered")(delayed(_execute)(t) for t in tasks)


def _run_ray(tasks: Sequence[Job], jobs: int):
    try:
        import ray
    except ImportError as exc:
        raise ValueError("backend 'ray' needs the optional dependency ray: pip install 'torchpromp[ray]'") from exc
    ray.init(ignore_reinit_error=True, num_cpus=jobs if not ray.is_initialized() else None)
    remote = ray.remote(_execute)
    pending = [remote.remote(t) for t in tasks]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield ray.get(done[0])


def run_tasks(tasks: Sequence[Job], jobs: int = 1, backend: str = "joblib", desc: str = "repetitions",
              stop_after: int | None = None, progress: bool = True) -> list[dict]:
    """Run every task whose checkpoint is missing; return all results in task order.

    Parameters
    ----------
    tasks:
        The repetitions.
    jobs:
        Worker processes (``1`` = in this process).
    backend:
        ``"joblib"`` (local processes) or ``"ray"`` (a cluster; optional dependency).
    stop_after:
        Stop after this many *new* repetitions finished (simulates an interruption; raises
        ``ExperimentInterrupted`` with the finished checkpoints on disk).
    progress:
        Show a progress bar with ETA (refreshed every second, also between repetitions).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(map(repr, BACKENDS))}; got {backend!r}")
    jobs = check_int(jobs, "jobs", 1)
    todo = [t for t in tasks if not Path(t.path).exists()]
    if stop_after is not None:
        todo = todo[:stop_after]
    if todo:
        runner = _run_joblib if backend == "joblib" else _run_ray
        with Progress(len(tasks), desc=desc, unit="repetition", disable=not progress,
                      initial=len(tasks) - len(todo)) as bar:  # ticks between repetitions too
            bar.stage(f"{len(todo)} to run on {jobs} worker(s)")
            for _ in runner(todo, jobs):
                bar.advance()
    missing = [t for t in tasks if not Path(t.path).exists()]
    if missing:
        raise ExperimentInterrupted(f"stopped with {len(missing)} of {len(tasks)} repetitions left; "
                                    "rerun the same command to resume")
    return [_load(t.path) for t in tasks]


def __getattr__(name: str):
    if name == "Task":
        import warnings

        warnings.warn("torchpromp.experiments.runner.Task is deprecated; it is now called Job "
                      "(torchpromp.Task describes a learning task)", DeprecationWarning,
                      stacklevel=2)
        return Job
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
