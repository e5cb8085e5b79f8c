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

An error inside a repetition crosses the process boundary as plain data (its type, message and
formatted traceback, never the exception object with its tensors): the run starts no further
repetition, lets the running ones finish and keep their checkpoints, then raises the error in the
caller's process with the repetition's checkpoint path, settings and the worker's traceback as
notes. Such errors are deterministic and never retried; only a repetition whose worker process
died is rerun. A worker that sent its result but does not exit is killed after a grace period,
with a warning naming it, so it cannot stall the run.
"""

from __future__ import annotations

import builtins
import json
import multiprocessing
import pickle
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any

from filelock import FileLock, Timeout

from .._io import atomic_write
from .._progress import Progress
from .._validation import check_int
from .checkpoints import (
    CheckpointProblem,
    jsonable,
    code_version,
    read_checkpoint,
    set_aside,
    task_identity,
    write_checkpoint,
)

__all__ = ["Job", "ExperimentInterrupted", "RepetitionError", "run_tasks", "write_json", "BACKENDS"]

BACKENDS = ("joblib", "ray")
_RETRIES = 2  # a repetition whose worker process died is rerun this many times
_EXIT_GRACE_S = 30.0  # a worker that sent its result and is still alive after this is killed


class ExperimentInterrupted(RuntimeError):
    """Raised when a run stops early on purpose (``stop_after``); finished checkpoints are kept."""


class RepetitionError(RuntimeError):
    """An error raised inside a repetition's worker whose type cannot be rebuilt in this process.

    Errors of built-in types (``ValueError``, ``TypeError``, ``OSError`` …) are re-raised as
    their own type; any other type (a class of a library, of torchpromp) arrives as a
    ``RepetitionError`` whose message starts with the original type's qualified name.

    Attributes
    ----------
    error_type: str
        ``"module.QualifiedName"`` of the original exception.
    worker_traceback: str
        The traceback formatted in the worker process.
    """

    def __init__(self, message: str, error_type: str = "", worker_traceback: str = ""):
        super().__init__(message)
        self.error_type = error_type
        self.worker_traceback = worker_traceback


@dataclass(frozen=True)
class _Failure:
    """An exception raised in a worker, as plain data that pickles anywhere (no tensors)."""

    type: str  # "module.QualifiedName"
    message: str
    args: tuple | None  # the exception's args when they are all plain scalars, else None
    traceback: str

    @classmethod
    def of(cls, exc: BaseException) -> "_Failure":
        kind = type(exc)
        plain = all(isinstance(a, (str, int, float, bool, type(None))) for a in exc.args)
        return cls(
            f"{kind.__module__}.{kind.__qualname__}",
            str(exc),
            tuple(exc.args) if plain else None,
            "".join(traceback.format_exception(exc)),
        )

    def rebuild(self, task: Job) -> BaseException:
        """The exception to raise in the caller: the built-in type itself, else a ``RepetitionError``."""
        module, _, name = self.type.rpartition(".")
        kind = getattr(builtins, name, None) if module == "builtins" else None
        exc: BaseException | None = None
        if isinstance(kind, type) and issubclass(kind, Exception) and self.args is not None:
            try:
                exc = kind(*self.args)
            except Exception:  # a built-in whose constructor wants other arguments
                exc = None
        if exc is None:
            exc = RepetitionError(f"{self.type}: {self.message}", self.type, self.traceback)
        settings = json.dumps(jsonable(task.kwargs), sort_keys=True, default=str)
        exc.add_note(
            f"torchpromp: raised inside the repetition checkpointed at {task.path} "
            f"({task.fn.__module__}.{task.fn.__qualname__}) with the settings {settings}; "
            "the exception object (and any partial_result) stayed in the worker process"
        )
        exc.add_note("the worker's traceback:\n" + self.traceback.rstrip())
        return exc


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


def _end_simulator_pools() -> None:
    """End the simulator worker pools this process started, so that it can exit at once."""
    parallel = sys.modules.get("torchpromp.sim.parallel")  # never import the simulator for this
    if parallel is not None:
        parallel.close_pools()


def _worker(fn: Callable[..., dict], kwargs: dict) -> tuple[str, Any]:
    """Body of a repetition in another process: ``("ok", result)`` or ``("error", _Failure)``.

    Both are plain data: the result after a JSON round trip, an error as strings. The simulator
    pools the repetition started are ended before returning.
    """
    try:
        return "ok", jsonable(_compute(fn, kwargs))
    except Exception as exc:
        return "error", _Failure.of(exc)
    finally:
        _end_simulator_pools()


def _tagged(i: int, fn: Callable[..., dict], kwargs: dict) -> tuple[int, tuple[str, Any]]:
    return i, _worker(fn, kwargs)


def _child(conn, fn: Callable[..., dict], kwargs: dict) -> None:
    """Entry point of an isolated worker process: send the outcome with the standard pickle."""
    conn.send_bytes(pickle.dumps(_worker(fn, kwargs)))
    conn.close()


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
# Each yields ``(i, ("ok", result) | ("error", _Failure))``; the inline one raises in place.
def _run_inline(tasks: Sequence[Job], claims: Iterator[int], jobs: int):
    for i in claims:
        yield i, ("ok", _compute(tasks[i].fn, tasks[i].kwargs))


def _run_joblib(tasks: Sequence[Job], claims: Iterator[int], jobs: int):
    from joblib import Parallel, delayed

    yield from Parallel(n_jobs=jobs, return_as="generator_unordered")(
        delayed(_tagged)(i, tasks[i].fn, tasks[i].kwargs) for i in claims
    )


def _run_isolated(tasks: Sequence[Job], claims: Iterator[int], jobs: int):
    """Every task in a fresh process forked from a clean fork server; a dead worker's task is rerun.

    Workers are not daemonic (a repetition may start its own simulator pool). Each worker sends
    its outcome through its own pipe; a worker that closes the pipe without
    sending has died. A worker that sent its outcome gets ``_EXIT_GRACE_S`` seconds to exit and is
    then killed with a ``RuntimeWarning`` naming it (its outcome counts).
    """
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([__name__])  # torch imported once, in the fork server
    attempts: dict[int, int] = {}
    retry: list[int] = []
    running: dict = {}  # receiving end of the pipe -> (task index, process)
    exiting: dict = {}  # process sentinel -> (task index, process, deadline)
    try:
        while True:
            while len(running) < jobs:
                i = retry.pop() if retry else next(claims, None)
                if i is None:
                    break
                receive, send = context.Pipe(duplex=False)
                process = context.Process(
                    target=_child,
                    args=(send, tasks[i].fn, tasks[i].kwargs),
                    name=f"torchpromp-{Path(tasks[i].path).name}",
                )
                process.start()
                send.close()
                running[receive] = (i, process)
            if not running and not exiting:
                return
            now = time.monotonic()
            timeout = max(0.0, min(d for _, _, d in exiting.values()) - now) if exiting else None
            for ready in wait([*running, *exiting], timeout):
                if ready in exiting:  # an exited worker
                    exiting.pop(ready)[1].join()
                    continue
                i, process = running.pop(ready)
                try:
                    outcome = pickle.loads(ready.recv_bytes())
                except EOFError:  # closed without a word: the process died
                    outcome = None
                ready.close()
                if outcome is None:
                    process.join()
                    attempts[i] = attempts.get(i, 0) + 1
                    if attempts[i] > _RETRIES:
                        raise RuntimeError(
                            f"the worker process of {tasks[i].path} died {attempts[i]} times (last exit "
                            f"code {process.exitcode}); a script that runs repetitions must guard its "
                            "top level with `if __name__ == '__main__':` (each repetition runs in a "
                            "fresh process)"
                        )
                    retry.append(i)
                    continue
                exiting[process.sentinel] = (i, process, time.monotonic() + _EXIT_GRACE_S)
                yield i, outcome
            now = time.monotonic()
            for sentinel, (i, process, deadline) in list(exiting.items()):
                if now >= deadline and process.is_alive():
                    warnings.warn(
                        f"the worker process {process.pid} of {tasks[i].path} sent its result but had "
                        f"not exited {_EXIT_GRACE_S:g} s later; it was killed (the result is kept)",
                        RuntimeWarning,
                        stacklevel=3,
                    )  # the caller of run_tasks
                    process.kill()
                    process.join()
                    exiting.pop(sentinel)
    finally:
        for _, process in [*running.values(), *((i, p) for i, p, _ in exiting.values())]:
            process.kill()
            process.join()


def _run_ray(tasks: Sequence[Job], claims: Iterator[int], jobs: int):
    try:
        import ray
    except ImportError as exc:
        raise ValueError(
            "backend 'ray' needs the optional dependency ray: pip install 'torchpromp[ray]'"
        ) from exc
    if not ray.is_initialized():
        ray.init(num_cpus=jobs)
    # max_calls=1: a fresh worker process per repetition; max_retries: a dead worker's task reruns
    # (errors raised by the repetition come back as data, so Ray never retries them)
    remote = ray.remote(max_calls=1, max_retries=_RETRIES)(_worker)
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


def run_tasks(
    tasks: Sequence[Job],
    jobs: int = 1,
    backend: str = "joblib",
    desc: str = "repetitions",
    stop_after: int | None = None,
    progress: bool = True,
    isolate: bool = True,
) -> list[dict]:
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

    Raises
    ------
    ExperimentInterrupted
        ``stop_after`` repetitions finished and others are left.
    Exception
        An error raised inside a repetition, once the repetitions already running have finished
        (their checkpoints are kept; no new one starts). In another process (``isolate``,
        ``jobs > 1`` or Ray) a built-in type (``ValueError`` …) is raised as itself and any
        other as a :class:`RepetitionError`, with notes naming the repetition's checkpoint, its
        settings and the worker's traceback; deterministic errors are never retried.
    RuntimeError
        A repetition's worker process died three times (it is rerun twice).
    """
    if backend not in BACKENDS:
        raise ValueError(
            f"backend must be one of {', '.join(map(repr, BACKENDS))}; got {backend!r}"
        )
    jobs = check_int(jobs, "jobs", 1)
    if stop_after is not None:
        stop_after = check_int(stop_after, "stop_after", 0)
    if not isinstance(isolate, bool):
        raise TypeError(f"isolate must be True or False; got {isolate!r}")
    version = code_version()
    identities = [task_identity(t.fn, t.kwargs) for t in tasks]
    results: list[dict | None] = [
        _reuse(t, ident, version, False) for t, ident in zip(tasks, identities)
    ]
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
    failures: list[tuple[int, _Failure]] = []
    bar = Progress(
        len(tasks),
        desc=desc,
        unit="repetition",
        disable=not progress or not pending,
        initial=len(tasks) - len(pending),
    )  # ticks between repetitions too
    bar.stage(f"{len(pending)} to run on {jobs} worker(s)")
    try:
        while pending:
            busy: list[int] = []

            def claims(todo: list[int], busy: list[int]) -> Iterator[int]:
                for i in todo:
                    if failures:  # after an error: finish what runs, start nothing new
                        return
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

            for i, (status, outcome) in execute(tasks, claims(pending, busy), jobs):
                if status == "error":
                    failures.append((i, outcome))
                else:
                    results[i] = write_checkpoint(
                        Path(tasks[i].path), identities[i], outcome, version
                    )
                    bar.advance()
                held.pop(i).release()
            if failures:
                i, failure = failures[0]
                raise failure.rebuild(tasks[i]) from None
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
        raise ExperimentInterrupted(
            f"stopped with {missing} of {len(tasks)} repetitions left; "
            "rerun the same command to resume"
        )
    return results  # type: ignore[return-value]
