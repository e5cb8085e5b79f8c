"""Self-describing, verified checkpoints of finished repetitions.

A checkpoint is a JSON envelope::

    {"format": "torchpromp.checkpoint", "version": 2, "code_version": "0.1.0+src.1a2b…",
     "task": {"fn": "module.function", "kwargs": {...}}, "result": {...}, "sha256": "…"}

``sha256`` covers everything else in the envelope (canonical JSON), so a truncated, bit-flipped
or hand-edited checkpoint is detected. :func:`read_checkpoint` accepts a checkpoint only when it is
intact, was made for the same task (function and arguments) and by the same code version;
anything else raises :class:`CheckpointProblem`, and the runner sets the file aside
(:func:`set_aside`) and recomputes the repetition. Results of different code versions are thus
never mixed: a run's results always come from the code that runs it.

The code version (:func:`code_version`) is the package version plus a hash of the package's own
files (sources and packaged data), not the git commit: a commit that touches only docs, tests or
results keeps every checkpoint valid, while any change to ``torchpromp/`` retires them.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

from .._io import atomic_write

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "CheckpointProblem",
    "CheckpointWarning",
    "code_version",
    "read_checkpoint",
    "set_aside",
    "source_hash",
    "task_identity",
    "write_checkpoint",
]

CHECKPOINT_FORMAT = "torchpromp.checkpoint"
CHECKPOINT_VERSION = 2
_PACKAGE = Path(__file__).resolve().parents[1]


class CheckpointWarning(RuntimeWarning):
    """A checkpoint was damaged, foreign or of another code version and has been set aside."""


class CheckpointProblem(Exception):
    """Why a checkpoint cannot be reused; ``reason`` is ``"damaged"``, ``"foreign"`` or ``"stale"``."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@lru_cache(maxsize=1)
def source_hash() -> str:
    """SHA-256 over the relative paths and bytes of every file of the installed package.

    Byte-code caches (``__pycache__``, ``*.pyc``) are skipped; everything else under
    ``torchpromp/`` (modules and packaged data) counts.
    """
    digest = hashlib.sha256()
    files = sorted(
        p
        for p in _PACKAGE.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"
    )
    for path in files:
        digest.update(path.relative_to(_PACKAGE).as_posix().encode() + b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()


def code_version() -> str:
    """``"<package version>+src.<first 12 hex digits of source_hash()>"``."""
    from .._version import __version__

    return f"{__version__}+src.{source_hash()[:12]}"


def _canonical(payload: Any) -> bytes:
    return json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=True).encode()


def jsonable(value: Any) -> Any:
    """``value`` after a JSON round trip (tuples become lists, numpy scalars Python numbers)."""
    return json.loads(json.dumps(value, allow_nan=True, default=_default))


def _default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"a checkpointed value must be JSON-serialisable; got {type(value).__name__}")


def task_identity(fn: Callable, kwargs: dict) -> dict:
    """The JSON description of a task that its checkpoint must match: function and arguments."""
    return {"fn": f"{fn.__module__}.{fn.__qualname__}", "kwargs": jsonable(kwargs)}


def _digest(envelope: dict) -> str:
    return hashlib.sha256(
        _canonical({k: v for k, v in envelope.items() if k != "sha256"})
    ).hexdigest()


def write_checkpoint(path: Path, identity: dict, result: dict, version: str) -> dict:
    """Write ``result`` atomically with its task, code version and hash; return it as read back."""
    result = jsonable(result)
    envelope = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "code_version": version,
        "task": identity,
        "result": result,
    }
    envelope["sha256"] = _digest(envelope)
    with atomic_write(path) as handle:
        handle.write(json.dumps(envelope, indent=1, allow_nan=True))
    return result


def read_checkpoint(path: Path, identity: dict, version: str) -> dict:
    """The result stored at ``path`` if it is intact and matches task and code version.

    Raises
    ------
    FileNotFoundError
        No checkpoint at ``path``.
    CheckpointProblem
        The file is damaged (a folder, not text, truncated, hash mismatch), foreign (another format or
        task) or stale (another code version); the message names the file and the fault.
    """
    try:
        text = Path(path).read_text()
    except UnicodeDecodeError as exc:
        raise CheckpointProblem("damaged", f"checkpoint {path} is not text ({exc.reason})") from exc
    except IsADirectoryError:
        raise CheckpointProblem("damaged", f"checkpoint {path} is a folder, not a file") from None
    try:
        envelope = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CheckpointProblem(
            "damaged",
            f"checkpoint {path} is truncated or not JSON ({exc.msg} at "
            f"character {exc.pos} of {len(text)})",
        ) from exc
    if not isinstance(envelope, dict) or envelope.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointProblem(
            "foreign",
            f"checkpoint {path} is not a {CHECKPOINT_FORMAT} file "
            "(an older torchpromp or another program wrote it)",
        )
    if envelope.get("version") != CHECKPOINT_VERSION:
        raise CheckpointProblem(
            "foreign",
            f"checkpoint {path} has format version "
            f"{envelope.get('version')!r}, not {CHECKPOINT_VERSION}",
        )
    if envelope.get("sha256") != _digest(envelope) or not isinstance(envelope.get("result"), dict):
        raise CheckpointProblem(
            "damaged", f"checkpoint {path} fails its content hash (damaged or edited by hand)"
        )
    if envelope.get("task") != identity:
        raise CheckpointProblem(
            "foreign", f"checkpoint {path} was made for another task or other settings"
        )
    if envelope.get("code_version") != version:
        raise CheckpointProblem(
            "stale",
            f"checkpoint {path} was made by code version "
            f"{envelope.get('code_version')}, not {version}",
        )
    return envelope["result"]


def set_aside(path: Path, problem: CheckpointProblem) -> Path:
    """Rename a checkpoint that cannot be reused to ``<name>.<reason>-<ns>`` and warn, naming both."""
    path = Path(path)
    target = path.with_name(f"{path.name}.{problem.reason}-{time.time_ns()}")
    os.replace(path, target)
    warnings.warn(
        f"{problem}; set aside as {target.name} and recomputed", CheckpointWarning, stacklevel=3
    )
    return target
