"""Runs that survive: damaged / foreign checkpoints, concurrent runs, killed runs and workers."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from torchpromp import experiments as ex
from torchpromp.experiments import world
from torchpromp.experiments.checkpoints import (
    CheckpointProblem,
    CheckpointWarning,
    code_version,
    read_checkpoint,
    source_hash,
    task_identity,
    write_checkpoint,
)

ROOT = Path(__file__).resolve().parents[1]


def _value(x: int, seed: int) -> dict:
    """A repetition whose last bits depend on floating-point work (a small torch solve)."""
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(8, 8, generator=g, dtype=torch.float64)
    b = torch.linalg.solve(
        a @ a.T + torch.eye(8, dtype=torch.float64), torch.ones(8, dtype=torch.float64)
    )
    return {"x": x, "value": float(b.sum()) + float(np.random.default_rng(seed).normal())}


def _die_once(x: int, marker: str) -> dict:
    """Kills its own worker process the first time it runs (marker file absent)."""
    if not Path(marker).exists():
        Path(marker).write_text("killed once")
        os.kill(os.getpid(), signal.SIGKILL)
    return _value(x, x)


def _tasks(folder: Path, n: int = 3, fn=_value, **extra) -> list:
    return [
        ex.Job(
            fn,
            {"x": i, "seed": i, **extra} if fn is _value else {"x": i, **extra},
            folder / f"rep_{i:03d}.json",
        )
        for i in range(n)
    ]


def _expected(n: int = 3) -> list[dict]:
    return [_value(i, i) for i in range(n)]


# ------------------------------------------------------------------------- code version
def test_code_version_is_a_hash_of_the_package_files_not_the_commit():
    import hashlib

    package = ROOT / "torchpromp"
    files = sorted(
        p
        for p in package.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"
    )
    digest = hashlib.sha256()
    for p in files:  # independent re-implementation of the documented rule
        digest.update(p.relative_to(package).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    assert source_hash() == digest.hexdigest()
    assert code_version().endswith("+src." + digest.hexdigest()[:12])
    assert world.code_version() == code_version()


# ------------------------------------------------------------------- self-repairing runs
@pytest.mark.parametrize(
    "damage", ["truncate", "empty", "binary", "edit", "old_format", "other_task", "other_version"]
)
def test_bad_checkpoint_is_set_aside_with_a_warning_and_recomputed(tmp_path, damage):
    tasks = _tasks(tmp_path)
    ex.run_tasks(tasks, progress=False, isolate=False)
    path = tasks[1].path
    text = path.read_text()
    envelope = json.loads(text)
    if damage == "truncate":
        path.write_text(text[:300])
    elif damage == "empty":
        path.write_text("")
    elif damage == "binary":
        path.write_bytes(b"\xff\xfe\x00garbage")
    elif damage == "edit":  # a hand-edited number, hash left as it was
        envelope["result"]["value"] += 1.0
        path.write_text(json.dumps(envelope))
    elif damage == "old_format":  # what torchpromp wrote before checkpoints had an envelope
        path.write_text(json.dumps(envelope["result"]))
    elif damage == "other_task":
        write_checkpoint(
            path, task_identity(_value, {"x": 9, "seed": 9}), _value(9, 9), code_version()
        )
    else:
        write_checkpoint(
            path, task_identity(_value, tasks[1].kwargs), {"x": 1, "value": 0.0}, "0.0+old"
        )
    reason = {
        "truncate": "damaged",
        "empty": "damaged",
        "binary": "damaged",
        "edit": "damaged",
        "old_format": "foreign",
        "other_task": "foreign",
        "other_version": "stale",
    }[damage]
    with pytest.warns(CheckpointWarning) as caught:
        results = ex.run_tasks(tasks, progress=False, isolate=False)
    assert results == _expected()
    message = str(caught[0].message)
    assert str(path) in message and "set aside" in message
    (aside,) = tmp_path.glob(f"rep_001.json.{reason}-*")
    assert aside.name in message
    assert (
        read_checkpoint(path, task_identity(_value, tasks[1].kwargs), code_version())
        == _expected()[1]
    )


def test_checkpoint_hash_covers_result_task_and_version(tmp_path):
    path = tmp_path / "c.json"
    ident = task_identity(_value, {"x": 1, "seed": 1})
    write_checkpoint(path, ident, {"a": [1.5, float("nan")], "b": (1, 2)}, "v1")
    envelope = json.loads(path.read_text())
    assert set(envelope) == {"format", "version", "code_version", "task", "result", "sha256"}
    got = read_checkpoint(path, ident, "v1")
    assert got["b"] == [1, 2] and np.isnan(got["a"][1])
    for key, value in [("code_version", "v2"), ("task", {"fn": "x", "kwargs": {}})]:
        edited = dict(envelope, **{key: value})
        path.write_text(json.dumps(edited))
        with pytest.raises(CheckpointProblem, match="content hash"):
            read_checkpoint(path, ident, "v1")


# ------------------------------------------------------------------------ two processes
_SHARED_SCRIPT = """
import json, os, sys, time
from pathlib import Path
from torchpromp.experiments import Job as Task, run_tasks

