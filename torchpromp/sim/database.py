"""Demonstration databases on disk, shared by every task (docs/simulator.md#the-demonstration-database).

Files are ``.npz`` archives holding the arrays and a JSON header with the format version, the
generation settings and a SHA-256 checksum of the arrays. They are written to a temporary file
and moved into place with :func:`os.replace` (a reader never sees a half-written file), and every
load verifies version and checksum: a corrupt or truncated file raises :class:`DatabaseError`
(a cached named database is then regenerated with a warning, :func:`cached_database`).
Generation runs in chunks, each checkpointed the same way, so an interrupted run resumes
(:func:`generate_in_chunks`). The Panda's databases are made in
:mod:`torchpromp.sim.panda.database`, the xArm's in :mod:`torchpromp.sim.xarm.database`.

Examples
--------
>>> from torchpromp.sim import load_database, read_database, save_database
>>> db = load_database("small")
>>> import tempfile, os; path = os.path.join(tempfile.mkdtemp(), "db.npz")
>>> len(read_database(save_database(db, path))) == len(db)
True
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from filelock import FileLock
from tqdm.auto import tqdm

from .._io import atomic_write
from .._validation import check_int

__all__ = [
    "FORMAT_VERSION",
    "Database",
    "DatabaseError",
    "cache_dir",
    "cached_database",
    "generate_in_chunks",
    "read_database",
    "save_database",
]

FORMAT_VERSION = 1
_ARRAYS = ("trajectories", "commands", "goals", "targets", "kinds")


class DatabaseError(ValueError):
    """A database file is missing, truncated, corrupt or of another format version."""


@dataclasses.dataclass(frozen=True)
class Database:
    """Oracle demonstrations of a task (the Panda throw, or the xArm reach of
    :mod:`torchpromp.sim.xarm.database`).

    Attributes
    ----------
    trajectories: (N, T, D) float64
        Recorded states per step (Panda: 7 joint angles and the can's xyz; xArm: 6 joint angles
        and the tool point's xyz).
    goals: (N, q) float64
        The outcome each demo reached (Panda: final can xy; xArm: final tool xyz).
    kinds: (N,) numpy str array
        The oracle's kind of movement (``"place"`` / ``"throw"``; ``"reach"``).
    targets: (N, q) float64
        The goals the oracle was asked for (``goals - targets`` is its error).
    commands: (N, T, J) float64
        The commanded joint trajectories.
    seed:
        Seed it was generated from.
    meta:
        Generation record (e.g. ``generation_seconds``, ``n_workers``).
    """

    trajectories: torch.Tensor
    goals: torch.Tensor
    kinds: np.ndarray
    targets: torch.Tensor
    commands: torch.Tensor
    seed: int = 0
    meta: dict = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.trajectories.shape[0])

    @property
    def errors(self) -> torch.Tensor:
        """(N,) oracle error: distance between reached and asked goals (m)."""
        return (self.goals - self.targets).norm(dim=-1)

    def subset(self, index: Any) -> Database:
        """The demonstrations at ``index`` (int sequence, slice or boolean mask)."""
        index = np.asarray(index) if not isinstance(index, slice) else index
        if isinstance(index, np.ndarray):
            n = len(self)
            if index.dtype == bool:
                if index.shape != (n,):
                    raise ValueError(
                        f"index as a boolean mask must have shape ({n},); got {index.shape}"
                    )
            elif index.size and not np.issubdtype(index.dtype, np.integer):
                raise TypeError(
                    f"index must hold integers, a slice or a boolean mask; got {index.dtype}"
                )
            elif index.size and (index.min() < -n or index.max() >= n):
                raise ValueError(
                    f"index has entries out of range for a database of {n} "
                    f"demonstrations: valid are -{n} … {n - 1}"
                )
        return dataclasses.replace(
            self,
            trajectories=self.trajectories[index],
            goals=self.goals[index],
            kinds=self.kinds[index],
            targets=self.targets[index],
            commands=self.commands[index],
        )


# ---------------------------------------------------------------------------------- storage
def cache_dir() -> Path:
    """``$TORCHPROMP_CACHE`` or ``~/.cache/torchpromp``; a set but empty variable is an error."""
    value = os.environ.get("TORCHPROMP_CACHE")
    if value is None:
        return Path.home() / ".cache" / "torchpromp"
    if not value.strip():
        raise ValueError(
            "TORCHPROMP_CACHE is set but empty; unset it (default ~/.cache/torchpromp) "
            "or name a writable folder"
        )
    return Path(value)


def _writable_folder(folder: Path) -> Path:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise DatabaseError(
            f"the database cache {folder} (TORCHPROMP_CACHE) is not a writable folder "
            f"({exc.strerror or exc}); set TORCHPROMP_CACHE to one"
        ) from exc
    return folder


def _checksum(arrays: dict[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for name in sorted(arrays):
        array = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}:{array.dtype.str}:{array.shape}".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def _write_npz(path: Path, arrays: dict[str, np.ndarray], header: dict[str, Any]) -> None:
    """Atomically write ``arrays`` and a JSON header with version and checksum to ``path``."""
    header = {**header, "format_version": FORMAT_VERSION, "checksum": _checksum(arrays)}
    with atomic_write(path, "wb") as handle:
        np.savez_compressed(handle, header=np.array(json.dumps(header)), **arrays)


def _starts_like_zip(path: Path) -> bool:
    with open(path, "rb") as handle:
        return handle.read(4) == b"PK\x03\x04"


def _read_npz(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read and verify an archive written by :func:`_write_npz`; raise :class:`DatabaseError`."""
    if Path(path).is_file() and not _starts_like_zip(Path(path)):
        raise DatabaseError(
            f"{path} is not a database file (not a .npz archive written by save_database)"
        )
    try:
        with np.load(path, allow_pickle=False) as archive:
            header = json.loads(str(archive["header"]))
            arrays = {name: archive[name] for name in archive.files if name != "header"}
    except (FileNotFoundError, IsADirectoryError) as exc:
        raise DatabaseError(f"no database file at {path}") from exc
    except (
        OSError,
        ValueError,
        KeyError,
        EOFError,
        zipfile.BadZipFile,
        json.JSONDecodeError,
    ) as exc:
        raise DatabaseError(f"database file {path} is truncated or corrupt ({exc})") from exc
    if header.get("format_version") != FORMAT_VERSION:
        raise DatabaseError(
            f"database file {path} has format version {header.get('format_version')}; "
            f"this torchpromp reads version {FORMAT_VERSION}: regenerate it"
        )
    if header.get("checksum") != _checksum(arrays):
        raise DatabaseError(f"database file {path} fails its checksum (corrupt)")
    return arrays, header


def save_database(db: Database, path: str | os.PathLike, dtype: str = "float64") -> Path:
    """Write ``db`` atomically to ``path`` (``.npz``), floats stored as ``dtype``."""
    path = Path(path)
    arrays = {
        "trajectories": db.trajectories.numpy().astype(dtype),
        "commands": db.commands.numpy().astype(dtype),
        "goals": db.goals.numpy().astype(dtype),
        "targets": db.targets.numpy().astype(dtype),
        "kinds": np.asarray(db.kinds, dtype="<U5"),
    }
    _write_npz(path, arrays, {"seed": int(db.seed), "n": len(db), "meta": db.meta})
    return path


def _from_arrays(arrays: dict[str, np.ndarray], header: dict[str, Any]) -> Database:
    tensor = {
        k: torch.from_numpy(np.asarray(arrays[k], dtype=np.float64))
        for k in _ARRAYS
        if k != "kinds"
    }
    return Database(
        tensor["trajectories"],
        tensor["goals"],
        np.asarray(arrays["kinds"]),
        tensor["targets"],
        tensor["commands"],
        int(header.get("seed", 0)),
        dict(header.get("meta", {})),
    )


def _check_arrays(path: Any, arrays: dict[str, np.ndarray]) -> None:
    """Shapes consistent across the arrays (N demos of T steps), finite floats."""
    traj, commands = arrays["trajectories"], arrays["commands"]
    n = traj.shape[0] if traj.ndim else -1
    t = traj.shape[1] if traj.ndim > 1 else -1
    q = arrays["goals"].shape[-1] if arrays["goals"].ndim == 2 else -1
    expected = {
        "trajectories": (n, t, traj.shape[-1] if traj.ndim == 3 else -1),
        "commands": (n, t, commands.shape[-1] if commands.ndim == 3 else -1),
        "goals": (n, q),
        "targets": (n, q),
        "kinds": (n,),
    }
    for name, shape in expected.items():
        if arrays[name].shape != shape or -1 in shape or t < 2:
            raise DatabaseError(
                f"database file {path}: {name} has shape {arrays[name].shape}; expected "
                f"{shape} (trajectories fix N = {n} demos of T = {t} >= 2 steps)"
            )
        if name != "kinds" and not (
            np.issubdtype(arrays[name].dtype, np.floating) and np.isfinite(arrays[name]).all()
        ):
            raise DatabaseError(
                f"database file {path}: {name} holds NaN, infinite or non-float values"
            )


def read_database(path: str | os.PathLike) -> Database:
    """Load a database file, verifying format version, checksum, shapes and finiteness."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike; got {type(path).__name__}")
    arrays, header = _read_npz(Path(path))
    missing = [k for k in _ARRAYS if k not in arrays]
    if missing:
        raise DatabaseError(f"database file {path} lacks the arrays {missing}")
    _check_arrays(path, arrays)
    return _from_arrays(arrays, header)


# ------------------------------------------------------------------------------- generation
def generate_in_chunks(
    n: int,
    make_chunk: Callable[[list[int]], dict[str, np.ndarray]],
    settings: dict[str, Any],
    *,
    chunk_size: int = 20,
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool = True,
    desc: str = "oracle demonstrations",
) -> dict[str, np.ndarray]:
    """Run ``make_chunk(indices)`` over ``range(n)`` in chunks and concatenate its arrays.

    Each chunk's arrays are checkpointed atomically in ``checkpoint_dir`` (if given) with
    ``settings`` in the header; a checkpoint with the same settings is reused, so an interrupted
    generation resumes. ``progress`` shows a tqdm bar.
    """
    chunk_size = check_int(chunk_size, "chunk_size") or 1
    parts: list[dict[str, np.ndarray]] = []
    with tqdm(total=n, desc=desc, disable=not progress) as bar:
        for start in range(0, n, chunk_size):
            chunk = list(range(start, min(n, start + chunk_size)))
            path = (
                Path(checkpoint_dir) / f"chunk_{start // chunk_size:05d}.npz"
                if checkpoint_dir
                else None
            )
            arrays = _load_chunk(path, {**settings, "start": start, "chunk": len(chunk)})
            if arrays is None:
                arrays = make_chunk(chunk)
                if path is not None:
                    _write_npz(path, arrays, {**settings, "start": start, "chunk": len(chunk)})
            parts.append(arrays)
            bar.update(len(chunk))
    return {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}


def _load_chunk(path: Path | None, header: dict[str, Any]) -> dict[str, np.ndarray] | None:
    if path is None or not path.exists():
        return None
    try:
        arrays, stored = _read_npz(path)
    except DatabaseError:
        return None  # a damaged checkpoint is simply recomputed
    n = header["chunk"]
    ok = (
        bool(arrays)
        and all(a.ndim >= 1 and a.shape[0] == n for a in arrays.values())
        and all(
            np.isfinite(a).all() for a in arrays.values() if np.issubdtype(a.dtype, np.floating)
        )
    )
    return arrays if ok and all(stored.get(k) == v for k, v in header.items()) else None


def cached_database(
    paths: tuple[Path, ...],
    oracle_version: int,
    generate: Callable[[], Database],
    dtype: str = "float64",
) -> Database:
    """The first of ``paths`` that holds a valid database of ``oracle_version``, else a new one.

    A new database comes from ``generate()`` (which may checkpoint into ``paths[-1]`` with the
    suffix ``.chunks``), is written atomically to ``paths[-1]`` with floats as ``dtype`` and read
    back. Files that fail to load or come from another oracle version are named in a
    ``RuntimeWarning`` before regenerating.
    """
    problems: list[str] = []
    db = _first_valid(paths, oracle_version, problems)
    if db is not None:
        return db
    target = paths[-1]
    _writable_folder(target.parent)
    # one process builds, the others wait for it: no double build, no shared chunks deleted
    with FileLock(target.with_name(f".{target.name}.lock")):
        db = _first_valid((target,), oracle_version, [])
        if db is not None:
            return db
        if problems:
            warnings.warn(f"{'; '.join(problems)}; regenerating", RuntimeWarning, stacklevel=3)
        db = generate()
        save_database(db, target, dtype)
        shutil.rmtree(target.with_suffix(".chunks"), ignore_errors=True)
        return read_database(target)


def _first_valid(paths, oracle_version: int, problems: list[str]) -> Database | None:
    for path in paths:
        if path.exists():
            try:
                db = read_database(path)
            except DatabaseError as exc:
                problems.append(str(exc))
                continue
            if db.meta.get("oracle_version") == oracle_version:
                return db
            problems.append(
                f"{path} was made by oracle version {db.meta.get('oracle_version')}, "
                f"not {oracle_version}"
            )
    return None
