"""``assert_readable(fig)``: what a reader needs from every figure the package writes.

Every axes has a title and labelled axes; lengths are in centimetres; every data artist (line,
scatter, patch, band, bar, error bar) carries a label that appears in its axes' legend;
iteration axes have integer ticks; no text lies outside the saved figure.
"""

from __future__ import annotations

import re

import numpy as np
from matplotlib.collections import Collection
from matplotlib.container import BarContainer, ErrorbarContainer
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

_HAS_UNIT = re.compile(r"\((?:cm|nats|%|s)\)")
_DIMENSIONLESS = {"iteration", "training data"}


def _data_artists(ax):
    """(artist, label) pairs; bars and error bars count once, under their container's label."""
    owned = {}
    for container in ax.containers:
        children = list(container.patches) if isinstance(container, BarContainer) else []
        if isinstance(container, ErrorbarContainer):
            children = [a for a in container.get_children() if a is not None]
        for child in children:
            owned[id(child)] = container.get_label()
        if isinstance(container, BarContainer) and container.errorbar is not None:
            for child in container.errorbar.get_children():
                if child is not None:
                    owned[id(child)] = container.errorbar.get_label()
    artists = []
    for artist in [*ax.lines, *ax.collections, *ax.patches]:
        if not artist.get_visible():
            continue
        if isinstance(artist, Line2D) and len(np.atleast_1d(artist.get_xdata())) == 0:
            continue
        if isinstance(artist, (Line2D, Collection, Patch)):
            artists.append((artist, owned.get(id(artist), artist.get_label())))
    return artists


def _axis_labels(ax):
    labels = {"x": ax.get_xlabel(), "y": ax.get_ylabel()}
    if hasattr(ax, "get_zlabel"):
        labels["z"] = ax.get_zlabel()
    return labels


def assert_readable(fig, name: str = "figure") -> None:
    fig.canvas.draw()
    axes = [ax for ax in fig.axes if ax.get_visible() and ax.get_label() != "<colorbar>"]
    assert axes, f"{name}: no axes"
    for i, ax in enumerate(axes):
        where = f"{name} axes {i}"
        assert ax.get_title().strip(), f"{where}: no title"
        for axis, label in _axis_labels(ax).items():
            assert label.strip(), f"{where}: no {axis}-label"
            assert "(m)" not in label, f"{where}: {axis}-label {label!r} in metres; figures use cm"
            assert _HAS_UNIT.search(label) or label in _DIMENSIONLESS, (
                f"{where}: {axis}-label {label!r} has no unit"
            )
            if label == "iteration":
                ticks = [
                    t
                    for t in (ax.get_xticks() if axis == "x" else ax.get_yticks())
                    if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]
                ]
                assert np.allclose(ticks, np.round(ticks)), (
                    f"{where}: fractional iteration ticks {ticks}"
                )
        artists = _data_artists(ax)
        if not artists:
            continue
        legends = [leg for leg in (ax.get_legend(), *fig.legends) if leg is not None]
        assert legends, f"{where}: {len(artists)} data artists but no legend"
        entries = {t.get_text() for leg in legends for t in leg.get_texts()}
        for artist, label in artists:
            assert label and not label.startswith("_"), (
                f"{where}: unlabelled {type(artist).__name__} (not explained in the legend)"
            )
            assert label in entries, f"{where}: {label!r} missing from the legend {sorted(entries)}"
    # nothing clipped: each axes (with its drawn tick labels, labels, title, legend), figure
    # legends and the suptitle lie inside the figure
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    parts = [(f"axes {i}", ax.get_tightbbox(renderer)) for i, ax in enumerate(axes)]
    parts += [("figure legend", leg.get_window_extent(renderer)) for leg in fig.legends]
    if fig._suptitle is not None and fig._suptitle.get_text():
        parts.append(("suptitle", fig._suptitle.get_window_extent(renderer)))
    for what, ext in parts:
        assert (
            ext.x0 >= box.x0 - 1
            and ext.y0 >= box.y0 - 1
            and ext.x1 <= box.x1 + 1
            and ext.y1 <= box.y1 + 1
        ), f"{name}: {what} clipped: {ext} outside the figure {box.bounds}"
