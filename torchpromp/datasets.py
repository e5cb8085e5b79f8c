"""Small recorded data sets bundled with torchpromp.

:func:`load_lasa` reads a subset of the LASA handwriting data set (Khansari-Zadeh & Billard 2011):
2-D pen motions recorded on a Tablet-PC, 7 demonstrations per shape, positions in millimetres
with their time stamps (s). The source, the licence and how the subset was made are in
``torchpromp/data/lasa/README.md``.

Examples
--------
>>> import torchpromp as tp
>>> demos = tp.datasets.load_lasa("CShape")
>>> len(demos), demos.trajectories[0].shape, demos.blocks
(7, (200, 2), {'pen': 2})
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .demos import Demonstrations

__all__ = ["LASA_NAMES", "load_lasa", "lasa_styles"]

_LASA_DIR = Path(__file__).parent / "data" / "lasa"

#: The bundled LASA sets: four single shapes and the four sets that mix 2–3 movement styles.
LASA_NAMES = (
    "Angle",
    "CShape",
    "GShape",
    "Sshape",
    "Multi_Models_1",
    "Multi_Models_2",
    "Multi_Models_3",
    "Multi_Models_4",
)

_UNITS = {"mm": 1.0, "m": 1e-3}


def _read(name: str) -> dict[str, np.ndarray]:
    if name not in LASA_NAMES:
        raise ValueError(
            f"name must be one of the bundled LASA sets {list(LASA_NAMES)}; got {name!r}"
        )
    with np.load(_LASA_DIR / f"{name}.npz") as data:
        return {key: data[key] for key in data.files}


def load_lasa(name: str, units: str = "mm", velocities: bool = False):
    """The 7 demonstrations of one bundled LASA set, with their time stamps.

    Each demonstration is the recorded pen position ``(200, 2)`` (the original 1000 samples taken
    every 5th, end points kept) in block ``"pen"`` (columns ``pen.0``, ``pen.1``: x, y), its time
    stamps ``(200,)`` in seconds from the start (durations 1.3–6.8 s) and, with
    ``velocities=True``, the recorded velocity ``(200, 2)`` per second. Every demo of a shape ends
    at the origin.

    Parameters
    ----------
    name:
        One of :data:`LASA_NAMES`.
    units:
        ``"mm"`` (as recorded) or ``"m"`` (positions and velocities divided by 1000).
    velocities:
        Also return the recorded velocities.

    Returns
    -------
    Demonstrations, or (Demonstrations, list of (200, 2) arrays)
        ``names`` are ``"<name>_0"`` … ``"<name>_6"``.
    """
    if units not in _UNITS:
        raise ValueError(f"units must be one of {list(_UNITS)}; got {units!r}")
    data = _read(name)
    scale = _UNITS[units]
    demos = Demonstrations(
        [p * scale for p in data["pos"]],
        list(data["t"]),
        ["pen.0", "pen.1"],
        names=[f"{name}_{i}" for i in range(len(data["pos"]))],
    )
    if velocities:
        return demos, [v * scale for v in data["vel"]]
    return demos


def lasa_styles(name: str) -> np.ndarray:
    """Movement-style label ``(7,)`` of each demonstration of a bundled LASA set.

    The ``Multi_Models_*`` sets mix 2 or 3 styles, told apart by their start points (several cm
    apart); single shapes are all style 0.
    """
    return _read(name)["style"].astype(np.int64)
