"""Shared helpers for the benchmark scripts: timing, machine description, result files.

Every benchmark script prints a markdown table and writes it, with the date, the machine and the
package versions, to ``benchmarks/results/<name>.md``; ``python benchmarks/make_results.py`` joins
those files into ``benchmarks/RESULTS.md``. No figure in RESULTS.md is ever typed by hand.
"""

from __future__ import annotations

import datetime as _dt
import importlib
import os
import platform
import time
from pathlib import Path
from typing import Callable, Sequence

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def machine_description() -> str:
    try:
        import torch

        threads = torch.get_num_threads()
    except ImportError:  # pragma: no cover
        threads = "?"
    return f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, torch threads {threads}, Python {platform.python_version()}".replace(
        "  ", " "
    )


def versions(
    packages: Sequence[str] = ("torch", "numpy", "sklearn", "botorch", "hyperopt", "pybullet"),
) -> str:
    out = []
    for name in packages:
        try:
            out.append(f"{name} {importlib.import_module(name).__version__}")
        except Exception:  # noqa: BLE001 - a missing optional package is simply not listed
            continue
    return ", ".join(out)


def best_time(fn: Callable[[], object], repeat: int = 3, number: int | str = 1) -> float:
    """Best wall time in seconds per call of ``fn``: ``number`` calls per repetition, best of
    ``repeat`` repetitions. ``number="auto"`` times calls of well under a millisecond as ``timeit``
    does: after one warm-up call, as many calls per repetition as fill about 20 ms (at least one)."""
    if number == "auto":
        start = time.perf_counter()
        fn()
        number = max(1, min(10_000, int(0.02 / max(time.perf_counter() - start, 1e-7))))
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - start) / number)
    return best


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    def fmt(v: object) -> str:
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def write_result(name: str, title: str, body: str, command: str | None = None) -> Path:
    """Write one benchmark's section (atomically) and print it; ``command`` reproduces it
    (default ``python benchmarks/<name>.py``)."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    text = (
        f"## {title}\n\n_Run {stamp} on {machine_description()}; {versions()}._\n\n"
        f"Command: `{command or f'python benchmarks/{name}.py'}`\n\n{body}\n"
    )
    path = RESULTS_DIR / f"{name}.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    print(text)
    return path
