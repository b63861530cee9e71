"""After a sweep: sensitivity of the error to every axis, probability of divergence over the operating plane,
the worst runs with their seeds (each rerun alone with ``driveobs sweep SPEC --out D --rerun RUN``).

Written into the sweep's folder::

    D/summary.json                 runs, failures, per EKF the divergences; per axis the Spearman rank
                                   correlation with the error and the binned median, 90th percentile and
                                   probability of divergence; the divergence grid over the plane; the worst runs
    D/worst.csv                    the worst runs: run, seed, every axis, the error, diverged, the rerun command
    D/figures/sensitivity.png      error against each axis (median and 90th percentile per bin, every run dotted)
    D/figures/divergence_plane.png probability of divergence over the operating plane, with the IM's
                                   unobservability line (section 4.4) when the plane is the torque-speed plane
                                   of an induction-machine scenario

The error is ``[analysis] error`` (default: the RMS error of the divergence criterion's state in its window,
else the first RMS error column); the divergence is that EKF's ``<label>/diverged``; the plane is
``[analysis] plane`` (default: the first two axes).

A closed-loop study (``study = "closed_loop"``) counts the loss of control (``<label>/lost_control``) where the
others count divergences, for every observer and the sensored reference: ``summary.json`` has per label the
fraction of runs that lost control, the median time of the loss, the probability per bin of each axis and over
the plane of the first two axes (and, under ``diverged``, the count and fraction of the losses: the key the
command prints), and instead of ``divergence_plane.png``::

    D/figures/lost_control.png       probability of loss of control per observer against each axis
    D/figures/lost_control_plane.png the same over the plane of the first two axes, one panel per observer
"""

from __future__ import annotations

import csv
import io
import math
import shlex
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import NDArray

from ...atomic import write_text
from ...errors import SweepError
from ...jsonfile import write_json
from ...report.figures import new_figure, save_png
from .execute import read_results
from .spec import SweepSpec

__all__ = ["analyse", "write_analysis"]

FloatArray = NDArray[np.float64]


def _column(table: pa.Table, name: str) -> FloatArray:
    """A column as floats, null -> NaN (for the statistics only; the dataset keeps its nulls)."""
    col = table.column(name)
    return np.array([math.nan if v is None else float(v) for v in col.to_pylist()], dtype=float)


def event_name(spec: SweepSpec) -> str:
    """The column suffix of the event counted: a loss of control in a closed loop, else a divergence."""
    return "lost_control" if spec.study == "closed_loop" else "diverged"


def _error_column(spec: SweepSpec, table: pa.Table) -> str:
    if spec.analysis.error:
        return spec.analysis.error
    if spec.study == "closed_loop":
        from ..closedloop.spec import SENSORED

        observed = [n for n in table.column_names if n.endswith("/rms") and not n.startswith(f"{SENSORED}/")]
        if observed:
            return observed[0]
    div = spec.metrics.divergence
    names = table.column_names
    if div is not None:
        for n in names:
            if n.endswith(f"/{div.window}/{div.state}/rms"):
                return n
    rms = [n for n in names if n.endswith("/rms")]
    if not rms:
        raise SweepError(f"{spec.source}: the results have no error column (see [metrics] errors)")
    return rms[0]


def _bins(x: FloatArray, n_max: int = 10) -> list[NDArray[np.bool_]]:
    finite = np.isfinite(x)
    distinct = np.unique(x[finite])
    if distinct.size <= n_max:
        return [finite & (x == v) for v in distinct]
    edges = np.quantile(x[finite], np.linspace(0.0, 1.0, n_max + 1))
    out = []
    for i in range(n_max):
        hi = (x <= edges[i + 1]) if i == n_max - 1 else (x < edges[i + 1])
        out.append(finite & (x >= edges[i]) & hi)
    return out


