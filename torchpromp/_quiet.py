"""Keep C-level chatter of third-party libraries (pybullet's ``argv[0]=`` banner) off the terminal."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator

__all__ = ["silenced_fds"]


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no libc symbol table (unusual platforms): best effort
        pass


@contextlib.contextmanager
def silenced_fds(*fds: int) -> Iterator[None]:
    """Point the OS-level file descriptors ``fds`` (default: 1, stdout) at ``/dev/null`` meanwhile.

    Unlike ``contextlib.redirect_stdout`` this also silences ``printf`` from C extensions. C stdio
    buffers are flushed before the descriptors are restored, so nothing printed inside leaks later.
    """
    fds = fds or (1,)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        yield
        return
    try:
        for fd in fds:
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:  # fd not open (e.g. a daemon without stdout): nothing to silence
                continue
            os.dup2(devnull, fd)
        yield
    finally:
        _flush_c_stdio()
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
