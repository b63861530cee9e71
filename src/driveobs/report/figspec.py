"""What a figure of a run shows: its panels and the signals on each (read from a scenario file by
:mod:`driveobs.studies.scenario`, drawn by :mod:`driveobs.report.plots`).

Plain data, so that the figure layer does not depend on the application that reads the specs.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["FigureSpec", "PanelSpec"]


@dataclass(frozen=True)
class PanelSpec:
    """One set of axes of a figure; every listed signal is drawn on it.

    Attributes
    ----------
    recording
        Recording channels (true signals).
    states
        States drawn true and as estimated by each EKF (of ``ekfs``).
    errors
        States whose estimation error ``x_hat - x`` is drawn for each EKF (angles wrapped).
    indicators
        Indicators drawn from the true signals and from each EKF's estimates.
    ekfs
        EKF labels to draw (empty: all).
    ylabel, title
        Axis label (with the unit) and panel title; default from the signals.
    ylim
        ``(low, high)`` or empty (automatic).
    t
        Time range of this panel, s, or empty (the figure's).
    wrap
        Draw angles wrapped to (-pi, pi].
    line
        Draw the IM unobservability line ``omega_e(T_m)`` (section 4.4, figure ``obsv_line_im``) and the
        trajectory of the operating point in the ``(T_m, omega_e)`` plane instead of time signals.
    """

    recording: tuple[str, ...] = ()
    states: tuple[str, ...] = ()
    errors: tuple[str, ...] = ()
    indicators: tuple[str, ...] = ()
    ekfs: tuple[str, ...] = ()
    ylabel: str = ""
    title: str = ""
    ylim: tuple[float, ...] = ()
    t: tuple[float, ...] = ()
    wrap: bool = False
    line: bool = False


@dataclass(frozen=True)
class FigureSpec:
    """A figure (``figures/<file>.png``), equivalent to one figure of the paper's section 5.

    Attributes
    ----------
    file
        File stem.
    title
        Figure title.
    paper
        The paper's figure it stands for (label), or empty.
    t
        Time range, s, or empty (the whole run).
    shade
        Time windows to highlight (e.g. the injection), s.
    shade_label
        Legend text of the highlighted windows.
    panels
        The axes, top to bottom.
    """

    file: str
    title: str
    paper: str
    t: tuple[float, ...]
    shade: tuple[tuple[float, float], ...]
    shade_label: str
    panels: tuple[PanelSpec, ...]
