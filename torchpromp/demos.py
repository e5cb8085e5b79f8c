"""Reading and writing recorded demonstrations: a folder of CSV files, or one ``.npz`` file.

A demonstration is a table: one row per sample, a time column (seconds, strictly increasing) and
one column per state dimension. Column names ``block.index`` (``arm.0``, ``arm.1``, ``cup.0``)
name the blocks, in order; other names need ``blocks=`` to be given.

CSV folder layout (one file per demonstration, read in sorted file-name order)::

    time,arm.0,arm.1,cup.0
    0.00,0.10,0.20,0.50
    0.01,0.11,0.21,0.50

Examples
--------
>>> import numpy as np, tempfile, torchpromp as tp
>>> demos = tp.demos.Demonstrations([np.zeros((5, 2)), np.ones((7, 2))],
...                                 [np.linspace(0, 1, 5), np.linspace(0, 2, 7)],
...                                 ["arm.0", "arm.1"])
>>> folder = tempfile.mkdtemp()
>>> _ = tp.demos.save_csv_folder(folder, demos)
>>> back = tp.demos.load_csv_folder(folder)
>>> back.blocks, [t.shape for t in back.trajectories]
({'arm': 2}, [(5, 2), (7, 2)])
"""

from __future__ import annotations

import csv
import math
import os
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._io import atomic_write
from .layout import Layout

__all__ = [
    "Demonstrations",
    "blocks_from_columns",
    "load_csv",
    "load_csv_folder",
    "load_npz",
    "save_csv_folder",
    "save_npz",
]

_NPZ_FORMAT = "torchpromp.demos/1"


def blocks_from_columns(columns: Sequence[str]) -> dict[str, int]:
    """Blocks ``{name: size}`` from column names ``name.index`` (contiguous, indices 0, 1, …).

    Raises ``ValueError`` naming the first column that does not fit, with the fix (pass
    ``blocks=``).
    """
    blocks: dict[str, int] = {}
    previous = None
    for j, column in enumerate(columns):
        name, dot, index = column.rpartition(".")
        if not dot or not name or not index.isdigit():
            raise ValueError(
                f"cannot infer blocks from column {j} {column!r}: name columns 'block.index' "
                f"(e.g. 'arm.0', 'arm.1', 'cup.0') or pass blocks={{name: size, ...}}"
            )
        if name != previous and name in blocks:
            raise ValueError(
                f"columns of block {name!r} are not contiguous (column {j} {column!r}); keep each "
                f"block's columns together or pass blocks="
            )
        expected = blocks.get(name, 0)
        if int(index) != expected:
            raise ValueError(f"column {j} {column!r}: expected index {expected} of block {name!r}")
        blocks[name] = expected + 1
        previous = name
    if not blocks:
        raise ValueError("no state columns: a demonstration needs at least one column besides time")
    return blocks


def _check_blocks(blocks: Mapping[str, int], width: int) -> dict[str, int]:
    try:
        blocks = dict(Layout(blocks))
    except TypeError as exc:
        raise ValueError(str(exc)) from None
    if sum(blocks.values()) != width:
        raise ValueError(
            f"blocks {blocks} have {sum(blocks.values())} dimensions but the demonstrations have "
            f"{width} state columns"
        )
    return blocks


def _float_array(value, name: str) -> np.ndarray:
    """``value`` as a float64 array, or a ``TypeError`` naming ``name``."""
    try:
        out = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(
            f"{name} must be an array of numbers; got {type(value).__name__} ({exc})"
        ) from None
    return out


