"""The map: columns over the grid of its axes, written as ``map.parquet`` and ``map.json``; and what the
three maps share (model checks, nominal values, the voltage inputs, the numeric measures at steady states).

Nothing here is keyed on a symbol's name. A model's states are found through the roles it declares
(``model.flux``, :mod:`driveobs.flux`: stator currents, rotor flux, speed, angle, rotor circuits) and its
voltages through its equations (:func:`winding_inputs`: the inputs that drive the stator windings and the
field winding); a model without roles is refused with a reason naming it and the missing ``[flux]`` table.
The map's columns ``omega_e``, ``T_m``, ``i_sd``, ``i_sq``, ``I_HF``, ``f_HF``, ``indicator``... are the
map's axes and measures, named after the paper, not model symbols; the steady-state signals follow them
under the model's own names (:func:`signal_columns`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
import sympy as sp

from ...atomic import atomic_path
from ...errors import MapError
from ...flux import InductionRoles, SynchronousFlux, rotor_frame_symbol
from ...jsonfile import OMIT_IF_NONE, write_json
from ...model import Model
from .axis import Axis, AxisSummary, FloatArray

MapKind = Literal["im_operating", "sm_dq", "sm_injection", "im_closed_loop"]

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


# ------------------------------------------------------------------------------------- the model's roles
#: how a steady state's states are found: through the roles the model declares, never by their names
_ROLES_HINT = {
    "induction": '[flux] table of kind "induction" (stator, rotor_flux, speed, torque)',
    "synchronous": '[flux] table of kind "synchronous" (stator, angle, speed, psi_sd, psi_sq[, rotor])',
}


def _refuse_roles(model: Model, kind: str) -> MapError:
    roles = model.flux
    has = "declares no [flux] table" if roles is None else f"declares a [flux] table of kind {roles.kind!r}"
    return MapError(
        f"model {model.name!r} {has}; the {kind}-machine maps find its states through the roles of a "
        f"{_ROLES_HINT[kind]} (see driveobs.flux), not through their names"
    )


def induction_roles(model: Model) -> InductionRoles:
    """The model's declared induction-machine roles, or a :class:`MapError` naming the missing ``[flux]`` table."""
    if not isinstance(model.flux, InductionRoles):
        raise _refuse_roles(model, "induction")
    return model.flux


def synchronous_roles(model: Model) -> SynchronousFlux:
    """The model's declared synchronous-machine flux linkages, or a :class:`MapError` naming the missing table."""
    if not isinstance(model.flux, SynchronousFlux):
        raise _refuse_roles(model, "synchronous")
    return model.flux


def require_kind(model: Model, kind: str) -> None:
    """Refuse a model that does not declare the roles of an ``"induction"`` or ``"synchronous"`` machine."""
    if kind == "induction":
        induction_roles(model)
    elif kind == "synchronous":
        synchronous_roles(model)
    else:
        raise MapError(f"unknown machine kind {kind!r} (induction or synchronous)")


def field_current(model: Model) -> str | None:
    """The state of the field winding (the rotor circuit driven by a voltage input) of a synchronous machine,
    or None for a machine without rotor circuits; refused for more than one rotor circuit or an undriven one."""
    roles = synchronous_roles(model)
    if not roles.rotor:
        return None
    if len(roles.rotor) > 1:
        raise MapError(
            f"model {model.name!r} has {len(roles.rotor)} rotor circuits ({', '.join(roles.rotor_currents)}); the "
            "synchronous-machine maps take at most one, the field winding"
        )
    if winding_inputs(model).rotor[0] is None:
        raise MapError(
            f"model {model.name!r}: no input drives the rotor circuit {roles.rotor_currents[0]!r} (d psi/dt of its "
            "[flux.rotor] linkage along the dynamics has no input term); the maps take a field winding with its voltage"
        )
    return roles.rotor_currents[0]


