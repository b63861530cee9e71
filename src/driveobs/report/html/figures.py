"""The interactive figures of a report (Plotly): signals with estimates, windows and the monitor's spans,
and observability maps with the unobservability line."""

from __future__ import annotations

import html
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow.parquet as pq

from ...errors import ReportError
from .decimate import DEFAULT_BUCKETS, decimate

#: height of one signal's subplot, pixels
ROW_HEIGHT = 150
#: at most this many facets (combinations of the further axes) in one map figure
MAX_FACETS = 12
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def _t(text: object) -> str:
    """A label for Plotly, which reads a few HTML tags in labels: every ``<``, ``>``, ``&`` and ``%`` shown as is."""
    return html.escape(str(text), quote=False).replace("%", "&#37;")


def _go() -> Any:
    try:
        import plotly.graph_objects as go
    except ImportError:
        raise ReportError(
            "driveobs report needs the Python package 'plotly' (pip install 'driveobs[report]')"
        ) from None
    return go


def _subplots(**kwargs: Any) -> Any:
    from plotly.subplots import make_subplots

    return make_subplots(**kwargs)


def read_columns(path: Path) -> list[str]:
    """The column names of a Parquet file; a file that is not Parquet is refused with its name."""
    try:
        return list(pq.read_schema(path).names)
    except Exception as exc:  # pyarrow raises several types for a file that is not Parquet
        raise ReportError(f"{path}: not a readable Parquet file ({exc})") from None


def read_column(path: Path, name: str) -> npt.NDArray[np.float64]:
    """One numeric column of a Parquet file as float64; a column that is not numeric is refused."""
    try:
        col = pq.read_table(path, columns=[name]).column(0)
        return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)
    except (ValueError, TypeError) as exc:
        raise ReportError(f"{path}: column {name!r} is not numeric ({exc})") from None
    except Exception as exc:
        raise ReportError(f"{path}: column {name!r} cannot be read ({exc})") from None


@dataclass(frozen=True)
class Band:
    """A time span drawn over every subplot: a named window of the study or a span of the monitor."""

    t0: float
    t1: float
    label: str
    kind: str  # "window" or "monitor"


