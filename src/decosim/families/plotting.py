"""Cheap figures of long time series: envelope decimation and a fast PNG save.

A line of 50 000 samples drawn 900 pixels wide puts about 60 samples in each
pixel column; what the eye sees of them is the column's lowest and highest
value, and where the line enters and leaves it. :func:`envelope` keeps exactly
those four samples of each pixel column (in time order), so every peak of the
drawn line is a peak of the data and the picture is the same to the eye.
:func:`save_figure` decimates every line of a figure whose x data increase
(time histories; parametric curves such as a hysteresis loop are left whole)
and writes the PNG with light compression. :func:`template` keeps a figure whose
layout repeats (one time history per case) for the next drawing, which then
only replaces the lines' data (:func:`refill`): creating the axes and their
ticks is most of what a multi-panel figure costs.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "PNG_COMPRESS_LEVEL",
    "TEMPLATE_LIMIT",
    "Template",
    "decimate_figure",
    "envelope",
    "refill",
    "save_figure",
    "template",
]

#: zlib level of the PNG files (1: fastest; line figures stay small)
PNG_COMPRESS_LEVEL = 1


def envelope(
    x: Any, y: Any, bins: float, span: tuple[float, float] | None = None, offset: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` reduced to the extremes of each of ``bins`` columns of x.

    Parameters
    ----------
    x, y : array_like
        One line's samples (same length); ``x`` in increasing order.
    bins : float
        Columns across ``span`` (the pixel columns the axes spans).
    span : (float, float), optional
        The x range the columns cover (the axes' x limits; default: ``x``'s range).
    offset : float
        Where ``span[0]`` falls in its column (the axes' left edge in device
        pixels), so the columns are the pixel columns.

    Returns
    -------
    x, y : ndarray
        A subset of the samples in their order: of each column the first, the
        last, the smallest and the largest (a NaN of a column is kept, so gaps
        stay gaps). Unchanged when there are no more than four per column.
    """
    x = np.asarray(x)
    y = np.asarray(y)
    n = len(y)
    if len(x) != n or n <= 4 * bins + 4:
        return x, y
    lo, hi = (float(x[0]), float(x[-1])) if span is None else (float(span[0]), float(span[1]))
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
        return x, y
    col = np.floor(offset + (x.astype(float) - lo) * (float(bins) / (hi - lo)))
    new_col = np.concatenate(([True], col[1:] != col[:-1]))  # x increases: a column is one run
    starts = np.flatnonzero(new_col)
    ends = np.concatenate((starts[1:] - 1, [n - 1]))
    run = np.cumsum(new_col) - 1  # the column (run) of every sample

    def first(mask: np.ndarray) -> np.ndarray:
        """The first sample of each run where ``mask`` holds."""
        idx = np.flatnonzero(mask)
        r = run[idx]
        return idx[np.concatenate(([True], r[1:] != r[:-1]))] if idx.size else idx

    with np.errstate(invalid="ignore"):
        low = np.fmin.reduceat(y, starts)[run]  # NaN-ignoring extremes of each column
        high = np.fmax.reduceat(y, starts)[run]
        parts = [starts, ends, first(y == low), first(y == high)]
    if y.dtype.kind in "fc":
        parts.append(first(np.isnan(y)))  # a gap stays a gap
    keep = np.unique(np.concatenate(parts))
    return x[keep], y[keep]


def _columns(ax: Any, dpi: float) -> tuple[float, float]:
    """Pixel columns the axes spans at ``dpi`` and the column offset of its left edge."""
    fig = ax.figure
    pos = ax.get_position()
    width_px = fig.get_figwidth() * dpi
    return pos.width * width_px, (pos.x0 * width_px) % 1.0


def decimate_figure(fig: Any, dpi: float) -> int:
    """:func:`envelope` on every line of ``fig`` whose x data increase, for saving at ``dpi``.

    Returns the number of samples removed. Call after the layout is fixed (the
    axes' width decides the bins).
    """
    removed = 0
    for ax in fig.get_axes():
        bins, offset = _columns(ax, dpi)
        if ax.get_xscale() != "linear":
            continue
        span = ax.get_xlim()
        for line in ax.get_lines():
            x = np.asarray(line.get_xdata(orig=True))
            y = np.asarray(line.get_ydata(orig=True))
            if len(y) <= 4 * bins + 4 or len(x) != len(y) or x.dtype.kind not in "fiu":
                continue
            with np.errstate(invalid="ignore"):
                steps = np.diff(x)
            if not np.all(steps >= 0):  # parametric curve (or NaN in x): left whole
                continue
            xd, yd = envelope(x, y, bins, span, offset)
            removed += len(y) - len(yd)
            line.set_data(xd, yd)
    return removed


def save_figure(fig: Any, path: Path, dpi: float, close: bool = True) -> Path:
    """Decimate ``fig`` (:func:`decimate_figure`), write it as PNG at ``dpi`` and close it.

    ``close=False`` keeps a :func:`template`'s figure for its next drawing.
    """
    import matplotlib.pyplot as plt

    decimate_figure(fig, dpi)
    fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    if close:
        plt.close(fig)
    return Path(path)


#: figure layouts :func:`template` keeps per process (the least recently used goes first)
TEMPLATE_LIMIT = 4


@dataclass
class Template:
    """A drawn figure kept for the next drawing of the same layout.

    ``lines`` maps a data column to the line that shows it; ``marks`` are the
    artists of one drawing only (fault onsets), removed by :func:`refill`.
    """

    fig: Any
    axes: Any
    lines: dict[str, Any] = field(default_factory=dict)
    marks: list[Any] = field(default_factory=list)


_TEMPLATES: OrderedDict[Hashable, Template] = OrderedDict()


def template(key: Hashable, make: Callable[[], Template]) -> tuple[Template, bool]:
    """The kept figure of layout ``key``, or a new one from ``make()``; and whether it is new.

    ``make`` builds the figure with :class:`matplotlib.figure.Figure` (not pyplot,
    which would keep it open); the same ``key`` must always give the same axes,
    labels and legends, so that only the data differ between drawings.
    """
    tpl = _TEMPLATES.get(key)
    if tpl is not None:
        _TEMPLATES.move_to_end(key)
        return tpl, False
    tpl = _TEMPLATES[key] = make()
    while len(_TEMPLATES) > TEMPLATE_LIMIT:
        _TEMPLATES.popitem(last=False)
    return tpl, True


def refill(tpl: Template, x: Any, columns: Mapping[str, Any]) -> None:
    """Give every line of ``tpl`` its column's new data, drop the marks, rescale the axes.

    The limits are those a new figure of the same data gets: each axes' data
    limits are computed again from its lines (:meth:`~matplotlib.axes.Axes.relim`)
    and autoscaled when drawn.
    """
    for name, line in tpl.lines.items():
        line.set_data(x, columns[name])
    for artist in tpl.marks:
        artist.remove()
    tpl.marks.clear()
    for ax in np.atleast_1d(tpl.axes).ravel():
        ax.relim()
        ax.autoscale()