def nominal_value(model: Model, name: str) -> float:
    """The nominal value of the state or input ``name`` (a name taken from the model's roles)."""
    for v in (*model.states, *model.inputs):
        if v.name == name:
            return float(v.nominal)
    raise MapError(f"model {model.name!r} has no state or input {name!r}")


# -------------------------------------------------------------------------------------- the voltage inputs
@dataclass(frozen=True)
class WindingInputs:
    """Which inputs drive which windings, found from the model's equations.

    Attributes
    ----------
    stator
        The stator voltages ``(alpha, beta)``: the inputs that drive the stator windings (the stator currents
        of an induction machine, the stator flux linkages of a synchronous machine), one each.
    rotor
        Per rotor circuit of a synchronous machine (in the order of ``[flux.rotor]``), the input that drives
        its flux linkage (e.g. the field voltage), or None.
    """

    stator: tuple[str, str]
    rotor: tuple[str | None, ...] = ()


def _winding_rows(model: Model) -> tuple[sp.Matrix, list[str], int]:
    """The rows whose input terms tell the voltages apart, their names and how many are windings.

    Induction machine: the stator-current and rotor-flux rows of ``f`` (the rotor flux rows must be free of
    inputs). Synchronous machine: ``d psi/dt`` along ``f`` of the stator flux linkages (stationary frame, from
    the declared ``psi_sd``, ``psi_sq``) and of each rotor circuit's flux linkage.
    """
    f = dict(zip(model.state_names, model.f))
    roles = model.flux
    if isinstance(roles, InductionRoles):
        names = [*roles.stator, *roles.rotor_flux]
        return sp.Matrix([f[n] for n in names]), names, 2
    roles = synchronous_roles(model)
    theta = model.sym(roles.angle)
    i_a, i_b = model.syms(" ".join(roles.stator))
    c, s = sp.cos(theta), sp.sin(theta)
    dq = {rotor_frame_symbol("i_sd"): c * i_a + s * i_b, rotor_frame_symbol("i_sq"): -s * i_a + c * i_b}
    psi_d, psi_q = (sp.sympify(e).xreplace(dq) for e in (roles.psi_sd, roles.psi_sq))
    psi = sp.Matrix(
        [c * psi_d - s * psi_q, s * psi_d + c * psi_q, *(sp.sympify(e).xreplace(dq) for _, e in roles.rotor)]
    )
    names = [*(f"psi of {n}" for n in roles.stator), *(f"psi of {n}" for n in roles.rotor_currents)]
    return psi.jacobian(model.x) * model.f, names, 2 + len(roles.rotor)


def _input_pattern(model: Model, rows: sp.Matrix) -> np.ndarray:
    """Whether each input enters each row (its coefficient is non-zero at deterministic sample points of the
    states and inputs, on the scale of their nominal values, at the model's parameter values)."""
    num = model.numeric_substitution()
    G = sp.Matrix(model.expand(rows)).jacobian(model.u).xreplace(num)
    fn = sp.lambdify([*model.x, *model.u], G, modules="numpy")
    rng = np.random.default_rng(20080501)
    scale = np.array([math.pi if v.angle else v.nominal for v in model.states])
    u_scale = np.array([v.nominal for v in model.inputs])
    vals = np.array(
        [
            np.asarray(
                fn(*(rng.uniform(-1.0, 1.0, model.n) * scale), *(rng.uniform(-1.0, 1.0, u_scale.size) * u_scale))
            )
            for _ in range(5)
        ],
        dtype=float,
    )
    mag = np.max(np.abs(vals), axis=0)  # rows x inputs
    if not np.all(np.isfinite(mag)):
        raise MapError(f"model {model.name!r}: the input coefficients of its windings are not finite")
    row_scale = np.max(mag, axis=1, keepdims=True)
    return np.asarray(mag > 1e-9 * np.where(row_scale > 0, row_scale, 1.0))