@dataclass
class Demonstrations:
    """Recorded demonstrations: ``N`` tables of possibly different lengths.

    Attributes
    ----------
    trajectories:
        ``N`` float64 arrays ``(T_i, D)``.
    times:
        ``N`` strictly increasing arrays ``(T_i,)`` (seconds), or ``None``.
    columns:
        ``D`` state column names.
    blocks:
        Ordered ``{name: size}`` summing to ``D``; inferred from ``columns`` when not given.
    names:
        One identifier per demonstration (the file name for CSV folders).
    """

    trajectories: list[np.ndarray]
    times: list[np.ndarray] | None
    columns: list[str]
    blocks: dict[str, int] = field(default_factory=dict)
    names: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.columns = [str(c) for c in self.columns]
        self.trajectories = [
            _float_array(t, f"trajectories[{i}]") for i, t in enumerate(self.trajectories)
        ]
        for i, traj in enumerate(self.trajectories):
            if traj.ndim != 2 or traj.shape[1] != len(self.columns):
                raise ValueError(
                    f"trajectories[{i}] must have shape (T_i, {len(self.columns)}) (one column per "
                    f"name in columns); got {traj.shape}"
                )
            bad = np.argwhere(~np.isfinite(traj))
            if len(bad):
                row, col = bad[0]
                raise ValueError(
                    f"trajectories[{i}] holds {traj[row, col]} at sample {row}, column "
                    f"{self.columns[col]!r}: samples must be finite numbers"
                )
        if self.times is not None:
            if len(self.times) != len(self.trajectories):
                raise ValueError(
                    f"times must hold one array per demonstration ({len(self.trajectories)}); got "
                    f"{len(self.times)}"
                )
            self.times = [_float_array(t, f"times[{i}]") for i, t in enumerate(self.times)]
            for i, (t, traj) in enumerate(zip(self.times, self.trajectories)):
                if t.shape != (traj.shape[0],):
                    raise ValueError(
                        f"times[{i}] must have shape ({traj.shape[0]},); got {t.shape}"
                    )
                bad = np.flatnonzero(~np.isfinite(t))
                if len(bad):
                    raise ValueError(
                        f"times[{i}] holds {t[bad[0]]} at sample {bad[0]}: time stamps must be "
                        f"finite seconds"
                    )
                back = np.flatnonzero(np.diff(t) <= 0)
                if len(back):
                    k = back[0]
                    raise ValueError(
                        f"times[{i}] must be strictly increasing (seconds); sample {k + 1} is "
                        f"{float(t[k + 1])!r} after {float(t[k])!r}"
                    )
        self.blocks = (
            blocks_from_columns(self.columns)
            if not self.blocks
            else _check_blocks(self.blocks, len(self.columns))
        )
        if not self.names:
            self.names = [f"demo_{i:03d}" for i in range(len(self.trajectories))]
        if len(self.names) != len(self.trajectories):
            raise ValueError(f"names must hold one name per demonstration; got {len(self.names)}")

    def __len__(self) -> int:
        return len(self.trajectories)

    @property
    def n_dims(self) -> int:
        return len(self.columns)