def _sensitivity(x: FloatArray, err: FloatArray, div: FloatArray) -> dict[str, Any]:
    from scipy.stats import spearmanr

    ok = np.isfinite(x) & np.isfinite(err)
    rho = float(spearmanr(x[ok], err[ok]).statistic) if ok.sum() > 2 and np.ptp(x[ok]) > 0 else None
    bins = []
    for m in _bins(x):
        e = err[m & np.isfinite(err)]
        bins.append(
            {
                "x": float(np.mean(x[m])),
                "runs": int(m.sum()),
                "median": float(np.median(e)) if e.size else None,
                "p90": float(np.quantile(e, 0.9)) if e.size else None,
                "p_diverged": float(np.mean(div[m])) if m.any() else None,
            }
        )
    return {"spearman": None if rho is None or not math.isfinite(rho) else rho, "bins": bins}


def _plane_grid(x: FloatArray, y: FloatArray, div: FloatArray, n: int) -> dict[str, Any]:
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() == 0:
        return {"skipped": "no run has finite coordinates in the plane"}
    xe = np.linspace(np.min(x[ok]), np.max(x[ok]), n + 1)
    ye = np.linspace(np.min(y[ok]), np.max(y[ok]), n + 1)
    if xe[0] == xe[-1]:
        xe = xe[0] + np.linspace(-0.5, 0.5, n + 1)
    if ye[0] == ye[-1]:
        ye = ye[0] + np.linspace(-0.5, 0.5, n + 1)
    count, _, _ = np.histogram2d(x[ok], y[ok], bins=[xe, ye])
    hits, _, _ = np.histogram2d(x[ok], y[ok], bins=[xe, ye], weights=div[ok])
    with np.errstate(invalid="ignore", divide="ignore"):
        prob = np.where(count > 0, hits / np.maximum(count, 1), np.nan)
    return {"x_edges": xe.tolist(), "y_edges": ye.tolist(), "runs": count.T.tolist(), "p_diverged": prob.T}


def analyse(spec: SweepSpec, table: pa.Table) -> tuple[dict[str, Any], pa.Table]:
    """The summary of the results ``table`` (see the module docstring; the divergence grid is an array) and the
    runs it is computed over (those the library did not refuse)."""
    err_col = _error_column(spec, table)
    if err_col not in table.column_names:
        raise SweepError(f"{spec.source}: [analysis] error: no column {err_col!r} in the results")
    label = err_col.split("/")[0]
    event = event_name(spec)
    div_col = f"{label}/{event}"
    errors = [v for v in table.column("error").to_pylist() if v]
    refused = table.num_rows
    table = table.filter(pc.is_null(table.column("error")))  # the statistics are over the runs that ran
    refused -= table.num_rows
    err = _column(table, err_col)
    div = np.nan_to_num(_column(table, div_col), nan=0.0)
    labels = sorted({n.split("/")[0] for n in table.column_names if n.endswith(f"/{event}") and n.count("/") == 1})
    axes = [a.name for a in spec.axes if not a.is_seed]
    n = int(max(3, min(12, math.sqrt(table.num_rows / 5))))
    plane = spec.analysis.plane or (tuple(axes[:2]) if len(axes) >= 2 else None)
    counts: dict[str, Any]
    if event == "lost_control":
        counts = {lb: _losses(table, lb, axes, plane, n) for lb in labels}
    else:
        counts = {
            lb: {
                "runs": int(np.nansum(_column(table, f"{lb}/diverged"))),
                "failed": int(np.nansum(_column(table, f"{lb}/failed"))),
                "fraction": float(np.mean(_column(table, f"{lb}/diverged"))) if table.num_rows else None,
            }
            for lb in labels
        }
    summary: dict[str, Any] = {
        "title": spec.title,
        "sweep_file": str(spec.source),
        "runs": table.num_rows + refused,
        "runs_refused": refused,
        "refusals": sorted(set(errors))[:10],
        "error": err_col,
        event: counts,
        "sensitivity": {a: _sensitivity(_column(table, a), err, div) for a in axes},
    }
    if plane is not None and event == "diverged":
        px, py = (_column(table, c) for c in plane)
        summary["plane"] = {"x": plane[0], "y": plane[1], **_plane_grid(px, py, div, n)}
    summary["worst"] = _worst(spec, table, err, div, err_col)
    return summary, table