@cache
def winding_inputs(model: Model) -> WindingInputs:
    """The stator voltages (and the rotor circuits' voltages) of ``model``, found from its equations (see
    :class:`WindingInputs`); the other inputs (e.g. a load torque) must not enter the windings."""
    if model.flux is None:
        raise MapError(
            f"model {model.name!r} declares no [flux] table; the maps find its windings and their voltages through "
            "the roles of one (see driveobs.flux)"
        )
    rows, names, windings = _winding_rows(model)
    hit = _input_pattern(model, rows)
    inputs = model.input_names
    stator: list[str] = []
    for r in range(2):
        cols = [inputs[j] for j in np.flatnonzero(hit[r])]
        if len(cols) != 1 or cols[0] in stator:
            raise MapError(
                f"model {model.name!r}: the stator winding {names[r]!r} is driven by {cols or 'no input'}; the maps "
                "need one stator voltage input per axis (alpha, beta)"
            )
        stator.append(cols[0])
    rotor: list[str | None] = []
    for r in range(2, windings):
        cols = [inputs[j] for j in np.flatnonzero(hit[r])]
        if len(cols) > 1 or set(cols) & set(stator):
            raise MapError(
                f"model {model.name!r}: the rotor circuit {names[r]!r} is driven by {cols}; expected one input"
            )
        rotor.append(cols[0] if cols else None)
    driving = {*stator, *(r for r in rotor if r is not None)}
    for r in range(rows.rows):
        stray = [inputs[j] for j in np.flatnonzero(hit[r]) if inputs[j] not in driving or r >= windings]
        if stray:
            raise MapError(
                f"model {model.name!r}: the input {stray[0]!r} enters the {names[r]!r} equation; the maps hold every "
                "input but the stator voltages constant in steady state"
            )
    return WindingInputs((stator[0], stator[1]), tuple(rotor))


def check_signal_names(model: Model, columns: Collection[str], names: Sequence[str]) -> None:
    """Refuse a model whose state or input in ``names`` (the steady-state signals of a map) has the name of one
    of the map's own ``columns`` (its axes and measures, named after the paper, not after the model)."""
    for name in names:
        if name in columns:
            raise MapError(
                f"model {model.name!r}: its symbol {name!r} has the name of the map's column {name!r} (the map's "
                "axes and measures are named after the paper, not after the model); rename it in the model"
            )


def signal_columns(
    model: Model,
    ss: Mapping[str, FloatArray],
    cols: dict[str, FloatArray],
    units: dict[str, str],
    names: Sequence[str],
) -> None:
    """Add the steady-state signals ``names`` (the model's own state and input names) to the map's columns.

    The map's axes and measures (``omega_e``, ``T_m``, ``i_sd``, ...) are the map's names, not model symbols: a
    model symbol with the name of one of them is refused rather than hidden.
    """
    check_signal_names(model, cols, names)
    unit = {v.name: v.unit for v in (*model.states, *model.inputs)}
    for name in names:
        cols[name] = ss[name]
        units[name] = unit.get(name, "")


def steady_input_derivatives(model: Model, ss: Mapping[str, FloatArray], omega: FloatArray, K: int) -> FloatArray:
    """The input derivatives of orders ``0..K`` at the steady states ``ss``: the stator voltages (found by
    :func:`winding_inputs`) rotate at ``omega``, every other input is constant."""
    from ...observability.measures import rotating_derivatives

    N = omega.shape[0]
    ud = np.zeros((N, len(model.inputs), K + 1))
    v_a, v_b = winding_inputs(model).stator
    da, db = rotating_derivatives(ss[v_a], ss[v_b], omega, K)
    for j, name in enumerate(model.input_names):
        if name == v_a:
            ud[:, j] = da
        elif name == v_b:
            ud[:, j] = db
        else:
            ud[:, j, 0] = ss[name]  # e.g. the field voltage: constant in steady state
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
