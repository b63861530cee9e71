"""Figures of the paper's simulation studies (section 5) as PNG files (matplotlib, Agg canvas, no pyplot).

A figure is described in the scenario file (:class:`~driveobs.report.figspec.FigureSpec`): panels stacked top to
bottom on a shared time axis, each drawing recording channels, states (true and estimated by each EKF on
the same axes), estimation errors (angles wrapped to (-pi, pi]) or observability indicators (from the true
signals and from each EKF's estimates). A panel may instead draw the IM unobservability line of section 4.4
(figure ``obsv_line_im``) with the operating point's trajectory in the ``(T_m, omega_e)`` plane.

Files are written atomically (:func:`driveobs.atomic.atomic_path`), so a reader never sees a half-written
PNG.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..errors import PlotError
from ..frames import wrap_angle
from .figspec import FigureSpec, PanelSpec
from .figures import broken_line, legend_outside, new_figure, save_png, thin

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["PlotData", "PlotError", "pretty", "render_figure"]

FloatArray = NDArray[np.float64]

#: the paper's symbols in matplotlib mathtext
_PRETTY = {
    "t": r"$t$",
    "theta": r"$\theta$",
    "omega": r"$\omega$",
    "omega_e": r"$\omega_e$",
    "i_sa": r"$i_{s\alpha}$",
    "i_sb": r"$i_{s\beta}$",
    "i_f": r"$i_f$",
    "i_d": r"$i_{sd}$",
    "i_q": r"$i_{sq}$",
    "i_d_ref": r"$i_d^\#$",
    "i_q_ref": r"$i_q^\#$",
    "i_f_ref": r"$i_f^\#$",
    "v_sa": r"$v_{s\alpha}$",
    "v_sb": r"$v_{s\beta}$",
    "v_f": r"$v_f$",
    "v_d": r"$v_{sd}$",
    "v_q": r"$v_{sq}$",
    "psi_ra": r"$\psi_{r\alpha}$",
    "psi_rb": r"$\psi_{r\beta}$",
    "psi_rd": r"$|\Psi_r|$",
    "T_r": r"$T_r$",
    "T_l": r"$T_l$",
    "T_m": r"$T_m$",
    "omega_O": r"$\omega_\mathcal{O}$",
    "theta_O": r"$\theta_\mathcal{O}$",
    "psi_Od": r"$\Psi_{\mathcal{O}d}$",
    "psi_Oq": r"$\Psi_{\mathcal{O}q}$",
    "omega_minus_omega_O": r"$\omega - \omega_\mathcal{O}$",
    "omega_s": r"$\omega_s$",
    "phi_s": r"$\varphi_s$",
    "darctan": r"$\frac{d}{dt}\arctan(\tau_r\omega_e)$",
    "condition": r"$\frac{d}{dt}\arctan(\tau_r\omega_e) + \omega_s$",
    "omega_r": r"$\omega_r$",
    "delta_y2": r"$\Delta_{y2}^{IM}$",
    "omega_e_line": r"$\omega_e$ of the unobservability line",
    "omega_e_minus_line": r"$\omega_e - \omega_{e,\mathrm{line}}$",
}

#: true signals: black for the first signal of a panel, then these
_TRUE_COLOURS = ("black", "tab:orange", "tab:purple", "tab:brown", "tab:olive", "tab:cyan")
#: one colour per EKF; the line style tells a panel's signals apart
_EKF_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:pink", "tab:gray")
_EKF_STYLES = ("--", ":", "-.", (0, (5, 1, 1, 1)))
#: recording channels of a panel with several of them
_RECORDING_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def pretty(name: str) -> str:
    """The paper's symbol for ``name`` (mathtext), or the name itself."""
    return _PRETTY.get(name, name.replace("_", r"\_"))


@dataclass(frozen=True)
class PlotData:
    """Everything a figure may draw, from one run of a scenario.

    Attributes
    ----------
    t
        Sample times, s.
    true
        True signals by name: the recording's channels and the true values of every estimated state.
    units
        SI unit of every signal and indicator by name.
    estimates
        EKF label -> state -> estimate.
    true_indicators
        Indicator -> values from the true signals.
    estimated_indicators
        EKF label -> indicator -> values from that filter's estimates.
    angles
        Names of the angle states (wrapped when compared or when a panel asks for it).
    line
        ``omega_e(T_m, psi_rd)`` of the IM unobservability line (section 4.4), or ``None``.
    """

    t: FloatArray
    true: Mapping[str, FloatArray]
    units: Mapping[str, str]
    estimates: Mapping[str, Mapping[str, FloatArray]] = field(default_factory=dict)
    true_indicators: Mapping[str, FloatArray] = field(default_factory=dict)
    estimated_indicators: Mapping[str, Mapping[str, FloatArray]] = field(default_factory=dict)
    angles: frozenset[str] = frozenset()
    line: Callable[[FloatArray, FloatArray], FloatArray] | None = None


