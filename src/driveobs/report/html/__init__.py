"""The HTML report of an output folder (``driveobs report D``): one self-contained file that opens offline.

:func:`build_report` collects the runs below a folder (:mod:`.collect`), renders each (:mod:`.sections`):
formulas by KaTeX, interactive figures by Plotly with min/max decimation (:mod:`.decimate`), sortable
tables, provenance, and inlines the JavaScript and CSS once (:mod:`.assets`).
"""

from .build import SIZE_LIMIT_BYTES, build_report, write_report
from .decimate import decimate, minmax_indices

__all__ = ["SIZE_LIMIT_BYTES", "build_report", "decimate", "minmax_indices", "write_report"]
