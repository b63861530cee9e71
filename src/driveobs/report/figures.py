"""The figure layer of driveobs: every PNG (the section-5 figures of :mod:`driveobs.report.plots`, the figures of
``driveobs estimate`` and the maps of ``driveobs map``) is made and written here.

- :func:`new_figure` and :func:`save_png`: a matplotlib figure on the Agg canvas (no pyplot, no display) and
  its atomic PNG file (:func:`driveobs.atomic.atomic_path`: a reader never sees a half-written figure).
- :func:`thin`: the one plot thinning. A line longer than ``max_points`` is drawn through the samples of its
  minimum and its maximum in each of ``max_points / 2`` blocks, in time order: at the figure's resolution the
  line looks the same, extremes and oscillation bands included.
- :func:`broken_line`: an angle drawn without the vertical strokes where it wraps.
- :class:`Line` and :func:`time_figure`: panels of lines on a shared time axis, legends outside.

matplotlib is imported where it is used, so that importing this module (and the command line that builds its
parser from the modules using it) stays quick.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..atomic import atomic_path
from ..recording import span_slice

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["Line", "broken_line", "legend_outside", "new_figure", "save_png", "thin", "time_figure"]

FloatArray = NDArray[np.float64]

#: points of a thinned line in the figures of ``driveobs estimate`` (a wide, 100 dpi panel)
TIME_FIGURE_POINTS = 1800


def new_figure(width: float, height: float, *, dpi: float = 100.0, constrained: bool = True) -> Figure:
    """A ``width`` x ``height`` inch figure on the Agg canvas; ``constrained`` lays it out automatically (at a
    cost of about a second for a large figure: set margins with ``subplots_adjust`` instead)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi, layout="constrained" if constrained else None)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: Path, *, dpi: float | None = None, fast: bool = False) -> Path:
    """Write ``fig`` to ``path`` as PNG, atomically; ``dpi`` (default: the figure's), ``fast``: the lowest zlib
    level (larger file, several times quicker for figures with long lines)."""
    with atomic_path(path) as tmp:
        fig.savefig(
            str(tmp), format="png", dpi=dpi if dpi else "figure", pil_kwargs={"compress_level": 1} if fast else None
        )
    return path