def _mask(t: FloatArray, span: Sequence[float]) -> NDArray[np.bool_]:
    if not span:
        return np.ones(t.shape, dtype=bool)
    tol = 1e-9 * max(1.0, abs(span[1]))
    return (t >= span[0] - tol) & (t <= span[1] + tol)


#: lines longer than this many points are thinned (:func:`driveobs.report.figures.thin`: same picture, faster)
_MAX_POINTS = 6000


def _decimate(t: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    return thin(t, y, _MAX_POINTS)


def _xy(t: FloatArray, y: FloatArray, wrap: bool) -> tuple[FloatArray, FloatArray]:
    """The line of a signal; an angle (``wrap``) wrapped to (-pi, pi] with breaks at the wraps."""
    if not wrap:
        return _decimate(t, y)
    return broken_line(t, np.asarray(wrap_angle(y), dtype=float), _MAX_POINTS)


def _ekf_colour(labels: Sequence[str], label: str) -> str:
    return _EKF_COLOURS[list(labels).index(label) % len(_EKF_COLOURS)]


def _get(table: Mapping[str, FloatArray], name: str, what: str) -> FloatArray:
    if name not in table:
        raise PlotError(f"no {what} {name!r} to plot (have: {', '.join(table) or 'none'})")
    return table[name]


def _unit_label(names: Sequence[str], units: Mapping[str, str]) -> str:
    found = {units.get(n, "") for n in names}
    if len(found) == 1:
        u = found.pop()
        return f"({u})" if u else ""
    return ""


def _time_panel(ax: Axes, panel: PanelSpec, data: PlotData, mask: NDArray[np.bool_]) -> None:
    t = data.t[mask]
    all_labels = list(data.estimates)
    labels = list(panel.ekfs) or all_labels
    names: list[str] = []
    k = 0  # index of the signal in the panel: picks the true colour and the estimates' line style

    def true_line(x: FloatArray, y: FloatArray, label: str) -> None:
        x, y = _decimate(x, y)
        ax.plot(x, y, color=_TRUE_COLOURS[k % len(_TRUE_COLOURS)], linewidth=1.4, label=label)

    def ekf_line(x: FloatArray, y: FloatArray, ekf: str, label: str, solid: bool = False) -> None:
        x, y = _decimate(x, y)
        ax.plot(
            x,
            y,
            color=_ekf_colour(all_labels, ekf),
            linewidth=1.0,
            alpha=0.9,
            linestyle="-" if solid else _EKF_STYLES[k % len(_EKF_STYLES)],
            label=label,
        )

    several = len(panel.recording) > 1
    # with a single signal the axis label names it and the legend only tells the sources apart
    single = len(panel.recording) + len(panel.states) + len(panel.errors) + len(panel.indicators) == 1

    def name_of(name: str, source: str) -> str:
        source = source.replace("EKF ekf", "EKF")
        return source if single else f"{pretty(name)} ({source})"

    for name in panel.recording:
        y = _get(data.true, name, "recorded signal")[mask]
        x, yy = _xy(t, y, panel.wrap and name in data.angles)
        colour = _RECORDING_COLOURS[k % len(_RECORDING_COLOURS)] if several else _TRUE_COLOURS[k]
        ax.plot(x, yy, color=colour, linewidth=1.2, label=pretty(name))
        k += 1
        names.append(name)
    for name in panel.states:
        wrap = panel.wrap and name in data.angles
        x, yy = _xy(t, _get(data.true, name, "true state")[mask], wrap)
        true_line(x, yy, name_of(name, "true"))
        for label in labels:
            est = _get(data.estimates[label], name, f"state estimated by {label!r}")[mask]
            x, yy = _xy(t, est, wrap)
            ekf_line(x, yy, label, name_of(name, f"EKF {label}"))
        k += 1
        names.append(name)
    for name in panel.errors:
        for label in labels:
            est = _get(data.estimates[label], name, f"state estimated by {label!r}")
            err = est - _get(data.true, name, "true state")
            if name in data.angles:
                err = np.asarray(wrap_angle(err), dtype=float)
            ekf_line(
                t, err[mask], label, name_of(name, f"EKF {label}") + r": $\hat{x} - x$", solid=len(panel.errors) == 1
            )
        k += 1
        names.append(name)
    for name in panel.indicators:
        true_line(t, _get(data.true_indicators, name, "indicator")[mask], name_of(name, "true signals"))
        for label in labels:
            if label not in data.estimated_indicators:
                continue
            est = _get(data.estimated_indicators[label], name, f"indicator from {label!r}")[mask]
            ekf_line(t, est, label, name_of(name, f"EKF {label} estimates"))
        k += 1
        names.append(name)
    if panel.errors:
        ax.axhline(0.0, color="0.5", linewidth=0.6)
    default = f"{', '.join(pretty(n) for n in dict.fromkeys(names))} {_unit_label(names, data.units)}"
    ax.set_ylabel(panel.ylabel or default)


def _line_panel(ax: Axes, panel: PanelSpec, data: PlotData, mask: NDArray[np.bool_], fig: Figure) -> None:
    if data.line is None:
        raise PlotError("a line panel needs the induction-machine indicators (the unobservability line)")
    T_m = _get(data.true_indicators, "T_m", "indicator")[mask]
    w = _get(data.true_indicators, "omega_e", "indicator")[mask]  # the declared speed (reproduce.indicators)
    psi = _get(data.true_indicators, "psi_rd", "indicator")[mask]
    t = data.t[mask]
    step = max(1, t.size // 4000)
    sc = ax.scatter(T_m[::step], w[::step], c=t[::step], s=4, cmap="viridis", label="operating point (true)")
    fig.colorbar(sc, ax=ax, label=r"$t$ (s)", pad=0.01)
    lo, hi = min(float(np.nanmin(T_m)), 0.0), max(float(np.nanmax(T_m)), 0.0)
    span = max(hi - lo, 1e-9)
    grid = np.linspace(lo - 0.1 * span, hi + 0.1 * span, 200)
    for q, style in ((float(np.nanmin(psi)), "-"), (float(np.nanmax(psi)), "--")):
        line = data.line(grid, np.full(grid.shape, q))
        slope = float(data.line(np.ones(1), np.full(1, q))[0])  # the model's own line: omega_e = slope T_m
        label = f"unobservability line $\\omega_e = {slope:.4g}\\,T_m$ rad/s per N m, $|\\Psi_r|$ = {q:.4f} Wb"
        ax.plot(grid, line, color="tab:red", linestyle=style, linewidth=1.3, label=label)
    ax.axhline(0.0, color="0.6", linewidth=0.6)
    ax.axvline(0.0, color="0.6", linewidth=0.6)
    ax.set_xlabel(r"electromagnetic torque $T_m$ (N m)")
    ax.set_ylabel(panel.ylabel or r"electrical rotor speed $\omega_e$ (rad/s)")


def render_figure(spec: FigureSpec, data: PlotData, path: Path) -> Path:
    """Draw ``spec`` from ``data`` and write it to ``path`` (PNG, atomically).

    Raises
    ------
    PlotError
        If a panel names a signal that ``data`` does not have.
    """
    n = len(spec.panels)
    fig = new_figure(12.5, 1.2 + 2.8 * n)
    axes = fig.subplots(n, 1, squeeze=False)[:, 0]
    all_time = all(not p.line for p in spec.panels)
    for ax, panel in zip(axes, spec.panels, strict=True):
        span = panel.t or spec.t
        mask = _mask(data.t, span)
        if panel.line:
            _line_panel(ax, panel, data, mask, fig)
        else:
            _time_panel(ax, panel, data, mask)
            for k, (a, b) in enumerate(spec.shade):
                ax.axvspan(
                    a,
                    b,
                    color="gold",
                    alpha=0.25,
                    linewidth=0,
                    zorder=0,
                    label=spec.shade_label if k == 0 and spec.shade_label else None,
                )
            lo, hi = (span[0], span[1]) if span else (float(data.t[0]), float(data.t[-1]))
            ax.set_xlim(lo, hi)
            ax.set_xlabel(r"time $t$ (s)")
        if panel.ylim:
            ax.set_ylim(panel.ylim[0], panel.ylim[1])
        if panel.title:
            ax.set_title(panel.title, fontsize=10)
        ax.grid(True, linewidth=0.4, alpha=0.6)
        legend_outside(ax)
    if all_time and n > 1 and not any(p.t for p in spec.panels):
        for ax in axes[:-1]:
            ax.set_xlabel("")
    title = spec.title + (f"  (paper: {spec.paper})" if spec.paper else "")
    fig.suptitle(title, fontsize=11)
    return save_png(fig, path)