def slow(x):
    with open(sys.argv[2], "a") as log:
        log.write(f"{x} {os.getpid()}\\n")
    time.sleep(0.4)
    return {"x": x, "square": x * x}

if __name__ == "__main__":
    out = Path(sys.argv[1])
    tasks = [Task(slow, {"x": i}, out / f"rep_{i:03d}.json") for i in range(6)]
    results = run_tasks(tasks, progress=False, isolate=False)
    print(json.dumps(results))
"""


def test_two_processes_on_one_folder_share_the_work(tmp_path):
    script = tmp_path / "shared.py"
    script.write_text(_SHARED_SCRIPT)
    log = tmp_path / "log.txt"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    procs = [
        subprocess.Popen(
            [sys.executable, str(script), str(tmp_path / "out"), str(log)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outputs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), outputs
    computed = [line.split() for line in log.read_text().splitlines()]
    assert sorted(int(x) for x, _ in computed) == list(range(6))  # each repetition exactly once
    first, second = (json.loads(o[0].strip().splitlines()[-1]) for o in outputs)
    assert first == second == [{"x": i, "square": i * i} for i in range(6)]


# ------------------------------------------------------------------------- killed runs
_KILL_SCRIPT = """
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[2])
from test_robust_runs import _tasks
from torchpromp.experiments import run_tasks
if __name__ == "__main__":
    run_tasks(_tasks(Path(sys.argv[1]), 4), progress=False)