def _losses(table: pa.Table, label: str, axes: list[str], plane: tuple[str, ...] | None, n: int) -> dict[str, Any]:
    """The loss of control of run label ``label``: how often, when, and its probability per bin of each axis and
    over the plane (``p_lost``)."""
    lost = np.nan_to_num(_column(table, f"{label}/lost_control"), nan=0.0)
    at = _column(table, f"{label}/lost_control_at")
    at = at[np.isfinite(at)]
    by_axis = {}
    for a in axes:
        x = _column(table, a)
        by_axis[a] = [
            {"x": float(np.mean(x[m])), "runs": int(m.sum()), "p_lost": float(np.mean(lost[m]))} for m in _bins(x)
        ]
    out: dict[str, Any] = {
        "runs": int(lost.sum()),
        "fraction": float(np.mean(lost)) if lost.size else None,
        "lost_control_at_median": float(np.median(at)) if at.size else None,
        "by_axis": by_axis,
    }
    if plane is not None:
        px, py = (_column(table, c) for c in plane)
        grid = _value_grid(px, py, lost) or _plane_grid(px, py, lost, n)
        if "p_diverged" in grid:
            grid["p_lost"] = grid.pop("p_diverged")
        out["plane"] = {"x": plane[0], "y": plane[1], **grid}
    return out


def _value_grid(x: FloatArray, y: FloatArray, event: FloatArray, n_max: int = 12) -> dict[str, Any] | None:
    """The probability of ``event`` per cell of the axes' own values when each has at most ``n_max`` distinct
    finite values (a grid design: one cell per grid point, edges half-way between), else ``None``."""
    ok = np.isfinite(x) & np.isfinite(y)
    xs, ys = np.unique(x[ok]), np.unique(y[ok])
    if not (2 <= xs.size <= n_max and 2 <= ys.size <= n_max):
        return None

    def edges(v: FloatArray) -> FloatArray:
        mid = 0.5 * (v[1:] + v[:-1])
        return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])

    xe, ye = edges(xs), edges(ys)
    count, _, _ = np.histogram2d(x[ok], y[ok], bins=[xe, ye])
    hits, _, _ = np.histogram2d(x[ok], y[ok], bins=[xe, ye], weights=event[ok])
    with np.errstate(invalid="ignore", divide="ignore"):
        prob = np.where(count > 0, hits / np.maximum(count, 1), np.nan)
    return {"x_edges": xe.tolist(), "y_edges": ye.tolist(), "runs": count.T.tolist(), "p_diverged": prob.T}


def _worst(spec: SweepSpec, table: pa.Table, err: FloatArray, div: FloatArray, err_col: str) -> list[dict[str, Any]]:
    label = err_col.split("/")[0]
    failed_col = f"{label}/failed"
    failed = (
        np.nan_to_num(_column(table, failed_col), nan=0.0)
        if failed_col in table.column_names
        else np.zeros(table.num_rows)
    )
    # failed filters first, then diverged, then by the error (a null error of a failed run ranks first)
    key = np.where(np.isfinite(err), err, np.inf)
    order = np.lexsort((-key, -div, -failed))[: spec.analysis.worst]
    runs = table.column("run").to_pylist()
    seeds = table.column("seed").to_pylist()
    axes = [a.name for a in spec.axes if not a.is_seed]
    cols = {a: table.column(a).to_pylist() for a in axes}
    out = []
    for i in order:
        item: dict[str, Any] = {"run": runs[i], "seed": seeds[i]}
        item.update({a: cols[a][i] for a in axes})
        item.update(
            {
                "error": None if not math.isfinite(err[i]) else float(err[i]),
                event_name(spec): bool(div[i]),
                "failed": bool(failed[i]),
                "rerun": f"driveobs sweep {shlex.quote(str(spec.source))} --out OUT --rerun {runs[i]}",
            }
        )
        out.append(item)
    return out


