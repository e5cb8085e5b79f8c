"""Progress for long jobs: a tqdm bar with ETA that keeps ticking, and rows streamed above it.

A job that only advances its bar every 20 s looks dead in between; :class:`Progress` refreshes the
bar (elapsed time, ETA, current stage) once a second from a daemon thread, and :meth:`Progress.row`
prints a table row above the bar as soon as it exists. When the bar's stream is not a terminal (a
log file, a pipe, CI) there is no bar: each step and each new stage is one plain line instead, with
no carriage returns.

Examples
--------
>>> import sys
>>> from torchpromp._progress import Progress
>>> with Progress(total=2, desc="demo", unit="iteration", file=sys.stdout) as p:  # doctest: +ELLIPSIS
...     for i in range(2):
...         p.stage(f"iteration {i}: refitting")
...         p.row(f"row {i}")
...         p.advance()
demo: iteration 0: refitting
row 0
demo: 1/2 iteration, ... elapsed, ETA ...
demo: iteration 1: refitting
row 1
demo: 2/2 iteration, ... elapsed, ETA ...
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, TextIO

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


def format_table_row(
    values: Sequence[Any], widths: Sequence[int], specs: Sequence[str] | None = None
) -> str:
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
    file:
        Stream of the bar (default ``sys.stderr``).
    plain:
        Plain lines instead of a bar: one per step and one per new stage, no ``\\r`` (default:
        when ``file`` is not a terminal).
    """

    def __init__(
        self,
        total: int | None,
        desc: str = "",
        unit: str = "it",
        echo: Callable[[str], None] | None = None,
        disable: bool = False,
        interval: float = 1.0,
        leave: bool = True,
        initial: int = 0,
        file: TextIO | None = None,
        plain: bool | None = None,
    ) -> None:
        from tqdm.auto import tqdm

        self._tqdm = tqdm
        self._file = file if file is not None else sys.stderr
        isatty = getattr(self._file, "isatty", None)
        self.plain = (not (isatty and isatty())) if plain is None else bool(plain)
        fmt = (
            "{l_bar}{bar}| {n_fmt}/{total_fmt} {unit} [{elapsed} elapsed, ETA {remaining}]{postfix}"
            if total is not None
            else "{desc}: {elapsed} elapsed{postfix}"
        )
        self.bar = tqdm(
            total=total,
            desc=desc,
            unit=unit,
            disable=disable or self.plain,
            file=self._file,
            dynamic_ncols=True,
            leave=leave,
            bar_format=fmt,
            initial=initial,
        )
        self._lines = not disable and self.plain  # plain mode's own lines
        self._desc, self._unit, self._total = desc, unit, total
        self._initial = self._n = initial
        self._started = time.monotonic()
        self._stage = ""
        self._echo = echo or print
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = None
        if not disable and not self.plain:
            self._thread = threading.Thread(target=self._beat, args=(interval,), daemon=True)
            self._thread.start()

    def _beat(self, interval: float) -> None:
        while not self._stop.wait(interval):
            with self._lock:
                self.bar.refresh()

    def _line(self, text: str) -> None:
        print(f"{self._desc}: {text}" if self._desc else text, file=self._file, flush=True)

    def stage(self, text: str) -> None:
        """Show what is running now after the bar (e.g. ``"iteration 3: task cost"``)."""
        with self._lock:
            if self._lines and text and text != self._stage:
                self._line(text)
            self._stage = text
            self.bar.set_postfix_str(text, refresh=True)

    def advance(self, n: int = 1) -> None:
        with self._lock:
            self._n += n
            self.bar.update(n)
            if self._lines:
                self._line(self._count())

    def _count(self) -> str:
        fmt = self._tqdm.format_interval
        elapsed = time.monotonic() - self._started
        if self._total is None:
            return f"{self._n} {self._unit}, {fmt(elapsed)} elapsed"
        done = self._n - self._initial
        eta = fmt(elapsed / done * max(self._total - self._n, 0)) if done > 0 else "?"
        return f"{self._n}/{self._total} {self._unit}, {fmt(elapsed)} elapsed, ETA {eta}"

    def row(self, line: str) -> None:
        """Print ``line`` above the bar, now."""
        with self._lock, self._tqdm.external_write_mode(file=self._file):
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