"""


@pytest.mark.parametrize("kill_after", [0, 1, 3])
def test_run_killed_at_several_points_resumes_to_identical_results(tmp_path, kill_after):
    """SIGKILL the whole run once ``kill_after`` checkpoints exist; resuming gives the same bits."""
    script = tmp_path / "run.py"
    script.write_text(_KILL_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path / "a"), str(ROOT / "tests")],
        env=env,
        start_new_session=True,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 240
    while len(list((tmp_path / "a").glob("rep_*.json"))) < kill_after and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)  # the run and its worker processes
    proc.wait()
    assert len(list((tmp_path / "a").glob("rep_*.json"))) >= kill_after
    resumed = ex.run_tasks(_tasks(tmp_path / "a", 4), progress=False)
    assert resumed == _expected(4)  # == an uninterrupted run, bit for bit
    assert not list((tmp_path / "a").glob(".*.tmp"))


def test_killed_worker_is_retried_and_results_equal_serial(tmp_path):
    tasks = _tasks(tmp_path / "k", 3, fn=_die_once, marker=str(tmp_path / "marker"))
    results = ex.run_tasks(tasks, jobs=2, progress=False)
    assert (tmp_path / "marker").exists()
    assert results == _expected()


def test_isolated_serial_parallel_and_inline_agree(tmp_path):
    serial = ex.run_tasks(_tasks(tmp_path / "s"), jobs=1, progress=False)
    parallel = ex.run_tasks(_tasks(tmp_path / "p"), jobs=2, progress=False)
    assert serial == parallel == _expected()


def test_run_tasks_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="stop_after"):
        ex.run_tasks(_tasks(tmp_path), stop_after=-1)
    with pytest.raises(TypeError, match="isolate"):
        ex.run_tasks(_tasks(tmp_path), isolate="yes")


# ------------------------------------------------------------------------------------ Ray
@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import tests/
    for attempt in range(2):  # an overloaded machine can miss Ray's fixed 30 s node start-up wait
        try:
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
            break
        except Exception:
            ray.shutdown()
            if attempt:
                raise
    yield ray
    ray.shutdown()


@pytest.mark.slow  # > 25 s on 2 busy cores; CI runs the slow tests
def test_ray_killed_worker_is_retried_resumes_and_equals_serial(tmp_path, ray_cluster):
    tasks = _tasks(tmp_path / "r", 3, fn=_die_once, marker=str(tmp_path / "marker"))
    with pytest.raises(ex.ExperimentInterrupted):
        ex.run_tasks(tasks, jobs=2, backend="ray", stop_after=1, progress=False)
    assert (tmp_path / "marker").exists()  # the first repetition's worker was killed, and retried
    assert len(list((tmp_path / "r").glob("rep_*.json"))) == 1
    assert ex.run_tasks(tasks, jobs=2, backend="ray", progress=False) == _expected()


# ------------------------------------------------------- errors that cross process boundaries
class _Custom(Exception):
    """An exception type the parent does not rebuild (not a built-in)."""


def _fail(x: int, log: str, kind: str = "value", sleep: float = 0.0) -> dict:
    """Appends a line to ``log`` per call; repetition 0 raises (carrying a tensor), others succeed."""
    with open(log, "a") as handle:
        handle.write(f"{x}\n")
    if x == 0:
        exc = (
            ValueError(f"grid must be an integer >= 2; got {x + 1}")
            if kind == "value"
            else _Custom("odd")
        )
        exc.partial_result = {
            "weights": torch.ones(3, dtype=torch.float64)
        }  # as the learning loop does
        raise exc
    time.sleep(sleep)
    return {"x": x}


@pytest.mark.parametrize("isolate, jobs", [(True, 1), (True, 2), (False, 2)])
def test_error_inside_a_repetition_reaches_the_caller_once(tmp_path, isolate, jobs):
    log = tmp_path / "calls.log"
    tasks = _tasks(tmp_path / "e", 3, fn=_fail, log=str(log), sleep=0.5)
    with pytest.raises(ValueError) as info:
        ex.run_tasks(tasks, jobs=jobs, isolate=isolate, progress=False)
    assert (
        str(info.value) == "grid must be an integer >= 2; got 1"
    )  # the type and message themselves
    notes = "\n".join(info.value.__notes__)
    assert str(tasks[0].path) in notes and '"x": 0' in notes  # the repetition and its settings
    assert "in _fail" in notes and "raise exc" in notes  # the worker's own traceback
    calls = log.read_text().split()
    assert calls.count("0") == 1  # a deterministic error is not retried
    assert not tasks[0].path.exists()
    if (
        isolate
    ):  # the repetition running beside it finished and kept its checkpoint; none started after
        assert calls.count("2") == 0 and tasks[1].path.exists() == (jobs == 2)


def test_error_of_a_non_builtin_type_arrives_as_repetition_error(tmp_path):
    tasks = _tasks(tmp_path / "c", 1, fn=_fail, log=str(tmp_path / "calls.log"), kind="custom")
    with pytest.raises(ex.RepetitionError, match=r"test_robust_runs\._Custom: odd") as info:
        ex.run_tasks(tasks, progress=False)
    assert info.value.error_type.endswith("test_robust_runs._Custom")
    assert "_Custom: odd" in info.value.worker_traceback


def test_inline_error_is_the_original_exception_with_its_partial_result(tmp_path):
    tasks = _tasks(tmp_path / "i", 1, fn=_fail, log=str(tmp_path / "calls.log"))
    with pytest.raises(ValueError, match="grid must be") as info:
        ex.run_tasks(tasks, isolate=False, progress=False)
    assert torch.equal(info.value.partial_result["weights"], torch.ones(3, dtype=torch.float64))


def _linger(x: int) -> dict:
    """Returns, but leaves a non-daemon thread that keeps its process from exiting."""
    import threading

    threading.Thread(target=time.sleep, args=(120,), daemon=False).start()
    return {"x": x}


def test_worker_that_does_not_exit_is_killed_and_named(tmp_path, monkeypatch):
    from torchpromp.experiments import runner

    monkeypatch.setattr(runner, "_EXIT_GRACE_S", 1.0)
    tasks = [ex.Job(_linger, {"x": i}, tmp_path / f"rep_{i:03d}.json") for i in range(2)]
    start = time.monotonic()
    with pytest.warns(RuntimeWarning) as record:
        results = ex.run_tasks(tasks, jobs=2, progress=False)
    assert results == [{"x": 0}, {"x": 1}]
    stalled = sorted(str(w.message) for w in record if "had not exited" in str(w.message))
    assert len(stalled) == 2 and all(
        f"rep_00{i}.json sent its result but had not exited 1 s later" in m
        for i, m in enumerate(stalled)
    )
    assert time.monotonic() - start < 60


def _rollouts(x: int) -> dict:
    """Uses the simulator's forked worker pool, as a repetition's cost evaluation does."""
    from torchpromp.sim.parallel import _POOLS, parallel_map

    values = parallel_map(abs, [-1, -2, -3], n_workers=2)
    return {"x": x, "values": values, "pools": len(_POOLS)}


def test_a_repetition_ends_its_simulator_pool(tmp_path, monkeypatch):
    from torchpromp.experiments import runner

    monkeypatch.setattr(runner, "_EXIT_GRACE_S", 5.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # the worker exits within the grace period
        results = ex.run_tasks([ex.Job(_rollouts, {"x": 0}, tmp_path / "rep.json")], progress=False)
    assert results == [{"x": 0, "values": [1, 2, 3], "pools": 1}]


def test_close_pools_ends_the_pool_workers():
    from torchpromp.sim import parallel

    assert parallel.parallel_map(abs, [-1, -2], n_workers=2) == [1, 2]
    processes = list(parallel._POOLS[2]._processes.values())
    parallel.close_pools()
    assert parallel._POOLS == {} and not any(p.is_alive() for p in processes)


def test_checkpoint_replaced_by_a_folder_is_set_aside(tmp_path):
    tasks = _tasks(tmp_path)
    tasks[1].path.mkdir(parents=True)
    (tasks[1].path / "junk").write_text("x")
    with pytest.warns(
        CheckpointWarning, match=r"rep_001.json is a folder.*set aside as rep_001.json.damaged-"
    ):
        results = ex.run_tasks(tasks, progress=False, isolate=False)
    assert results == _expected()
    assert tasks[1].path.is_file()
    assert [p.name for p in tmp_path.glob("rep_001.json.damaged-*/junk")] == ["junk"]


@pytest.mark.slow
def test_ray_error_inside_a_repetition_reaches_the_caller_once(tmp_path, ray_cluster):
    log = tmp_path / "calls.log"
    tasks = _tasks(tmp_path / "e", 1, fn=_fail, log=str(log))
    with pytest.raises(ValueError) as info:
        ex.run_tasks(tasks, jobs=2, backend="ray", progress=False)
    assert str(info.value) == "grid must be an integer >= 2; got 1"
    assert str(tasks[0].path) in info.value.__notes__[0] and "in _fail" in info.value.__notes__[1]
    assert log.read_text().split() == ["0"]  # Ray does not retry it


_REPRODUCE_SCRIPT = """
import sys
from torchpromp.experiments import reproduce
if __name__ == "__main__":
    reproduce("fig4", out=sys.argv[1], quick=True, reps=1, task_grid=1, progress=False, backend=sys.argv[2])
"""


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["joblib", "ray"])
def test_reproduce_shows_the_error_of_its_repetition(tmp_path, backend):
    """The issue's example, as a user runs it: a guarded script, the real error on stderr."""
    if backend == "ray":
        pytest.importorskip("ray")
    script = tmp_path / "fig.py"
    script.write_text(_REPRODUCE_SCRIPT)
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    proc = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "out"), backend],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 1
    assert "ValueError: grid must be an integer >= 2; got 1" in proc.stderr
    assert "died" not in proc.stderr