# ---------------------------------------------------------------------------------------------- figures
def _sensitivity_figure(spec: SweepSpec, table: pa.Table, summary: dict[str, Any], path: Path) -> None:
    axes = list(summary["sensitivity"])
    err = _column(table, summary["error"])
    n = len(axes)
    cols = min(3, n)
    rows = -(-n // cols)
    fig = new_figure(4.2 * cols, 3.2 * rows)
    for j, a in enumerate(axes):
        ax = fig.add_subplot(rows, cols, j + 1)
        x = _column(table, a)
        ax.plot(x, err, ".", ms=2, alpha=0.3, color="0.5", label="runs")
        bins = summary["sensitivity"][a]["bins"]
        xs = [b["x"] for b in bins]
        ax.plot(xs, [math.nan if b["median"] is None else b["median"] for b in bins], "o-", label="median")
        ax.plot(xs, [math.nan if b["p90"] is None else b["p90"] for b in bins], "s--", label="90th percentile")
        rho = summary["sensitivity"][a]["spearman"]
        ax.set_title(f"{a}" + (f" (Spearman {rho:+.2f})" if rho is not None else ""), fontsize=9)
        ax.set_xlabel(a)
        ax.set_ylabel(summary["error"], fontsize=7)
        if np.nanmin(err) > 0 and np.nanmax(err) > 100 * np.nanmin(err):
            ax.set_yscale("log")
        if j == 0:
            ax.legend(fontsize=7)
    fig.suptitle(textwrap.fill(f"{spec.title}: error against each axis", 110), fontsize=10)
    save_png(fig, path)


def _plane_figure(spec: SweepSpec, table: pa.Table, summary: dict[str, Any], path: Path) -> None:
    pl = summary["plane"]
    fig = new_figure(6.4, 4.8)
    ax = fig.add_subplot(1, 1, 1)
    prob = np.ma.masked_invalid(np.asarray(pl["p_diverged"], dtype=float))
    mesh = ax.pcolormesh(pl["x_edges"], pl["y_edges"], prob, vmin=0.0, vmax=1.0, cmap="magma_r", shading="flat")
    fig.colorbar(mesh, ax=ax, label=f"P(diverged), {summary['error'].split('/')[0]}")
    dots = 1.5 if table.num_rows < 2000 else 0.8
    ax.plot(_column(table, pl["x"]), _column(table, pl["y"]), ".", ms=dots, color="tab:blue", alpha=0.3, label="runs")
    head, _, tail = pl["x"].rpartition("/")
    line_col = f"{head}/omega_e_line"
    if tail == "T_m" and line_col in table.column_names:
        # omega_e = k T_m with k = -R_r / (c p psi_rd^2) at each run's flux and plant R_r: the median line and
        # the band of the runs' 5th to 95th percentiles of k
        tm, wl = _column(table, pl["x"]), _column(table, line_col)
        ok = np.isfinite(tm) & np.isfinite(wl) & (np.abs(tm) > 0)
        if ok.any():
            k = wl[ok] / tm[ok]
            x = np.linspace(pl["x_edges"][0], pl["x_edges"][-1], 50)
            lo, med, hi = np.quantile(k, [0.05, 0.5, 0.95])
            ax.fill_between(x, lo * x, hi * x, color="tab:green", alpha=0.25, lw=0)
            ax.plot(x, med * x, "-", color="tab:green", lw=1.5, label="unobservability line (omega_s = 0)")
    ax.set_xlabel(pl["x"])
    ax.set_ylabel(pl["y"])
    ax.set_title(textwrap.fill(f"{spec.title}: probability of divergence", 70), fontsize=9)
    ax.legend(fontsize=7, loc="best")
    save_png(fig, path)


def _loss_figure(spec: SweepSpec, summary: dict[str, Any], path: Path) -> None:
    """Probability of loss of control per run label against each axis (one panel per axis)."""
    losses = summary["lost_control"]
    axes = list(summary["sensitivity"])
    cols = min(3, len(axes))
    rows = -(-len(axes) // cols)
    fig = new_figure(4.2 * cols, 3.2 * rows)
    for j, a in enumerate(axes):
        ax = fig.add_subplot(rows, cols, j + 1)
        for label, loss in losses.items():
            bins = loss["by_axis"][a]
            style = "k--" if label == "sensored" else "o-"
            ax.plot([b["x"] for b in bins], [b["p_lost"] for b in bins], style, ms=3, label=label)
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel(a)
        ax.set_ylabel("P(lost control)")
        ax.grid(True, linewidth=0.4, alpha=0.6)
        if j == 0:
            ax.legend(fontsize=7)
    fig.suptitle(textwrap.fill(f"{spec.title}: probability of loss of control", 110), fontsize=10)
    save_png(fig, path)


def _loss_plane_figure(spec: SweepSpec, table: pa.Table, summary: dict[str, Any], path: Path) -> None:
    """Probability of loss of control over the plane of two axes, one panel per observer."""
    losses = {k: v for k, v in summary["lost_control"].items() if "x_edges" in v.get("plane", {})}
    cols = min(3, len(losses))
    rows = -(-len(losses) // cols)
    fig = new_figure(4.6 * cols, 3.8 * rows)
    for j, (label, loss) in enumerate(losses.items()):
        pl = loss["plane"]
        ax = fig.add_subplot(rows, cols, j + 1)
        prob = np.ma.masked_invalid(np.asarray(pl["p_lost"], dtype=float))
        mesh = ax.pcolormesh(pl["x_edges"], pl["y_edges"], prob, vmin=0.0, vmax=1.0, cmap="magma_r", shading="flat")
        lost = np.nan_to_num(_column(table, f"{label}/lost_control"), nan=0.0) > 0
        x, y = _column(table, pl["x"]), _column(table, pl["y"])
        ax.plot(x[~lost], y[~lost], "o", ms=2.5, mfc="none", color="tab:blue", label="kept control")
        ax.plot(x[lost], y[lost], "x", ms=3, color="tab:red", label="lost control")
        # a load written in units of the line torque: r = 1 puts the operating point on the unobservability line
        for axis in spec.axes:
            if any(t.kind == "load_level" for t in axis.targets) and axis.name in (pl["x"], pl["y"]):
                draw = ax.axvline if axis.name == pl["x"] else ax.axhline
                draw(1.0, color="tab:green", ls="--", lw=1.2, label="on the unobservability line (r = 1)")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel(pl["x"])
        ax.set_ylabel(pl["y"])
        if j == 0:
            ax.legend(fontsize=7, loc="best")
        fig.colorbar(mesh, ax=ax, label="P(lost control)")
    fig.suptitle(textwrap.fill(f"{spec.title}: probability of loss of control", 110), fontsize=10)
    save_png(fig, path)


def write_analysis(spec: SweepSpec, out: str | Path) -> dict[str, Any]:
    """Read the results in ``out``, write the summary, the worst runs and the figures; return the summary."""
    folder = Path(out)
    summary, table = analyse(spec, read_results(folder))
    figures = folder / "figures"
    if summary["sensitivity"]:
        _sensitivity_figure(spec, table, summary, figures / "sensitivity.png")
    if "lost_control" in summary:
        if summary["sensitivity"]:
            _loss_figure(spec, summary, figures / "lost_control.png")
        if any("x_edges" in v.get("plane", {}) for v in summary["lost_control"].values()):
            _loss_plane_figure(spec, table, summary, figures / "lost_control_plane.png")
        for v in summary["lost_control"].values():
            if "p_lost" in v.get("plane", {}):
                v["plane"]["p_lost"] = [
                    [None if not math.isfinite(x) else float(x) for x in r] for r in v["plane"]["p_lost"]
                ]
    if "plane" in summary and "skipped" not in summary["plane"]:
        _plane_figure(spec, table, summary, figures / "divergence_plane.png")
        grid = summary["plane"]["p_diverged"]
        summary["plane"]["p_diverged"] = [[None if not math.isfinite(v) else float(v) for v in r] for r in grid]
    write_json(folder / "summary.json", summary)
    buf = io.StringIO()
    worst = summary["worst"]
    if worst:
        writer = csv.DictWriter(buf, fieldnames=list(worst[0]))
        writer.writeheader()
        writer.writerows(worst)
    write_text(folder / "worst.csv", buf.getvalue())
    return summary
