"""The PNG figures of the maps: the IM plane with its unobservability line, the dq plane with the zero of the
observability vector, and the injection maps (one figure per speed)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ...report.figures import new_figure, save_png
from .axis import Axis

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["map_figures"]


class _Map(Protocol):
    """What the figures read of an :class:`~driveobs.studies.maps.ObservabilityMap` (which imports this
    module to write its figures)."""

    @property
    def kind(self) -> str: ...

    @property
    def model(self) -> str: ...

    @property
    def axes(self) -> tuple[Axis, ...]: ...

    @property
    def columns(self) -> dict[str, np.ndarray]: ...

    @property
    def info(self) -> dict[str, Any]: ...

    @property
    def shape(self) -> tuple[int, ...]: ...

    def grid(self, name: str) -> np.ndarray: ...


# ---------------------------------------------------------------------------------------------- figures
_LABEL = {
    "omega_e": r"$\omega_e$",
    "T_m": r"$T_m$",
    "i_sd": r"$i_{sd}$",
    "i_sq": r"$i_{sq}$",
    "I_HF": r"$I_{HF}$",
    "f_HF": r"$f_{HF}$",
    "omega_ref": r"$\omega_{ref}$",
    "T_l": r"$T_l$",
    "indicator": "indicator",
    "sigma_min": r"$\sigma_{min}$",
}


def _axis_label(a: Axis) -> str:
    return f"{_LABEL.get(a.name, a.name)} ({a.unit})" if a.unit else _LABEL.get(a.name, a.name)


def _save(fig: Figure, path: Path) -> Path:
    return save_png(fig, path, dpi=120)


def _log_field(v: np.ndarray, floor: float) -> tuple[np.ndarray, float, float]:
    """Values clipped to ``floor`` and a colour range spanning the data (at least one decade)."""
    a = np.where(np.isfinite(v) & (v > floor), v, floor)
    hi = float(np.nanmax(a)) if a.size else 1.0
    # the 1st percentile, so that a single singular cell does not flatten the rest of the map; lower values
    # take the darkest colour
    lo = max(floor, min(float(np.percentile(a, 1.0)), hi / 10.0))
    return a, lo, max(hi, lo * 10)


def _signed_norm(v: np.ndarray) -> tuple[Any, str]:
    """A diverging colour scale centred on 0 for signed data, a sequential one otherwise."""
    from matplotlib.colors import Normalize, TwoSlopeNorm

    lo, hi = float(np.nanmin(v)), float(np.nanmax(v))
    if lo < 0 < hi:
        lim = max(-lo, hi)
        return TwoSlopeNorm(0.0, -lim, lim), "RdBu_r"
    if hi <= 0:
        return Normalize(lo, 0.0 if lo < 0 else 1.0), "Blues_r"
    return Normalize(0.0, hi), "Reds"


def map_figures(mp: _Map, out: Path) -> list[Path]:
    """The figures of ``mp`` in the folder ``out``: ``map.png`` (and ``map_omega_<w>.png`` per further speed)."""
    if mp.kind == "im_operating":
        return [_im_figure(mp, out / "map.png")]
    if mp.kind == "sm_dq":
        return [_dq_figure(mp, out / "map.png")]
    if mp.kind == "im_closed_loop":
        return [_closed_loop_figure(mp, out / "map.png")]
    return _injection_figures(mp, out)


def _im_figure(mp: _Map, path: Path) -> Path:
    from matplotlib.colors import LogNorm, TwoSlopeNorm

    aw, aT = mp.axes
    W, T = mp.grid("omega_e"), mp.grid("T_m")
    numeric = "sigma_min" in mp.columns
    fig = new_figure(13.5 if numeric else 7.2, 5.6)
    axs = fig.subplots(1, 2 if numeric else 1, squeeze=False)[0]
    slope = float(mp.info["unobservability_line"]["slope"])
    psi = float(mp.info["psi_rd"])
    w_line = slope * aT.values()

    def line(ax: Any) -> None:
        inside = (w_line >= aw.lo) & (w_line <= aw.hi)
        ax.plot(
            w_line[inside],
            aT.values()[inside],
            "k--",
            lw=1.8,
            label=r"unobservability line $\omega_e = -\frac{R_r}{p}\frac{T_m}{\psi_{rd}^2}$",
        )
        ax.axhline(0.0, color="0.4", lw=0.6)
        ax.axvline(0.0, color="0.4", lw=0.6)
        for x, y, txt in (
            (0.97, 0.97, "motor"),
            (0.03, 0.97, "generator"),
            (0.03, 0.03, "motor"),
            (0.97, 0.03, "generator"),
        ):
            ax.text(
                x,
                y,
                txt,
                transform=ax.transAxes,
                ha="right" if x > 0.5 else "left",
                va="top" if y > 0.5 else "bottom",
                fontsize=9,
                color="0.15",
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.75},
            )
        ax.set_xlabel(_axis_label(aw))
        ax.set_ylabel(_axis_label(aT))
        ax.legend(loc="upper center", fontsize=8, framealpha=0.85)

    ind = mp.grid("indicator")
    lim = float(np.nanmax(np.abs(ind))) or 1.0
    ax = axs[0]
    pc = ax.pcolormesh(W, T, ind, cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -lim, lim), shading="auto")
    ax.contour(W, T, ind, levels=[0.0], colors="white", linewidths=0.8)
    cb = fig.colorbar(pc, ax=ax)
    cb.set_label(r"$\frac{d}{dt}\arctan(\tau_r\omega_e) + \omega_s$ (rad/s)")
    ax.set_title(r"IM observability indicator (steady state, $\psi_{rd}$" + f" = {psi:g} Wb)")
    line(ax)
    if numeric:
        ax = axs[1]
        s, lo, hi = _log_field(mp.grid("sigma_min"), 1e-12)
        pc = ax.pcolormesh(W, T, s, cmap="viridis", norm=LogNorm(lo, hi), shading="auto")
        cb = fig.colorbar(pc, ax=ax)
        cb.set_label(r"$\sigma_{min}$ of the scaled matrix (1)")
        order = len(mp.info["numeric"]["scaling"]["columns"]) - 1
        ax.set_title(r"numeric measure: $\sigma_{min}$ of the full matrix, orders 0.." + f"{order}")
        line(ax)
    fig.suptitle(f"{mp.model}: where observability is not guaranteed", fontsize=12)
    return _save(fig, path)


def _dq_figure(mp: _Map, path: Path) -> Path:
    from matplotlib.colors import LogNorm, Normalize

    ad, aq = mp.axes
    D, Q = mp.grid("i_sd"), mp.grid("i_sq")
    panels = [p for p in ("psi_O", "delta", "sigma_min") if p in mp.columns]
    fig = new_figure(5.6 * len(panels), 5.2)
    axs = fig.subplots(1, len(panels), squeeze=False)[0]
    zero = mp.info.get("psi_O_zero")
    for ax, name in zip(axs, panels):
        v = mp.grid(name)
        if name == "delta":
            norm, cmap = _signed_norm(v)
            pc = ax.pcolormesh(D, Q, v, cmap=cmap, norm=norm, shading="auto")
            label, title = r"$\Delta$ (SI)", r"determinant $\Delta$ of the partial matrix, rotor frame"
        elif name == "psi_O":
            pc = ax.pcolormesh(D, Q, v, cmap="magma", norm=Normalize(0.0, float(np.nanmax(v)) or 1.0), shading="auto")
            label, title = r"$|\Psi_\mathcal{O}|$ (Wb)", r"observability vector $|\Psi_\mathcal{O}|$"
        else:
            s, lo, hi = _log_field(v, 1e-12)
            pc = ax.pcolormesh(D, Q, s, cmap="viridis", norm=LogNorm(lo, hi), shading="auto")
            label, title = r"$\sigma_{min}$ (1)", r"$\sigma_{min}$ of the full matrix (scaled)"
        cb = fig.colorbar(pc, ax=ax)
        cb.set_label(label)
        ax.set_title(title, fontsize=10)
        if zero:
            ax.plot([zero["i_sd"]], [zero["i_sq"]], "wx", ms=10, mew=2.5)
            ax.plot([zero["i_sd"]], [zero["i_sq"]], "kx", ms=10, mew=1.2, label=r"$\Psi_\mathcal{O} = 0$")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_xlabel(_axis_label(ad))
        ax.set_ylabel(_axis_label(aq))
    w = mp.info.get("omega")
    fig.suptitle(f"{mp.model} at " + r"$\omega$" + f" = {w:g} rad/s (electrical), steady state", fontsize=12)
    return _save(fig, path)


def _positive_norm(v: np.ndarray, decades: float) -> tuple[Any, float]:
    """A colour scale for non-negative data: logarithmic over at most ``decades`` when the data span more than
    one decade, else linear from 0; and the floor that zeros are drawn at."""
    from matplotlib.colors import LogNorm, Normalize

    pos = v[np.isfinite(v) & (v > 0)]
    if not pos.size:
        return Normalize(0.0, 1.0), 0.0
    hi = float(np.max(pos))
    lo = max(float(np.min(pos)), hi * 10.0**-decades)
    if hi / lo < 10.0:
        return Normalize(0.0, hi * 1.05), 0.0
    return LogNorm(lo, hi), lo


def _injection_figures(mp: _Map, out: Path) -> list[Path]:
    axes = list(mp.info["axes"])
    speeds = list(mp.info["speeds"])
    amp, freq = mp.axes[2], mp.axes[3]
    shape = mp.shape
    lam = np.asarray(mp.columns["lambda_min"], dtype=float).reshape(shape)
    ind = np.asarray(mp.columns["indicator"], dtype=float).reshape(shape)
    F, A = np.meshgrid(freq.values(), amp.values())
    # one colour scale per measure for all speeds and axes, so that the panels compare
    lnorm, lfloor = _positive_norm(lam, 10.0)
    inorm, ifloor = _positive_norm(ind, 6.0)
    names = {"d": "d axis", "q": "q axis", "f": "field winding"}
    box = {"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.5", "alpha": 0.9}
    paths = []
    for wi, w in enumerate(speeds):
        fig = new_figure(4.8 * len(axes) + 1.4, 8.4)
        grid = fig.subplots(2, len(axes), squeeze=False)
        for ai, ax_name in enumerate(axes):
            for row, (values, norm, floor, cmap) in enumerate(
                ((lam[ai, wi], lnorm, lfloor, "viridis"), (ind[ai, wi], inorm, ifloor, "magma"))
            ):
                ax = grid[row, ai]
                pc = ax.pcolormesh(F, A, np.maximum(values, floor), cmap=cmap, norm=norm, shading="auto")
                ax.set_xscale("log" if freq.log else "linear")
                ax.set_xlabel(_axis_label(freq))
                ax.set_ylabel(_axis_label(amp))
                if row == 0:
                    ax.set_title(f"injection on the {names[ax_name]}: Gramian", fontsize=10)
                    if not np.any(values > 1e-12 * max(float(np.max(lam)), 1e-300)):
                        ax.text(
                            0.5,
                            0.5,
                            "no injection recovers\nobservability here " + r"($\lambda_{min} = 0$)",
                            transform=ax.transAxes,
                            ha="center",
                            va="center",
                            fontsize=10,
                            bbox=box,
                        )
                else:
                    ax.set_title(
                        r"injection on the " + names[ax_name] + r": RMS of $\omega - \omega_\mathcal{O}$", fontsize=10
                    )
                    if not np.any(values > 0):
                        ax.text(
                            0.5,
                            0.5,
                            r"$\omega_\mathcal{O} = \omega$ throughout",
                            transform=ax.transAxes,
                            ha="center",
                            va="center",
                            fontsize=10,
                            bbox=box,
                        )
                if ai == len(axes) - 1:
                    label = (
                        r"$\lambda_{min}(W_o)/T_w$ of the least observable direction (1)"
                        if row == 0
                        else r"RMS of $\omega - \omega_\mathcal{O}$ (rad/s)"
                    )
                    fig.colorbar(pc, ax=grid[row, :].tolist()).set_label(label)
        op = mp.info["operating_point"]
        opt = ", ".join(f"{k} = {v:g} A" for k, v in op.items())
        fig.suptitle(
            f"{mp.model}: HF injection at " + r"$\omega$" + f" = {w:g} rad/s ({opt}); "
            f"Gramian over {mp.info['window_s'] * 1e3:.3g} ms",
            fontsize=11,
        )
        name = "map.png" if wi == 0 else f"map_omega_{w:g}.png"
        paths.append(_save(fig, out / name))
    return paths


def _closed_loop_figure(mp: _Map, path: Path) -> Path:
    """One panel per run (the sensored reference, then each observer): where control was lost (red), held
    (green) or the simulation diverged (black), over the (load torque, speed reference) plane with the
    unobservability line at the rated flux."""
    runs = list(mp.info["runs"])
    cols = min(3, len(runs))
    rows = -(-len(runs) // cols)
    fig = new_figure(4.6 * cols, 4.0 * rows)
    axs = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    aw, aT = mp.axes
    W, T = mp.grid("omega_ref"), mp.grid("T_l")
    slope = float(mp.info["unobservability_line"]["slope"])
    t_line = aT.values()
    w_line = slope * t_line
    inside = (w_line >= aw.lo) & (w_line <= aw.hi)
    for ax, label in zip(axs, runs, strict=False):
        lost = mp.grid(f"lost_{label}") > 0.5
        div = mp.grid(f"diverged_{label}") > 0.5
        held = ~lost
        ax.scatter(T[held], W[held], s=14, c="tab:green", marker="o", label="held")
        ax.scatter(T[lost & ~div], W[lost & ~div], s=18, c="tab:red", marker="x", label="lost control")
        if div.any():
            ax.scatter(T[div], W[div], s=18, c="k", marker="s", label="diverged")
        ax.plot(t_line[inside], w_line[inside], "k--", lw=1.5, label=r"unobservability line ($\omega_s = 0$)")
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.axvline(0.0, color="0.5", lw=0.6)
        ax.set_title(f"{label}: lost at {int(lost.sum())} of {lost.size}", fontsize=10)
        ax.set_xlabel(_axis_label(aT))
        ax.set_ylabel(_axis_label(aw))
    for ax in axs[len(runs) :]:
        ax.set_visible(False)
    axs[0].legend(loc="lower left", fontsize=7, framealpha=0.85)
    fig.suptitle(f"{mp.model}: sensorless speed control, where each observer loses control", fontsize=12)
    return _save(fig, path)