def _band_shapes(bands: Sequence[Band]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    shapes: list[dict[str, Any]] = []
    notes: list[dict[str, Any]] = []
    for b in bands:
        monitor = b.kind == "monitor"
        shapes.append(
            {
                "type": "rect",
                "xref": "x",
                "yref": "paper",
                "x0": b.t0,
                "x1": b.t1,
                "y0": 0,
                "y1": 1,
                "fillcolor": "rgba(214,39,40,0.13)" if monitor else "rgba(31,119,180,0.07)",
                "line": {"width": 0 if monitor else 1, "color": "rgba(31,119,180,0.5)", "dash": "dot"},
                "layer": "below",
            }
        )
        if not monitor:
            notes.append(
                {
                    "x": (b.t0 + b.t1) / 2,
                    "y": 1.0,
                    "xref": "x",
                    "yref": "paper",
                    "text": _t(b.label),
                    "showarrow": False,
                    "yanchor": "bottom",
                    "font": {"size": 10, "color": "#1f77b4"},
                }
            )
    return shapes, notes


def _f32(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Single precision for the browser: 7 significant digits on the screen, half the bytes in the file."""
    return x.astype(np.float32), y.astype(np.float32)


#: buckets per figure at most: a figure with many traces (a closed-loop run: every channel of every observer's
#: run) gets fewer buckets per trace, never fewer than MIN_BUCKETS (every extreme still shown at that zoom)
FIGURE_BUCKETS = 60_000
MIN_BUCKETS = 250


def trace_buckets(traces: int, buckets: int = DEFAULT_BUCKETS) -> int:
    """Buckets per trace for a figure of ``traces`` traces: ``buckets``, reduced so that the figure holds at
    most :data:`FIGURE_BUCKETS` buckets, and at least :data:`MIN_BUCKETS`."""
    return max(MIN_BUCKETS, min(buckets, FIGURE_BUCKETS // max(traces, 1)))


def signals_figure(
    recording: Path,
    estimates: Mapping[str, Path],
    bands: Sequence[Band],
    units: Mapping[str, str],
    *,
    base_label: str = "recording",
    buckets: int = DEFAULT_BUCKETS,
) -> Any:
    """Every signal of ``recording`` (one subplot each, shared time axis), each filter's estimate of it on the
    same axes, the study's windows and the monitor's spans as bands; each trace min/max-decimated to
    ``buckets`` buckets, fewer when the figure has many traces (:func:`trace_buckets`)."""
    go = _go()
    columns = read_columns(recording)
    if "t" not in columns:
        raise ReportError(f"{recording}: no time column 't'")
    signals = [c for c in columns if c != "t"]
    if not signals:
        raise ReportError(f"{recording}: no signal besides the time")
    t = read_column(recording, "t")
    est_cols = {label: read_columns(p) for label, p in estimates.items()}
    est_t = {label: read_column(p, "t") for label, p in estimates.items() if "t" in est_cols[label]}
    own = set(signals)
    # what only the filters have (e.g. unmeasured states), without the layout's variance P_<state> of a state
    only = [c for cs in est_cols.values() for c in cs if c not in own | {"t"} and not (c[:2] == "P_" and c[2:] in cs)]
    signals += list(dict.fromkeys(only))
    traces = sum(name in own for name in signals) + sum(
        name in est_cols[label] and label in est_t for name in signals for label in estimates
    )
    buckets = trace_buckets(traces, buckets)
    fig = _subplots(rows=len(signals), cols=1, shared_xaxes=True, vertical_spacing=min(0.02, 0.3 / len(signals)))
    for row, name in enumerate(signals, start=1):
        if name in own:
            x, y = _f32(*decimate(t, read_column(recording, name), buckets))
            fig.add_trace(
                go.Scatter(x=x, y=y, name=_t(f"{name} ({base_label})"), line={"color": "#222", "width": 1}),
                row=row,
                col=1,
            )
        for k, (label, path) in enumerate(estimates.items()):
            if name in est_cols[label] and label in est_t:
                ex, ey = _f32(*decimate(est_t[label], read_column(path, name), buckets))
                color = _COLORS[k % len(_COLORS)]
                fig.add_trace(
                    go.Scatter(x=ex, y=ey, name=_t(f"{name} ({label})"), line={"color": color, "width": 1}),
                    row=row,
                    col=1,
                )
        unit = units.get(name, "")
        fig.update_yaxes(title_text=_t(f"{name} ({unit})" if unit else name), row=row, col=1)
    fig.update_xaxes(title_text="t (s)", row=len(signals), col=1)
    fig.update_xaxes(zerolinecolor="#ddd", gridcolor="#eee")
    fig.update_yaxes(zerolinecolor="#ddd", gridcolor="#eee")
    shapes, notes = _band_shapes(bands)
    fig.update_layout(
        template="none",
        height=ROW_HEIGHT * len(signals) + 120,
        margin={"l": 80, "r": 20, "t": 40, "b": 40},
        shapes=shapes,
        annotations=notes,
        showlegend=True,
        legend={"orientation": "h", "y": 1.0, "yanchor": "bottom", "x": 0, "xanchor": "left"},
        hovermode="x",
    )
    return fig


def _facet_title(names: Sequence[str], values: Sequence[object]) -> str:
    return ", ".join(f"{n} = {v}" for n, v in zip(names, values))


def _line_points(
    table: Mapping[str, np.ndarray], sel: np.ndarray, xname: str, yname: str
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The unobservability line of a facet, from the map's own column ``<axis>_line`` (the value of that axis
    on the line at each point's other coordinate), inside the map's range only."""
    out = []
    for a, b in ((xname, yname), (yname, xname)):
        if f"{a}_line" in table:
            la, lb = table[f"{a}_line"][sel], table[b][sel]
            order = np.argsort(lb)
            la, lb = la[order], lb[order]
            lo, hi = float(np.min(table[a])), float(np.max(table[a]))
            la = np.where((la >= lo) & (la <= hi), la, np.nan)
            out.append((la, lb) if a == xname else (lb, la))
    return out


def map_figures(
    table: Mapping[str, np.ndarray],
    axes: Sequence[Mapping[str, Any]],
    measures: Sequence[str],
    units: Mapping[str, str],
    line_label: str,
    source: Path = Path("map.parquet"),
) -> list[tuple[str, Any]]:
    """One heatmap figure per measure (hover shows the values), faceted over the further axes, with the
    unobservability line where the map has its column ``<axis>_line``."""
    go = _go()
    names = [str(a.get("name")) for a in axes]
    missing = [n for n in names if n not in table]
    if missing:
        raise ReportError(f"{source}: no column for the axis {missing[0]!r} of map.json")
    numeric = [n for n in names if table[n].dtype.kind in "fiu" and len(np.unique(table[n])) > 1]
    if len(numeric) < 2:
        raise ReportError(f"{source}: a map needs two numeric axes with more than one point to be drawn")
    xname, yname = numeric[-2], numeric[-1]
    log = {str(a.get("name")): bool(a.get("log")) for a in axes}
    others = [n for n in names if n not in (xname, yname) and len(np.unique(table[n])) > 1]
    combos = list(itertools.product(*[list(dict.fromkeys(table[n].tolist())) for n in others]))[:MAX_FACETS]
    cols = min(3, len(combos))
    rows = -(-len(combos) // cols)
    out: list[tuple[str, Any]] = []
    xs = np.unique(table[xname])
    ys = np.unique(table[yname])
    for measure in measures:
        if measure not in table or table[measure].dtype.kind not in "fiu":
            continue
        titles = [_facet_title(others, c) for c in combos] if others else None
        finite = table[measure][np.isfinite(table[measure])]
        zlim = (float(finite.min()), float(finite.max())) if finite.size else (None, None)
        fig = _subplots(
            rows=rows,
            cols=cols,
            subplot_titles=[_t(x) for x in titles] if titles else None,
            horizontal_spacing=0.08,
            vertical_spacing=0.12,
        )
        for k, combo in enumerate(combos):
            sel = np.ones(len(table[xname]), dtype=bool)
            for n, v in zip(others, combo):
                sel &= table[n] == v
            z = np.full((len(ys), len(xs)), np.nan)
            ix = np.searchsorted(xs, table[xname][sel])
            iy = np.searchsorted(ys, table[yname][sel])
            z[iy, ix] = table[measure][sel]
            r, c = k // cols + 1, k % cols + 1
            unit = units.get(measure, "")
            fig.add_trace(
                go.Heatmap(
                    x=xs,
                    y=ys,
                    z=z,
                    colorscale="Viridis",
                    zmin=zlim[0],
                    zmax=zlim[1],  # one colour scale for every facet
                    showscale=(k == 0),
                    colorbar={"title": {"text": _t(f"{measure} ({unit})" if unit else measure)}},
                    hovertemplate=f"{_t(xname)}=%{{x:.4g}}<br>{_t(yname)}=%{{y:.4g}}<br>{_t(measure)}=%{{z:.4g}}<extra></extra>",
                ),
                row=r,
                col=c,
            )
            for px, py in _line_points(table, sel, xname, yname):
                line = {"color": "#fff", "width": 2, "dash": "dash"}
                trace = go.Scatter(x=px, y=py, mode="lines", name=_t(line_label), line=line, showlegend=(k == 0))
                fig.add_trace(trace, row=r, col=c)
            xu, yu = units.get(xname, ""), units.get(yname, "")
            fig.update_xaxes(
                title_text=_t(f"{xname} ({xu})" if xu else xname), type="log" if log.get(xname) else None, row=r, col=c
            )
            fig.update_yaxes(
                title_text=_t(f"{yname} ({yu})" if yu else yname), type="log" if log.get(yname) else None, row=r, col=c
            )
        fig.update_layout(
            template="none",
            height=380 * rows + 60,
            margin={"l": 70, "r": 20, "t": 50, "b": 50},
            title={"text": _t(measure)},
        )
        out.append((measure, fig))
    return out
