"""Small matplotlib helpers shared by every figure the package writes (legends, ticks, units)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

__all__ = ["CM", "legend", "integer_ticks"]

#: Metres -> centimetres: figures and printed tables use cm, JSON files stay in SI units.
CM = 100.0


def legend(ax: Any, extra: Iterable[Any] = (), **kwargs: Any) -> Any:
    """A legend with one entry per distinct label of ``ax``'s artists, plus ``extra`` handles.

    Artists that share a label (one scatter per point, one line per curve of a group) give one
    entry; proxy handles in ``extra`` (e.g. a ``Line2D([], [], marker="$n$")`` for annotations, or
    a neutral patch for bands of several colours) are appended, replacing entries of equal label.
    """
    handles, labels = ax.get_legend_handles_labels()
    unique: dict[str, Any] = {}
    for handle, label in zip(handles, labels):
        unique.setdefault(label, handle)
    for handle in extra:  # a proxy replaces the artists of the same label and goes last
        unique.pop(handle.get_label(), None)
        unique[handle.get_label()] = handle
    kwargs.setdefault("fontsize", 8)
    return ax.legend(list(unique.values()), list(unique), **kwargs)


def integer_ticks(axis: Any) -> None:
    """Only integer tick positions on ``axis`` (``ax.xaxis``): iterations are counts."""
    from matplotlib.ticker import MaxNLocator

    axis.set_major_locator(MaxNLocator(integer=True))
