"""Atomic file writes: a reader never sees a half-written model, database, checkpoint or table."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO


@contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **open_kwargs) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success flush, fsync and ``os.replace`` it there.

    On any error the temporary file is removed and ``path`` keeps its previous content. An
    ``OSError`` that names no file (a full disk: ``ENOSPC``, ``EFBIG``) is raised again as the same
    ``OSError`` type and errno with ``filename = path``, so that its message names the file.
    Text modes write UTF-8 unless ``encoding`` is given.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if "b" not in mode:
        open_kwargs.setdefault("encoding", "utf-8")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.errno is not None and exc.filename in (None, tmp):
            raise OSError(exc.errno, exc.strerror or str(exc), os.fspath(path)) from exc
        raise


def save_figure(fig, path: str | os.PathLike, **savefig_kwargs) -> Path:
    """``fig.savefig`` through :func:`atomic_write`: never half a picture, a failure names the file.

    The format follows the file's suffix (``.png``, ``.pdf``, ``.svg``); ``savefig_kwargs`` go to
    ``matplotlib.figure.Figure.savefig``.
    """
    path = Path(path)
    with atomic_write(path, "wb") as handle:
        fig.savefig(handle, format=path.suffix[1:] or "png", **savefig_kwargs)
    return path
