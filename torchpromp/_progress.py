"""Progress for long jobs: a tqdm bar with ETA that keeps ticking, and rows streamed above it.

A job that only advances its bar every 20 s looks dead in between; :class:`Progress` refreshes the
bar (elapsed time, ETA, current stage) once a second from a daemon thread, and :meth:`Progress.row`
prints a table row above the bar as soon as it exists.

Example
-------
>>> with Progress(total=3, desc="demo") as p:          # doctest: +SKIP
...     for i in range(3):
...         p.stage(f"iteration {i}: refitting")
...         p.row(f"{i:>4}")
...         p.advance()
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["Progress", "format_table_row", "format_cell"]

MISSING = "-"


def format_cell(value: Any, width: int, spec: str = ".4g") -> str:
    """One right-aligned cell: floats with ``spec``, ``None`` as ``-`` (never the word ``None``)."""
    if value is None:
        text = MISSING
    elif isinstance(value, float):
        text = format(value, spec)
    else:
        text = str(value)
    return text.rjust(width)


def format_table_row(values: Sequence[Any], widths: Sequence[int], specs: Sequence[str] | None = None) -> str:
    """Cells of one row joined by ``" | "``."""
    specs = specs or [".4g"] * len(values)
    return " | ".join(format_cell(v, w, s) for v, w, s in zip(values, widths, specs))


class Progress:
    """A tqdm bar on stderr that refreshes every ``interval`` seconds, plus streamed output rows.

    Parameters
    ----------
    total:
        Number of steps (``None``: unknown, no ETA).
    desc:
        Text before the bar.
    unit:
        Name of one step (``"it"``, ``"rollout"``, …).
    echo:
        Prints one line of output (rows); default ``print`` to stdout.
    disable:
        No bar (rows are still printed).
    interval:
        Seconds between heartbeat refreshes.
    leave:
        Keep the finished bar on screen.
    initial:
        Steps already done (resumed jobs).
    """

    def __init__(self, total: int | None, desc: str = "", unit: str = "it",
                 echo: Callable[[str], None] | None = None, disable: bool = False,
                 interval: float = 1.0, leave: bool = True, initial: int = 0) -> None:
        from tqdm.auto import tqdm

        self._tqdm = tqdm
        fmt = ("{l_bar}{bar}| {n_fmt}/{total_fmt} {unit} [{elapsed} elapsed, ETA {remaining}]{postfix}"
               if total is not None else "{desc}: {elapsed} elapsed{postfix}")
        self.bar = tqdm(total=total, desc=desc, unit=unit, disable=disable, file=sys.stderr,
                        dynamic_ncols=True, leave=leave, bar_format=fmt, initial=initial)
        self._echo = echo or print
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = None
        if not disable:
            self._thread = threading.Thread(target=self._beat, args=(interval,), daemon=True)
            self._thread.start()

    def _beat(self, interval: float) -> None:
        while not self._stop.wait(interval):
            with self._lock:
                self.bar.refresh()

    def stage(self, text: str) -> None:
        """Show what is running now after the bar (e.g. ``"iteration 3: task cost"``)."""
        with self._lock:
            self.bar.set_postfix_str(text, refresh=True)

    def advance(self, n: int = 1) -> None:
        with self._lock:
            self.bar.update(n)

    def row(self, line: str) -> None:
        """Print ``line`` above the bar, now."""
        with self._lock, self._tqdm.external_write_mode(file=sys.stderr):
            self._echo(line)
            sys.stdout.flush()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            self.bar.set_postfix_str("", refresh=False)
            self.bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