def legend_outside(ax: Axes) -> None:
    """The legend outside the axes, on the right: it never hides a curve."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, framealpha=0.9, borderaxespad=0.0)


def thin(t: FloatArray, y: FloatArray, max_points: int) -> tuple[FloatArray, FloatArray]:
    """``(t, y)`` thinned to about ``max_points`` samples that keep the extremes.

    In each of ``max_points // 2`` blocks the samples of the minimum and of the maximum are kept, in time order
    (with the first and the last sample and the remainder after the last full block). A line with NaN (a
    break, an undefined indicator) is strided instead (every ``n // (4 max_points)``-th sample), so that its
    breaks stay where they are. One compiled pass over ``y`` (any stride: a column of the estimates is not
    copied).
    """
    n = y.size
    if n <= max_points:
        return t, y
    bins = max(1, max_points // 2)
    width = n // bins
    i, j, finite = _block_extremes(np.asarray(y, dtype=np.float64), bins, width)
    if not finite:
        step = max(1, n // (4 * max_points))
        return t[::step], y[::step]
    used = bins * width
    keep = np.unique(np.concatenate([[0], i, j, np.arange(used, n), [n - 1]]))
    return t[keep], y[keep]


@njit(cache=True)
def _block_extremes(
    y: FloatArray, bins: int, width: int
) -> tuple[NDArray[np.int64], NDArray[np.int64], bool]:  # pragma: no cover - compiled
    """The index of the first minimum and of the first maximum of each block ``[b width, (b + 1) width)``, and
    whether every sample of ``y`` is finite (the indices are meaningless when not)."""
    lo = np.empty(bins, dtype=np.int64)
    hi = np.empty(bins, dtype=np.int64)
    for b in range(bins):
        base = b * width
        k_lo = k_hi = base
        v_lo = v_hi = y[base]
        for k in range(base, base + width):
            v = y[k]
            if not np.isfinite(v):
                return lo, hi, False
            if v < v_lo:
                v_lo, k_lo = v, k
            if v > v_hi:
                v_hi, k_hi = v, k
        lo[b], hi[b] = k_lo, k_hi
    for k in range(bins * width, y.size):
        if not np.isfinite(y[k]):
            return lo, hi, False
    return lo, hi, True


def broken_line(t: FloatArray, y: FloatArray, max_points: int) -> tuple[FloatArray, FloatArray]:
    """A wrapped angle (already wrapped by the caller) with breaks (NaN) where it jumps by more than pi, so that
    no stroke is drawn across a wrap; strided to about ``8 max_points`` samples first."""
    step = max(1, y.size // (8 * max_points))
    t, w = t[::step], np.asarray(y[::step], dtype=float)
    jumps = np.flatnonzero(np.abs(np.diff(w)) > math.pi)
    if not jumps.size:
        return t, w
    return np.insert(t, jumps + 1, np.nan), np.insert(w, jumps + 1, np.nan)


@dataclass(frozen=True)
class Line:
    """One line of a :func:`time_figure` panel.

    Attributes
    ----------
    t, y
        Samples (s, SI).
    label, colour, style, width, zorder
        matplotlib's.
    wrapped
        An angle, drawn in [0, 2 pi) with breaks at the wraps.
    breaks
        Already wrapped by the caller: drawn with breaks where it jumps by more than pi.
    """

    t: FloatArray
    y: FloatArray
    label: str
    colour: str
    style: str = "-"
    width: float = 1.1
    wrapped: bool = False
    breaks: bool = False
    zorder: float = 2.0


def time_figure(
    path: Path,
    title: str,
    panels: Sequence[tuple[str, Sequence[Line]]],
    span: tuple[float, float],
    shade: Sequence[tuple[float, float]] = (),
    shade_label: str = "",
    *,
    max_points: int = TIME_FIGURE_POINTS,
) -> Path:
    """Panels ``(y label, lines)`` stacked on the time axis ``span``, the spans ``shade`` shaded (gold, one
    legend entry ``shade_label``), written to ``path`` (PNG, atomically).

    Fixed margins instead of the constrained layout (a second per figure), legends outside on the right.
    """
    from matplotlib.collections import PolyCollection

    n = len(panels)
    height = 1.2 + 2.6 * n
    fig = new_figure(12.5, height, constrained=False)
    fig.subplots_adjust(left=0.075, right=0.745, top=1 - 0.55 / height, bottom=0.5 / height, hspace=0.42)
    axes = fig.subplots(n, 1, squeeze=False)[:, 0]
    for ax, (ylabel, lines) in zip(axes, panels, strict=True):
        for ln in lines:
            sel = span_slice(ln.t, span[0], span[1])
            if ln.wrapped:
                x, y = broken_line(ln.t[sel], np.mod(ln.y[sel], 2 * math.pi), max_points)
            elif ln.breaks:
                x, y = broken_line(ln.t[sel], ln.y[sel], max_points)
            else:
                x, y = thin(ln.t[sel], ln.y[sel], max_points)
            ax.plot(x, y, color=ln.colour, linestyle=ln.style, linewidth=ln.width, label=ln.label, zorder=ln.zorder)
        boxes = [[(a, 0.0), (a, 1.0), (b, 1.0), (b, 0.0)] for a, b in shade if b >= span[0] and a <= span[1]]
        if boxes:  # one artist for every span (an axvspan each costs a draw call)
            ax.add_collection(
                PolyCollection(
                    boxes,
                    transform=ax.get_xaxis_transform(),
                    facecolor="gold",
                    alpha=0.25,
                    linewidth=0,
                    zorder=0,
                    label=shade_label or None,
                )
            )
        ax.axhline(0.0, color="0.6", linewidth=0.5)
        ax.set_xlim(*span)
        ax.set_ylabel(ylabel)
        ax.set_xlabel(r"time $t$ (s)")
        ax.grid(True, linewidth=0.4, alpha=0.6)
        legend_outside(ax)
    fig.suptitle(title, fontsize=11)
    return save_png(fig, path, fast=True)
