"""Checks that a matplotlib figure says what it shows: limits around the data, units, the cast and UTC, legends.

Used by the figure tests of the TDA and of `vo eof`; each check returns a list of problems (empty: passed) so that a
failing test names every defect at once.
"""

from __future__ import annotations

import re

import numpy as np

UNITS = {"m/s", "m", "s", "km", "%", "dimensionless", "degC", "m$^2$/s", "deg E", "deg N", "1/(m/s)", "profiles"}


def _is_data_transform(artist, ax) -> bool:
    return artist.get_transform() == ax.transData


def _points(artist, ax):
    """(x, y) data-coordinate points of a line or scatter, or (x, None) for a vertical line spanning the axes."""
    if hasattr(artist, "get_xydata"):
        xy = np.asarray(artist.get_xydata(), dtype=float).reshape(-1, 2)
        if _is_data_transform(artist, ax):
            return xy[:, 0], xy[:, 1]
        return xy[:, 0], None  # axvline: x in data, y in axes coordinates
    xy = np.asarray(artist.get_offsets(), dtype=float).reshape(-1, 2)
    return xy[:, 0], xy[:, 1]


def data_artists(ax):
    """The lines and scatters of `ax` that draw at least one finite point."""
    out = []
    for artist in list(ax.lines) + list(ax.collections):
        x, y = _points(artist, ax)
        finite = np.isfinite(x) if y is None else np.isfinite(x) & np.isfinite(y)
        if finite.any():
            out.append(artist)
    return out


def limit_problems(ax, depth_window: bool = False, min_fill: float = 0.5) -> list[str]:
    """Every drawn point inside the limits, and the data filling at least `min_fill` of the x span.

    `depth_window`: the y axis deliberately shows only the cast's depths, so points deeper than it are not drawn
    and only the points inside the y window must lie inside the x limits.
    """
    problems = []
    x0, x1 = sorted(ax.get_xlim())
    y0, y1 = sorted(ax.get_ylim())
    xs = []
    for artist in data_artists(ax):
        x, y = _points(artist, ax)
        if y is None:
            shown = np.isfinite(x)
        else:
            good = np.isfinite(x) & np.isfinite(y)
            in_y = good & (y >= y0) & (y <= y1)
            if not depth_window and np.any(good & ~in_y):
                problems.append(f"{artist.get_label()!r}: y values {y[good & ~in_y][:3]} outside {y0:g}..{y1:g}")
            shown = in_y
        outside = shown & ((x < x0) | (x > x1))
        if outside.any():
            problems.append(f"{artist.get_label()!r}: x values {x[outside][:3]} outside {x0:g}..{x1:g}")
        xs.append(x[shown])
    if xs:
        x = np.concatenate(xs)
        if x.size and (x.max() - x.min()) < min_fill * (x1 - x0):
            problems.append(f"data span {x.min():g}..{x.max():g} fills less than {min_fill:.0%} of the axis {x0:g}..{x1:g}")
    return problems


def _unit(label: str) -> str | None:
    groups = re.findall(r"\(([^()]*(?:\([^()]*\))?[^()]*)\)", label)
    if not groups:
        return None
    return groups[-1].split(",")[0].strip()


def unit_problems(ax) -> list[str]:
    """An axis with data names its quantity and unit: 'sound speed c (m/s)'. A hidden y scale needs no label."""
    problems = []
    if not data_artists(ax):
        return problems
    labels = [("x", ax.get_xlabel())]
    if any(t.get_text() for t in ax.get_yticklabels()) or ax.get_ylabel():
        labels.append(("y", ax.get_ylabel()))
    for axis, label in labels:
        unit = _unit(label)
        if unit not in UNITS:
            problems.append(f"{axis} label {label!r} has no unit (found {unit!r})")
    return problems


def title_text(figure) -> str:
    texts = [figure._suptitle.get_text()] if figure._suptitle is not None else []
    texts += [ax.get_title() for ax in figure.axes]
    return "\n".join(texts)


def legend_texts(figure) -> set[str]:
    texts = set()
    for legend in list(figure.legends) + [ax.get_legend() for ax in figure.axes]:
        if legend is not None:
            texts.update(t.get_text() for t in legend.get_texts())
    return texts


def legend_problems(figure) -> list[str]:
    """Every line and scatter is explained: its label, or the label it repeats ('_' + label), is in a legend."""
    texts = legend_texts(figure)
    problems = []
    for ax in figure.axes:
        for artist in data_artists(ax):
            label = artist.get_label()
            if label.lstrip("_") not in texts:
                problems.append(f"{type(artist).__name__} labelled {label!r} is not in any legend")
    return problems
