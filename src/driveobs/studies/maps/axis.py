"""The axes of a map grid: a range and a number of points (or explicit points), and how ``map.json`` shows them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ...errors import MapError
from ...jsonfile import OMIT_IF_NONE

FloatArray = NDArray[np.float64]

__all__ = ["Axis", "AxisSummary", "FloatArray"]


@dataclass(frozen=True)
class Axis:
    """One axis of a map grid.

    Attributes
    ----------
    name
        The axis' name (the column of ``map.parquet``), e.g. ``"omega_e"``: the map's name after the paper,
        not a symbol of the model.
    lo, hi
        Range, in ``unit``.
    n
        Number of grid points (``>= 1``; with 1 the axis is the single value ``lo``).
    unit
        SI unit.
    log
        Logarithmic spacing (``lo > 0``).
    points
        Explicit values instead of a spacing (e.g. a list of speeds, or the indices of categories).
    """

    name: str
    lo: float
    hi: float
    n: int
    unit: str = ""
    log: bool = False
    points: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        where = f"axis {self.name!r}"
        if not (math.isfinite(self.lo) and math.isfinite(self.hi)):
            raise MapError(f"{where}: the range must be finite, got {self.lo!r}:{self.hi!r}")
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 1:
            raise MapError(f"{where}: the number of points must be a positive integer, got {self.n!r}")
        if self.points:
            if len(self.points) != self.n:
                raise MapError(f"{where}: {len(self.points)} points given for n = {self.n}")
            return
        if self.n > 1 and not self.hi > self.lo:
            raise MapError(f"{where}: the upper bound {self.hi!r} must exceed the lower bound {self.lo!r}")
        if self.log and self.lo <= 0:
            raise MapError(f"{where}: a logarithmic axis needs a positive lower bound, got {self.lo!r}")

    def values(self) -> FloatArray:
        if self.points:
            return np.array(self.points, dtype=float)
        if self.n == 1:
            return np.array([float(self.lo)])
        if self.log:
            return np.geomspace(self.lo, self.hi, self.n)
        return np.linspace(self.lo, self.hi, self.n)

    def describe(self) -> AxisSummary:
        """The axis in ``map.json``."""
        return AxisSummary(self.name, self.lo, self.hi, self.n, self.unit, self.log, list(self.points) or None)


@dataclass(frozen=True)
class AxisSummary:
    """An axis in ``map.json``."""

    name: str
    lo: float
    hi: float
    n: int
    unit: str
    log: bool
    points: list[float] | None = field(default=None, metadata=OMIT_IF_NONE)