# ---------------------------------------------------------------------- CSV
def load_csv(
    path: str | os.PathLike, time_column: str = "time"
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """One demonstration from a CSV file: ``(times (T,), values (T, D), columns)``.

    The file is read as UTF-8; a leading byte-order mark (as spreadsheet programs write) is
    skipped.

    Raises
    ------
    ValueError
        Naming the file and line: not UTF-8 text, no header / time column, a row of the wrong
        length, a value that is not a finite number, time stamps that do not increase, fewer than
        2 rows.
    """
    path = Path(path)
    try:
        return _read_csv(path, time_column)
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{path}: not UTF-8 text (byte {exc.object[exc.start : exc.start + 1]!r} cannot be "
            f"decoded); save the file as UTF-8 CSV"
        ) from None


def _read_csv(path: Path, time_column: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    with open(path, newline="", encoding="utf-8-sig") as handle:
        reader = csv.reader(handle)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise ValueError(
                f"{path}: the file is empty; line 1 must be a header such as "
                f"'{time_column},arm.0,arm.1'"
            ) from None
        if time_column not in header:
            raise ValueError(f"{path}, line 1: no {time_column!r} column in the header {header}")
        if len(set(header)) != len(header):
            raise ValueError(f"{path}, line 1: repeated column names in the header {header}")
        t_col = header.index(time_column)
        columns = [h for j, h in enumerate(header) if j != t_col]
        rows, stamps = [], []
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not cell.strip() for cell in row):
                continue  # blank lines are allowed
            if len(row) != len(header):
                raise ValueError(
                    f"{path}, line {line_no}: {len(row)} fields, but the header has {len(header)}"
                )
            values = []
            for j, cell in enumerate(row):
                try:
                    value = float(cell)
                except ValueError:
                    raise ValueError(
                        f"{path}, line {line_no}: column {header[j]!r} holds {cell.strip()!r}, "
                        f"which is not a number"
                    ) from None
                if not math.isfinite(value):
                    raise ValueError(
                        f"{path}, line {line_no}: column {header[j]!r} is {cell.strip()!r}; "
                        f"values must be finite"
                    )
                values.append(value)
            t = values.pop(t_col)
            if stamps and t <= stamps[-1]:
                raise ValueError(
                    f"{path}, line {line_no}: time {t!r} does not exceed the previous row's "
                    f"{stamps[-1]!r}; time stamps must be strictly increasing"
                )
            stamps.append(t)
            rows.append(values)
    if len(rows) < 2:
        raise ValueError(f"{path}: {len(rows)} data row(s); a demonstration needs at least 2")
    return (
        np.asarray(stamps),
        np.asarray(rows, dtype=np.float64).reshape(len(rows), len(columns)),
        columns,
    )


def load_csv_folder(
    folder: str | os.PathLike,
    time_column: str = "time",
    blocks: Mapping[str, int] | None = None,
    pattern: str = "*.csv",
) -> Demonstrations:
    """All demonstrations of a folder, one CSV file each, in sorted file-name order.

    Parameters
    ----------
    folder:
        Directory holding the files.
    time_column:
        Name of the time column (seconds).
    blocks:
        ``{name: size}`` in column order; inferred from ``block.index`` column names when omitted.
    pattern:
        Glob of the files to read.

    Raises
    ------
    ValueError
        No files; a bad file (its name and line, see :func:`load_csv`); a file whose columns differ
        from those most files share (the first file's on a tie).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder} is not a directory")
    files = sorted(folder.glob(pattern))
    if not files:
        raise ValueError(f"{folder} holds no files matching {pattern!r}")
    read = [load_csv(path, time_column) for path in files]
    headers = [tuple(cols) for _, _, cols in read]
    # the columns most files share (the first file's on a tie) are the reference, so that the odd
    # file out is blamed, whichever name it sorts under
    columns = max(dict.fromkeys(headers), key=headers.count)
    for path, cols in zip(files, headers):
        if cols != columns:
            agree = [f.name for f, c in zip(files, headers) if c == columns]
            shown = ", ".join(agree[:3]) + (f" and {len(agree) - 3} more" if len(agree) > 3 else "")
            raise ValueError(
                f"{path}, line 1: columns {list(cols)} differ from {shown} ({list(columns)}); "
                f"every file of the folder needs the same columns"
            )
    return Demonstrations(
        [v for _, v, _ in read],
        [t for t, _, _ in read],
        list(columns),
        dict(blocks or {}),
        [p.name for p in files],
    )


def _format(value: float) -> str:
    return repr(float(value))  # shortest round-trip representation


def save_csv_folder(
    folder: str | os.PathLike,
    demos: Demonstrations,
    time_column: str = "time",
    prefix: str = "demo_",
) -> list[Path]:
    """Write one CSV file per demonstration (``prefix000.csv`` …, UTF-8, atomically); values
    round-trip exactly.

    Without ``demos.times`` each demo is stamped ``0, 1, …, T_i - 1``. A failed write (a full
    disk) raises an ``OSError`` naming the file; the files written before it stay.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, traj in enumerate(demos.trajectories):
        t = np.arange(traj.shape[0], dtype=np.float64) if demos.times is None else demos.times[i]
        path = folder / f"{prefix}{i:03d}.csv"
        with atomic_write(path, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow([time_column, *demos.columns])
            for stamp, row in zip(t, traj):
                writer.writerow([_format(stamp), *(_format(v) for v in row)])
        paths.append(path)
    return paths


# ---------------------------------------------------------------------- NPZ
def save_npz(path: str | os.PathLike, demos: Demonstrations) -> Path:
    """Write demonstrations to one ``.npz`` file (plain arrays, no pickle), atomically.

    A failed write (a full disk) raises an ``OSError`` naming the file and leaves any previous
    file at ``path`` intact.
    """
    path = Path(path)
    arrays: dict[str, np.ndarray] = {
        "format": np.array(_NPZ_FORMAT),
        "columns": np.array(demos.columns, dtype=str),
        "block_names": np.array(list(demos.blocks), dtype=str),
        "block_sizes": np.array(list(demos.blocks.values()), dtype=np.int64),
        "names": np.array(demos.names, dtype=str),
        "has_times": np.array(demos.times is not None),
    }
    for i, traj in enumerate(demos.trajectories):
        arrays[f"demo_{i}"] = traj
        if demos.times is not None:
            arrays[f"time_{i}"] = demos.times[i]
    with atomic_write(path, "wb") as handle:
        np.savez(handle, **arrays)
    return path


# What np.load and reading a member raise for a damaged file (zip, zlib and .npy errors).
_NPZ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error)


def _npz_array(path: Path, data, key: str, kind: str) -> np.ndarray:
    """``data[key]``, checked to be of ``kind`` (``"number"`` or ``"text"``); errors name the key."""
    try:
        array = data[key]
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise ValueError(
                f"{path}: array {key!r} holds Python objects, which are not read (no pickle); "
                f"save_npz writes numbers and text only"
            ) from None
        raise ValueError(f"{path}: array {key!r} is damaged ({exc})") from exc
    except _NPZ_ERRORS as exc:
        raise ValueError(f"{path}: array {key!r} is truncated or damaged ({exc})") from exc
    if kind == "number":
        valid = np.issubdtype(array.dtype, np.number) or array.dtype == np.bool_
    else:
        valid = array.dtype.kind == "U"
    if not valid:
        raise ValueError(f"{path}: array {key!r} has dtype {array.dtype}; expected {kind}s")
    return array


def load_npz(path: str | os.PathLike) -> Demonstrations:
    """Read demonstrations written by :func:`save_npz`; a bad file raises ``ValueError`` naming it
    and the key (a truncated or damaged file, a missing array, an array of Python objects or of
    the wrong kind)."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise FileNotFoundError(f"no demonstrations file at {path}") from None
    except _NPZ_ERRORS as exc:
        raise ValueError(f"{path}: not a readable .npz file, truncated or damaged ({exc})") from exc
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: a single .npy array, not an .npz file written by save_npz")
    with data:
        keys = set(data.files)
        for key in ("format", "columns", "block_names", "block_sizes", "names", "has_times"):
            if key not in keys:
                raise ValueError(
                    f"{path}: missing array {key!r}; not a demonstrations file written by save_npz"
                )
        fmt = str(_npz_array(path, data, "format", "text"))
        if fmt != _NPZ_FORMAT:
            raise ValueError(f"{path}: format {fmt!r}, expected {_NPZ_FORMAT!r}")
        names = [str(n) for n in _npz_array(path, data, "names", "text")]
        has_times = bool(_npz_array(path, data, "has_times", "number"))
        trajs, times = [], []
        for i in range(len(names)):
            if f"demo_{i}" not in keys or (has_times and f"time_{i}" not in keys):
                raise ValueError(
                    f"{path}: missing array 'demo_{i}' or 'time_{i}' of demonstration {i} "
                    f"({names[i]})"
                )
            trajs.append(_npz_array(path, data, f"demo_{i}", "number"))
            if has_times:
                t = _npz_array(path, data, f"time_{i}", "number")
                if t.shape[0] > 1 and not (np.diff(t) > 0).all():
                    raise ValueError(f"{path}: 'time_{i}' ({names[i]}) is not strictly increasing")
                times.append(t)
        blocks = {
            str(n): int(s)
            for n, s in zip(
                _npz_array(path, data, "block_names", "text"),
                _npz_array(path, data, "block_sizes", "number"),
            )
        }
        columns = [str(c) for c in _npz_array(path, data, "columns", "text")]
    for i, traj in enumerate(trajs):
        if not np.isfinite(traj).all():
            raise ValueError(f"{path}: 'demo_{i}' ({names[i]}) contains NaN or infinite values")
    return Demonstrations(trajs, times if has_times else None, columns, blocks, names)
