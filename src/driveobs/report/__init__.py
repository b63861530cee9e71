"""What a person reads: figures (one figure layer), the figures a scenario names, plot thinning, RMS/max
metrics and LaTeX formatting of the results (:mod:`driveobs.report.figures`, :mod:`~driveobs.report.figspec`,
:mod:`~driveobs.report.plots`, :mod:`~driveobs.report.metrics`, :mod:`~driveobs.report.latex`).

Each name is imported from its module on first use (see :mod:`driveobs.lazy`). The LaTeX printer is
:func:`driveobs.report.latex.latex` (not exported here: the name is its module's).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .figspec import FigureSpec as FigureSpec
    from .figspec import PanelSpec as PanelSpec
    from .figures import Line as Line
    from .figures import new_figure as new_figure
    from .figures import save_png as save_png
    from .figures import thin as thin
    from .figures import time_figure as time_figure
    from .metrics import MetricsError as MetricsError
    from .metrics import Window as Window
    from .metrics import error_metrics as error_metrics
    from .metrics import estimation_error as estimation_error
    from .metrics import finite_max_abs as finite_max_abs
    from .metrics import finite_rms as finite_rms
    from .metrics import indicator_metrics as indicator_metrics
    from .metrics import max_abs as max_abs
    from .metrics import rms as rms
    from .metrics import window_mask as window_mask
    from .plots import PlotData as PlotData
    from .plots import PlotError as PlotError
    from .plots import render_figure as render_figure

#: public name -> the module that defines it (imported on first use: see :mod:`driveobs.lazy`)
_EXPORTS: dict[str, str] = {
    "FigureSpec": ".figspec",
    "PanelSpec": ".figspec",
    "Line": ".figures",
    "new_figure": ".figures",
    "save_png": ".figures",
    "thin": ".figures",
    "time_figure": ".figures",
    "MetricsError": ".metrics",
    "Window": ".metrics",
    "error_metrics": ".metrics",
    "estimation_error": ".metrics",
    "finite_max_abs": ".metrics",
    "finite_rms": ".metrics",
    "indicator_metrics": ".metrics",
    "max_abs": ".metrics",
    "rms": ".metrics",
    "window_mask": ".metrics",
    "PlotData": ".plots",
    "PlotError": ".plots",
    "render_figure": ".plots",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
