"""What one run of ``driveobs estimate`` has computed before anything is written."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...estimation import Estimate
from ...io import ReadReport
from ...recording import Recording
from .prepare import Filter

__all__ = ["Figure", "Run"]

FloatArray = NDArray[np.float64]
#: a figure to draw once everything has run: its name and the function that draws it into a path
Figure = tuple[str, Callable[[Path], Path]]


@dataclass
class Run:
    """The recording on the filters' grid, the filters and their estimates, and what the analysis adds:
    indicators (by source: ``"measured"`` or a filter's label), their units, the flags' summaries, the figures
    to draw, and the notes and warnings of the summary."""

    rec: Recording
    report: ReadReport | None
    filters: list[Filter]
    estimates: dict[str, Estimate]
    kind: str
    notes: list[str]
    indicators: dict[str, dict[str, FloatArray]] = field(default_factory=dict)
    indicator_units: dict[str, str] = field(default_factory=dict)
    flags: dict[str, dict[str, Any]] = field(default_factory=dict)
    figures: list[Figure] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
