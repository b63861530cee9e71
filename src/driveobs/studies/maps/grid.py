"""The map: columns over the grid of its axes, written as ``map.parquet`` and ``map.json``; and what the
three maps share (model checks, nominal values, the numeric measures at steady states)."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ...atomic import atomic_path
from ...errors import MapError
from ...jsonfile import OMIT_IF_NONE, write_json
from ...model import Model
from .axis import Axis, AxisSummary, FloatArray

MapKind = Literal["im_operating", "sm_dq", "sm_injection"]

__all__ = ["Axis", "AxisSummary", "FloatArray", "MapError", "MapKind", "MapSummary", "ObservabilityMap"]


@dataclass(frozen=True)
class MapSummary:
    """``map.json``: kind, model, axes, measures with units and ranges, settings and the files written."""

    kind: str
    model: str
    points: int
    axes: list[AxisSummary]
    measures: list[str]
    units: dict[str, str]
    #: settings and derived quantities of the map (per kind; see :class:`ObservabilityMap`)
    info: dict[str, Any]
    #: measure -> [smallest, largest] finite value
    ranges: dict[str, list[float]]
    files: list[str] | None = field(default=None, metadata=OMIT_IF_NONE)


@dataclass(frozen=True, eq=False)
class ObservabilityMap:
    """A grid of operating points and the observability measures there.

    Attributes
    ----------
    kind
        ``"im_operating"``, ``"sm_dq"`` or ``"sm_injection"``.
    model
        The machine model's name.
    axes
        The grid axes, slowest first (the columns are flattened in C order over them).
    columns
        Column name -> values (axes first, then measures and steady-state signals), each of the grid's size.
    units
        Column name -> SI unit.
    measures
        The names of the measure columns (the rest are axes and steady-state signals).
    info
        Settings and derived quantities (JSON-serialisable), e.g. ``psi_rd`` and the line's slope.
    """

    kind: MapKind
    model: str
    axes: tuple[Axis, ...]
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    measures: tuple[str, ...]
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(a.n for a in self.axes)

    def __len__(self) -> int:
        return int(np.prod(self.shape))

    def grid(self, name: str) -> np.ndarray:
        """Column ``name`` reshaped to the grid."""
        if name not in self.columns:
            raise MapError(f"the map has no column {name!r}; it has {', '.join(self.columns)}")
        return np.asarray(self.columns[name]).reshape(self.shape)

    def to_frame(self) -> Any:
        """A :class:`pandas.DataFrame` with the columns in order."""
        import pandas as pd

        return pd.DataFrame({k: np.asarray(v) for k, v in self.columns.items()})

    def summary(self, files: list[str] | None = None) -> MapSummary:
        """What ``map.json`` holds: kind, model, axes, columns with units, measures, settings, ranges."""
        ranges: dict[str, list[float]] = {}
        for name in self.measures:
            v = np.asarray(self.columns[name])
            if v.dtype.kind == "f" and np.isfinite(v).any():
                ranges[name] = [float(np.nanmin(v[np.isfinite(v)])), float(np.nanmax(v[np.isfinite(v)]))]
        return MapSummary(
            self.kind,
            self.model,
            len(self),
            [a.describe() for a in self.axes],
            list(self.measures),
            dict(self.units),
            self.info,
            ranges,
            files,
        )

    def write(self, out: str | os.PathLike[str], *, figures: bool = True) -> list[Path]:
        """Write ``map.parquet``, ``map.json`` and (unless ``figures`` is false) the PNG figures into ``out``."""
        from .figures import map_figures

        target = Path(out)
        target.mkdir(parents=True, exist_ok=True)
        df = self.to_frame()
        written = [_atomic(target / "map.parquet", lambda p: df.to_parquet(p, index=False))]
        pngs = map_figures(self, target) if figures else []
        summary = self.summary(["map.parquet", "map.json", *(p.name for p in pngs)])
        written.append(write_json(target / "map.json", summary))
        return written + pngs


def _atomic(path: Path, write: Callable[[str], Any]) -> Path:
    """Call ``write(tmp)`` on a temporary name, then put it in place (:func:`driveobs.atomic.atomic_path`)."""
    with atomic_path(path) as tmp:
        write(str(tmp))
    return path


def require_kind(model: Model, kind: str) -> None:
    names = set(model.state_names)
    if kind == "induction" and not {"i_sa", "i_sb", "psi_ra", "psi_rb", "omega_e"} <= names:
        raise MapError(f"model {model.name!r} is not an induction machine (states i_sa, i_sb, psi_ra, psi_rb, omega_e)")
    if kind == "synchronous" and not {"i_sa", "i_sb", "omega", "theta"} <= names:
        raise MapError(f"model {model.name!r} is not a synchronous machine (states i_sa, i_sb, omega, theta)")


def nominal_value(model: Model, name: str, default: float) -> float:
    return float(next((v.nominal for v in (*model.states, *model.inputs) if v.name == name), default))


def steady_input_derivatives(model: Model, ss: Mapping[str, FloatArray], omega: FloatArray, K: int) -> FloatArray:
    from ...observability.measures import rotating_derivatives

    N = omega.shape[0]
    ud = np.zeros((N, len(model.inputs), K + 1))
    da, db = rotating_derivatives(ss["v_sa"], ss["v_sb"], omega, K)
    for j, name in enumerate(model.input_names):
        if name == "v_sa":
            ud[:, j] = da
        elif name == "v_sb":
            ud[:, j] = db
        else:
            ud[:, j, 0] = ss[name]  # the field voltage is constant in steady state
    return ud


def numeric_measures(
    model: Model, ss: Mapping[str, FloatArray], omega: FloatArray, threads: int | None
) -> tuple[dict[str, FloatArray], dict[str, str]]:
    """The numeric full-order measures at the steady states ``ss`` (every state by name) turning at
    ``omega``: ``sigma_min``, ``sigma_max``, ``condition`` and ``rank`` of the scaled observability matrix of
    orders ``0..n-1`` (:func:`driveobs.observability.measures.measures_at`), with their units."""
    from ...observability.measures import measures_at

    X = np.stack([ss[s] for s in model.state_names], axis=1)
    meas = measures_at(model, X, steady_input_derivatives(model, ss, omega, model.n - 1), threads=threads)
    cols = {
        "sigma_min": meas.sigma_min.copy(),
        "sigma_max": meas.sigma_max.copy(),
        "condition": meas.condition_number,
        "rank": meas.rank.astype(float),
    }
    return cols, {name: "1" for name in cols}
