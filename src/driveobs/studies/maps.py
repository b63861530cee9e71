"""Observability maps over an operating envelope: where a drive becomes weak, and what injection recovers.

Three maps, each a grid of steady operating points derived from the machine's own model (no formula of the
paper is typed in: steady states are solved by sympy from the model's equations, indicators come from
:mod:`driveobs.observability.conditions`, numeric measures from :mod:`driveobs.observability.measures` and
the Gramian from :mod:`driveobs.observability.gramian`):

``im_operating_map`` (induction machine, the ``(omega_e, T_m)`` plane, section 4.4)
    At each point the rotating steady state with the rotor flux ``psi_rd`` (flux along alpha at ``t = 0``,
    turning at the stator frequency ``omega_s``), solved from ``dPsi_r/dt = omega_s J_2 Psi_r``,
    ``dI_s/dt = omega_s J_2 I_s``, ``domega_e/dt = 0`` and the torque ``T_m``. Measures: the paper's
    indicator ``d/dt arctan(tau_r omega_e) + omega_s`` (eq. ``cond_obsv_im``; ``omega_s`` in steady
    state), ``Delta_y2`` (eq. ``delta_im``) and the smallest singular value and condition number of the
    full observability matrix (orders 0..5, the voltage derivatives of the rotating phasor). The
    unobservability line ``omega_e = -(R_r/p) T_m / psi_rd^2`` (derived by
    :func:`~driveobs.observability.conditions.unobservability_line`) is drawn over them: the paper's
    figure ``obsv_line_im``, computed.
``sm_dq_map`` (synchronous machines at speed, the ``(i_sd, i_sq)`` plane)
    The steady state with constant rotor-frame currents at electrical speed ``omega``: the observability
    vector ``|Psi_O|``, the rotor-frame determinant ``Delta`` (eqs. ``delta_wrsm``...``delta_syrm``) and the
    numeric measures. The currents where ``Psi_O`` vanishes are marked.
``sm_injection_map`` (synchronous machines at standstill and low speed)
    A high-frequency current ``I_HF sin(2 pi f_HF t)`` added on the d axis, the q axis or the field winding
    (WRSM, HESM) of an ideal current control around ``(i_sd, i_sq, i_f)``; the voltages are those the model
    needs (its inverse dynamics). Measures over one window length for every frequency (whole injection
    periods, about ``periods`` periods of the lowest frequency): the smallest
    eigenvalue of the empirical observability Gramian (per second of window, scaled units), the least
    observable direction, and the RMS of ``omega - omega_O`` (the observability-vector condition of
    section 3.4). The map tells how much injection amplitude and frequency recover observability.

A map is written by :meth:`ObservabilityMap.write` as ``DIR/map.parquet`` (one column per axis under its
symbol name, one per measure), ``DIR/map.json`` (axes, units, settings) and PNG figures. The command line
``driveobs map MACHINE --envelope NAME=LO:HI[:N] ... --out DIR`` is :func:`add_arguments` and :func:`run`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import sympy as sp
from numpy.typing import NDArray

from ..atomic import atomic_path
from ..errors import MapError
from ..flux import InductionRoles
from ..model import Model
from ..modelfile import load_model
from ..outdir import check_output_folder
from ..params import (
    LIBRARY_SOURCE,
    MODEL_FILE_SOURCE,
    add_parameter_arguments,
    apply_parameters,
    parameter_record,
    read_parameter_options,
)
from ..points import parse_at
from ..report.figures import new_figure, save_png
from ..report.metrics import finite_rms

if TYPE_CHECKING:
    from matplotlib.figure import Figure

# The command line builds its parser from this module: matplotlib, numba and the observability engine are
# imported where they are used, so that ``driveobs --help`` and the other commands stay quick.

FloatArray = NDArray[np.float64]
MapKind = Literal["im_operating", "sm_dq", "sm_injection"]

__all__ = [
    "Axis",
    "MapError",
    "ObservabilityMap",
    "add_arguments",
    "im_operating_map",
    "im_operating_points",
    "im_steady_state",
    "run",
    "sm_dq_map",
    "sm_injection_map",
    "sm_steady_state",
]


@dataclass(frozen=True)
class Axis:
    """One axis of a map grid.

    Attributes
    ----------
    name
        Symbol name (the column of ``map.parquet``), e.g. ``"omega_e"``.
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

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name,
            "lo": self.lo,
            "hi": self.hi,
            "n": self.n,
            "unit": self.unit,
            "log": self.log,
        }
        if self.points:
            out["points"] = list(self.points)
        return out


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

    def summary(self) -> dict[str, Any]:
        """What ``map.json`` holds: kind, model, axes, columns with units, measures, settings."""
        out: dict[str, Any] = {
            "kind": self.kind,
            "model": self.model,
            "points": len(self),
            "axes": [a.describe() for a in self.axes],
            "measures": list(self.measures),
            "units": dict(self.units),
            "info": self.info,
        }
        ranges: dict[str, Any] = {}
        for name in self.measures:
            v = np.asarray(self.columns[name])
            if v.dtype.kind == "f" and np.isfinite(v).any():
                ranges[name] = [float(np.nanmin(v[np.isfinite(v)])), float(np.nanmax(v[np.isfinite(v)]))]
        out["ranges"] = ranges
        return out

    def write(self, out: str | os.PathLike[str], *, figures: bool = True) -> list[Path]:
        """Write ``map.parquet``, ``map.json`` and (unless ``figures`` is false) the PNG figures into ``out``."""
        target = Path(out)
        target.mkdir(parents=True, exist_ok=True)
        written: list[Path] = []
        df = self.to_frame()
        written.append(_atomic(target / "map.parquet", lambda p: df.to_parquet(p, index=False)))
        pngs: list[Path] = []
        if figures:
            pngs = _figures(self, target)
        summary = self.summary()
        summary["files"] = ["map.parquet", "map.json", *(p.name for p in pngs)]
        text = json.dumps(summary, indent=2, allow_nan=False, default=_json_default)
        written.append(_atomic(target / "map.json", lambda p: Path(p).write_text(text + "\n", encoding="utf-8")))
        return written + pngs


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def _atomic(path: Path, write: Callable[[str], Any]) -> Path:
    """Call ``write(tmp)`` on a temporary name, then put it in place (:func:`driveobs.atomic.atomic_path`)."""
    with atomic_path(path) as tmp:
        write(str(tmp))
    return path


def _require(model: Model, kind: str) -> None:
    names = set(model.state_names)
    if kind == "induction" and not {"i_sa", "i_sb", "psi_ra", "psi_rb", "omega_e"} <= names:
        raise MapError(f"model {model.name!r} is not an induction machine (states i_sa, i_sb, psi_ra, psi_rb, omega_e)")
    if kind == "synchronous" and not {"i_sa", "i_sb", "omega", "theta"} <= names:
        raise MapError(f"model {model.name!r} is not a synchronous machine (states i_sa, i_sb, omega, theta)")


# ---------------------------------------------------------------------------------------------- IM
@dataclass(frozen=True, eq=False)
class _ImSteady:
    unknowns: tuple[str, ...]
    fn: Callable[..., Any]
    params: tuple[str, ...]


@cache
def _im_steady(model: Model) -> _ImSteady:
    """The rotating steady state of an induction machine model, solved by sympy (see the module docstring)."""
    from ..observability.conditions import induction_conditions

    cond = induction_conditions(model)
    f = dict(zip(model.state_names, model.f))
    ia, ib, pa, pb, we = model.syms("i_sa i_sb psi_ra psi_rb omega_e")
    ws, prd, Tm = sp.Symbol("omega_s", real=True), sp.Symbol("psi_rd", positive=True), sp.Symbol("T_m", real=True)
    sub = {pa: prd, pb: sp.Integer(0)}
    eqs = [
        f["psi_ra"].xreplace(sub),  # d psi_ra/dt = -omega_s psi_rb = 0
        f["psi_rb"].xreplace(sub) - ws * prd,  # d psi_rb/dt = omega_s psi_ra
        cond.T_m.xreplace(sub) - Tm,
        f["i_sa"].xreplace(sub) + ws * ib,  # dI/dt = omega_s J_2 I
        f["i_sb"].xreplace(sub) - ws * ia,
        f["omega_e"].xreplace(sub),
    ]
    unknowns = [ia, ib, ws, *model.u]
    for s in model.x:
        if s not in (ia, ib, pa, pb, we) and f[str(s)] == 0:
            unknowns.append(s)  # e.g. the resistant torque T_r, constant in the model
    others = [e for name, e in f.items() if name not in ("i_sa", "i_sb", "psi_ra", "psi_rb", "omega_e") and e != 0]
    if others or len(unknowns) != len(eqs):
        raise MapError(f"model {model.name!r}: cannot set up its rotating steady state ({len(unknowns)} unknowns)")
    sol = sp.solve(eqs, unknowns, dict=True)
    if len(sol) != 1:
        raise MapError(f"model {model.name!r}: the steady state has {len(sol)} solutions, expected one")
    exprs = [model.expand(sol[0][u]) for u in unknowns]
    params = [p.symbol for p in model.parameters]
    fn = sp.lambdify([we, Tm, prd, *params], exprs, modules="numpy", cse=True)
    return _ImSteady(tuple(str(u) for u in unknowns), fn, tuple(p.name for p in model.parameters))


@cache
def _im_line(model: Model) -> Any:
    """The IM's unobservability line (derived once per model)."""
    from ..observability.conditions import induction_conditions, unobservability_line

    return unobservability_line(induction_conditions(model))


def im_steady_state(model: Model, omega_e: Any, T_m: Any, psi_rd: float | Any) -> dict[str, FloatArray]:
    """The rotating steady state of an induction machine at electrical speed ``omega_e`` (rad/s), torque
    ``T_m`` (N m) and rotor flux ``psi_rd`` (Wb).

    Returns every state and input of the model (the flux along alpha at ``t = 0``) and ``omega_s``, the
    stator angular frequency (rad/s), as arrays of the broadcast shape.
    """
    _require(model, "induction")
    st = _im_steady(model)
    w, T, p = np.broadcast_arrays(
        np.asarray(omega_e, dtype=float), np.asarray(T_m, dtype=float), np.asarray(psi_rd, dtype=float)
    )
    if np.any(p <= 0):
        raise MapError("psi_rd must be positive (Wb)")
    vals = model.parameter_values
    with np.errstate(all="ignore"):
        res = st.fn(w, T, p, *[vals[n] for n in st.params])
    out = {name: np.broadcast_to(np.asarray(v, dtype=float), w.shape).copy() for name, v in zip(st.unknowns, res)}
    out["psi_ra"] = p.astype(float).copy()
    out["psi_rb"] = np.zeros(w.shape)
    out["omega_e"] = w.astype(float).copy()
    return out


def _default_psi(model: Model) -> float:
    return float(next(v.nominal for v in model.states if v.name == "psi_ra"))


def im_operating_points(
    omega_e: Any,
    T_m: Any,
    *,
    model: Model | None = None,
    psi_rd: float | None = None,
    numeric: bool = True,
    threads: int | None = None,
) -> tuple[dict[str, FloatArray], dict[str, str]]:
    """The IM measures at steady operating points ``(omega_e, T_m)`` (arrays of any common shape, flattened).

    Returns
    -------
    columns, units
        ``omega_e``, ``T_m``, the measures ``indicator`` (eq. ``cond_obsv_im``), ``omega_s``, ``darctan``,
        ``delta_y2``, and with ``numeric`` ``sigma_min``, ``sigma_max``, ``condition``, ``rank`` of the scaled
        full observability matrix; then the steady state (``psi_rd``, states, inputs) and
        ``omega_e_line``, the speed of the unobservability line at that torque.
    """
    from ..machines import get_machine
    from ..monitor import induction_indicators
    from ..observability.measures import measures_at

    m = model if model is not None else get_machine("im")
    _require(m, "induction")
    psi = _default_psi(m) if psi_rd is None else float(psi_rd)
    w = np.ravel(np.asarray(omega_e, dtype=float))
    T = np.ravel(np.asarray(T_m, dtype=float))
    w, T = np.broadcast_arrays(w, T)
    ss = im_steady_state(m, w, T, psi)
    line = _im_line(m)
    c = induction_indicators(m, ss, quantities=("darctan", "condition", "delta_y2"))
    cols: dict[str, FloatArray] = {"omega_e": w.astype(float).copy(), "T_m": T.astype(float).copy()}
    units = {"omega_e": "rad/s", "T_m": "N m"}
    cols["indicator"] = np.asarray(c["condition"], dtype=float)
    cols["omega_s"] = ss["omega_s"]
    cols["darctan"] = np.broadcast_to(np.asarray(c["darctan"], dtype=float), w.shape).copy()
    cols["delta_y2"] = np.asarray(c["delta_y2"], dtype=float)
    units.update(indicator="rad/s", omega_s="rad/s", darctan="rad/s", delta_y2="SI")
    if numeric:
        X = np.stack([ss[s] for s in m.state_names], axis=1)
        meas = measures_at(m, X, _input_derivatives_steady(m, ss, ss["omega_s"], m.n - 1), threads=threads)
        cols["sigma_min"] = meas.sigma_min.copy()
        cols["sigma_max"] = meas.sigma_max.copy()
        cols["condition"] = meas.condition_number
        cols["rank"] = meas.rank.astype(float)
        units.update(sigma_min="1", sigma_max="1", condition="1", rank="1")
    cols["psi_rd"] = np.full(w.shape, psi)
    units["psi_rd"] = "Wb"
    state_units = {v.name: v.unit for v in (*m.states, *m.inputs)}
    for name in (*m.state_names, *m.input_names):
        if name not in cols:
            cols[name] = ss[name]
            units[name] = state_units.get(name, "")
    cols["omega_e_line"] = line.omega_e(T, psi, m.parameter_values)
    units["omega_e_line"] = "rad/s"
    return cols, units


def _im_line_slope(model: Model, psi: float) -> float:
    line = _im_line(model)
    return float(line.omega_e(1.0, psi, model.parameter_values))


def default_im_envelope(model: Model, psi_rd: float | None = None, n: int = 201) -> tuple[Axis, Axis]:
    """All four quadrants: ``T_m`` within +-10 times the nominal resistant torque, ``omega_e`` within +- the
    larger of the nominal speed and twice the unobservability line's speed at the largest torque."""
    psi = _default_psi(model) if psi_rd is None else float(psi_rd)
    roles = model.flux
    if not isinstance(roles, InductionRoles):
        raise MapError(
            f"model {model.name!r}: the operating map needs the machine's roles ([flux] kind = "
            '"induction": stator, rotor_flux, speed, torque)'
        )
    nominal = {v.name: v.nominal for v in model.states}
    # the load (resistant torque) states are the states with no electrical role; their nominal sets the torque range
    loads = [nominal[n] for n in model.state_names if n not in roles.role_names]
    t_max = 10.0 * (max(loads) if loads else 1.0)
    w_max = max(nominal[roles.speed], 2.0 * abs(_im_line_slope(model, psi)) * t_max)
    return Axis("omega_e", -w_max, w_max, n, "rad/s"), Axis("T_m", -t_max, t_max, n, "N m")


def im_operating_map(
    model: Model | None = None,
    *,
    omega_e: Axis | None = None,
    T_m: Axis | None = None,
    psi_rd: float | None = None,
    numeric: bool = True,
    threads: int | None = None,
) -> ObservabilityMap:
    """The induction machine's observability over the ``(omega_e, T_m)`` plane (see the module docstring).

    Parameters
    ----------
    model
        An induction machine model (default: the library's ``im`` with the appendix parameters).
    omega_e, T_m
        The axes (default: :func:`default_im_envelope`).
    psi_rd
        Rotor flux of the steady states, Wb (default: the model's nominal flux).
    numeric
        Also the numeric full-order measures (``sigma_min``...).
    """
    from ..machines import get_machine

    m = model if model is not None else get_machine("im")
    _require(m, "induction")
    psi = _default_psi(m) if psi_rd is None else float(psi_rd)
    if not (math.isfinite(psi) and psi > 0):
        raise MapError(f"--psi-rd: the rotor flux must be a positive number of Wb, got {psi_rd!r}")
    dw, dT = default_im_envelope(m, psi)
    aw, aT = omega_e or dw, T_m or dT
    t0 = time.perf_counter()
    W, T = np.meshgrid(aw.values(), aT.values(), indexing="ij")
    cols, units = im_operating_points(W, T, model=m, psi_rd=psi, numeric=numeric, threads=threads)
    measures = tuple(
        k
        for k in ("indicator", "omega_s", "darctan", "delta_y2", "sigma_min", "sigma_max", "condition", "rank")
        if k in cols
    )
    slope = _im_line_slope(m, psi)
    info = {
        "psi_rd": psi,
        "unobservability_line": {
            "equation": f"omega_e = {sp.sstr(_im_line(m).slope)}*T_m",  # the model's own torque
            "slope": slope,
            "unit": "rad/s per N m",
        },
        "steady_state": "rotor flux psi_rd along alpha at t = 0, turning at omega_s; domega_e/dt = 0",
        "indicator": "d/dt arctan(tau_r omega_e) + omega_s (eq. cond_obsv_im); omega_s in steady state",
        "numeric": (
            {
                "orders": f"0..{m.n - 1}",
                "scaling": {"columns": {v.name: v.nominal for v in m.states}, "rows": "unit 2-norm"},
                "input_derivatives": "exact, of the rotating voltage phasor",
            }
            if numeric
            else None
        ),
        "seconds": time.perf_counter() - t0,
    }
    return ObservabilityMap("im_operating", m.name, (aw, aT), cols, units, measures, info)


# ---------------------------------------------------------------------------------------------- SM
@dataclass(frozen=True, eq=False)
class _SmSteady:
    unknowns: tuple[str, ...]
    fn: Callable[..., Any]


def _sm_checks(model: Model) -> None:
    _require(model, "synchronous")


@cache
def _sm_steady(model: Model) -> _SmSteady:
    """Inputs (and a constant load torque) of the steady state with constant rotor-frame currents at
    ``theta = 0``: ``dI_ab/dt = omega J_2 I_ab``, ``di_f/dt = 0``, ``domega/dt = 0``."""
    f = dict(zip(model.state_names, model.f))
    ia, ib, w, th = model.syms("i_sa i_sb omega theta")
    i_d, i_q = sp.Symbol("i_sd", real=True), sp.Symbol("i_sq", real=True)
    sub = {ia: i_d, ib: i_q, th: sp.Integer(0)}
    eqs = [f["i_sa"].xreplace(sub) + w * i_q, f["i_sb"].xreplace(sub) - w * i_d]
    unknowns = list(model.u)
    if "i_f" in f:
        eqs.append(f["i_f"].xreplace(sub))
    if f["omega"] != 0:
        eqs.append(f["omega"].xreplace(sub))
        extra = [s for s in model.x if str(s) not in ("i_sa", "i_sb", "i_f", "omega", "theta") and f[str(s)] == 0]
        unknowns += extra
    sol = sp.solve(eqs, unknowns, dict=True)
    if len(sol) != 1:
        raise MapError(f"model {model.name!r}: the dq steady state has {len(sol)} solutions, expected one")
    args = [i_d, i_q, *([model.sym("i_f")] if "i_f" in f else []), w, *[p.symbol for p in model.parameters]]
    fn = sp.lambdify(args, [sol[0][u] for u in unknowns], modules="numpy", cse=True)
    return _SmSteady(tuple(str(u) for u in unknowns), fn)


def sm_steady_state(model: Model, i_sd: Any, i_sq: Any, omega: Any, i_f: Any = None) -> dict[str, FloatArray]:
    """The steady state of a synchronous machine with constant rotor-frame currents ``i_sd, i_sq`` (A) (and
    field current ``i_f``) at electrical speed ``omega`` (rad/s), at ``theta = 0``: every state and input
    of the model, as arrays of the broadcast shape."""
    _sm_checks(model)
    wound = "i_f" in model.state_names
    if wound and i_f is None:
        raise MapError(f"model {model.name!r} has a field winding: give the field current i_f")
    parts = [np.asarray(i_sd, dtype=float), np.asarray(i_sq, dtype=float), np.asarray(omega, dtype=float)]
    if wound:
        parts.append(np.asarray(i_f, dtype=float))
    arrs = np.broadcast_arrays(*parts)
    d, q, w = arrs[0], arrs[1], arrs[2]
    st = _sm_steady(model)
    vals = model.parameter_values
    args = [d, q, *([arrs[3]] if wound else []), w, *[vals[p.name] for p in model.parameters]]
    with np.errstate(all="ignore"):
        res = st.fn(*args)
    out = {n: np.broadcast_to(np.asarray(v, dtype=float), d.shape).copy() for n, v in zip(st.unknowns, res)}
    out.update(
        i_sa=d.astype(float).copy(), i_sb=q.astype(float).copy(), omega=w.astype(float).copy(), theta=np.zeros(d.shape)
    )
    if wound:
        out["i_f"] = arrs[3].astype(float).copy()
    for s in model.state_names:
        out.setdefault(s, np.zeros(d.shape))
    return out


def _psi_o_zero(model: Model, i_f: float | None) -> float | None:
    """The d-axis current where ``Psi_Od`` vanishes (``i_sq = 0`` makes ``Psi_O = 0`` there), if any."""
    from ..observability.conditions import observability_vector

    vec = observability_vector(model)
    d = vec.symbols
    expr = vec.psi_Od
    if vec.wound:
        expr = expr.xreplace({d["i_f"]: sp.Float(i_f or 0.0)})
    expr = expr.xreplace(model.numeric_substitution())
    if not expr.has(d["i_sd"]):
        return None
    sol = sp.solve(expr, d["i_sd"])
    return float(sol[0]) if len(sol) == 1 else None


def _nominal(model: Model, name: str, default: float) -> float:
    return float(next((v.nominal for v in (*model.states, *model.inputs) if v.name == name), default))


def default_dq_envelope(model: Model, i_f: float | None = None, n: int = 121) -> tuple[Axis, Axis]:
    """``i_sd, i_sq`` within +- the larger of three nominal currents and 1.5 times the d current where the
    observability vector vanishes (so that the weak point is on the map)."""
    i_nom = _nominal(model, "i_sa", 10.0)
    zero = _psi_o_zero(model, i_f)
    lim = max(3.0 * i_nom, 1.5 * abs(zero) if zero is not None else 0.0)
    return Axis("i_sd", -lim, lim, n, "A"), Axis("i_sq", -lim, lim, n, "A")


def _input_derivatives_steady(model: Model, ss: Mapping[str, FloatArray], omega: FloatArray, K: int) -> FloatArray:
    from ..observability.measures import rotating_derivatives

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


def sm_dq_map(
    model: Model,
    *,
    i_sd: Axis | None = None,
    i_sq: Axis | None = None,
    omega: float | None = None,
    i_f: float | None = None,
    numeric: bool = True,
    threads: int | None = None,
) -> ObservabilityMap:
    """A synchronous machine's observability at speed over the ``(i_sd, i_sq)`` plane.

    Parameters
    ----------
    model
        A synchronous machine model of the library form (states ``i_sa, i_sb[, i_f], omega, theta``).
    i_sd, i_sq
        The axes (default: :func:`default_dq_envelope`).
    omega
        Electrical speed, rad/s (default: the model's nominal speed).
    i_f
        Field current of a wound rotor, A (default: its nominal value).
    """
    from ..monitor import synchronous_indicators
    from ..observability.measures import measures_at

    _sm_checks(model)
    wound = "i_f" in model.state_names
    i_f0 = (_nominal(model, "i_f", 1.0) if i_f is None else float(i_f)) if wound else None
    w = _nominal(model, "omega", 100.0) if omega is None else float(omega)
    if not math.isfinite(w):
        raise MapError(f"--speed: the speed must be finite, got {omega!r}")
    dd, dq = default_dq_envelope(model, i_f0)
    ad, aq = i_sd or dd, i_sq or dq
    t0 = time.perf_counter()
    D, Q = np.meshgrid(ad.values(), aq.values(), indexing="ij")
    d, q = D.ravel(), Q.ravel()
    ww = np.full(d.shape, w)
    ss = sm_steady_state(model, d, q, ww, i_f0)
    cols: dict[str, FloatArray] = {"i_sd": d.copy(), "i_sq": q.copy()}
    units = {"i_sd": "A", "i_sq": "A"}
    sig: dict[str, Any] = {"i_sd": d, "i_sq": q, "di_sd": 0.0 * d, "di_sq": 0.0 * d, "omega": ww}
    if wound:
        sig.update(i_f=ss["i_f"], di_f=0.0 * d)
    res = synchronous_indicators(model, sig)
    cols["psi_O"] = np.hypot(res["psi_Od"], res["psi_Oq"])
    cols["indicator"] = res["omega_minus_omega_O"]
    units.update(psi_O="Wb", indicator="rad/s")
    if "delta" in res:
        cols["delta"] = res["delta"]
        units["delta"] = "SI"
    if numeric:
        X = np.stack([ss[s] for s in model.state_names], axis=1)
        K = model.n - 1
        meas = measures_at(model, X, _input_derivatives_steady(model, ss, ww, K), threads=threads)
        cols["sigma_min"] = meas.sigma_min.copy()
        cols["sigma_max"] = meas.sigma_max.copy()
        cols["condition"] = meas.condition_number
        cols["rank"] = meas.rank.astype(float)
        units.update(sigma_min="1", sigma_max="1", condition="1", rank="1")
    state_units = {v.name: v.unit for v in (*model.states, *model.inputs)}
    for name in (*model.input_names, *[s for s in model.state_names if s not in ("i_sa", "i_sb", "theta")]):
        cols.setdefault(name, ss[name])
        units.setdefault(name, state_units.get(name, ""))
    measures = tuple(
        k for k in ("indicator", "psi_O", "delta", "sigma_min", "sigma_max", "condition", "rank") if k in cols
    )
    zero = _psi_o_zero(model, i_f0)
    info = {
        "omega": w,
        "i_f": i_f0,
        "steady_state": "constant rotor-frame currents at theta = 0, voltages from the model",
        "psi_O_zero": None if zero is None else {"i_sd": zero, "i_sq": 0.0},
        "indicator": "omega - omega_O (section 3.4); omega_O = 0 in steady state",
        "seconds": time.perf_counter() - t0,
    }
    return ObservabilityMap("sm_dq", model.name, (ad, aq), cols, units, measures, info)


# ---------------------------------------------------------------------------------------------- injection
@cache
def _affine_inputs(model: Model) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """``a(x)`` and ``B(x)`` of the current rows ``dI/dt = a(x) + B(x) u`` (vectorised)."""
    rows = [j for j, s in enumerate(model.state_names) if s in ("i_sa", "i_sb", "i_f")]
    fI = sp.Matrix([model.expand(model.f[j]) for j in rows])
    B = fI.jacobian(model.u)
    if any(e.free_symbols & set(model.u) for e in B):
        raise MapError(f"model {model.name!r}: the current dynamics are not affine in the voltages")
    a = fI.xreplace({s: 0 for s in model.u})
    args = [*model.x, *[p.symbol for p in model.parameters]]
    return (
        sp.lambdify(args, list(a), modules="numpy", cse=True),
        sp.lambdify(args, [list(B.row(i)) for i in range(B.rows)], modules="numpy", cse=True),
    )


def _injection_axes(model: Model, axes: Sequence[str] | None) -> tuple[str, ...]:
    wound = "i_f" in model.state_names
    allowed = ("d", "q", "f") if wound else ("d", "q")
    chosen = tuple(axes) if axes else allowed
    for a in chosen:
        if a not in allowed:
            raise MapError(
                f"--axis: {a!r} is not an injection axis of {model.name!r} (choose from {', '.join(allowed)})"
            )
    return chosen


def _default_amplitude(model: Model) -> float:
    """A quarter of the nominal field current for a wound rotor, else a tenth of the nominal stator current."""
    if "i_f" in model.state_names:
        return 0.25 * _nominal(model, "i_f", 1.0)
    return 0.1 * _nominal(model, "i_sa", 10.0)


def _injected(
    model: Model,
    inverse: tuple[Callable[..., Any], Callable[..., Any], Sequence[float]],
    axis: str,
    w: float,
    A: float,
    wh: float,
    tk: FloatArray,
    point: tuple[float, float, float],
) -> tuple[FloatArray, FloatArray, float]:
    """One injection case: ``A sin(wh t)`` added to the current of ``axis`` at the operating point ``point``
    (``i_sd, i_sq, i_f``) and the electrical speed ``w``, ideal current control.

    Returns the state at ``t = 0``, the voltages (the model's inverse dynamics ``u = B^-1 (dx/dt - a)`` at the
    sample midpoints ``tk``) and the RMS of ``omega - omega_O`` over the window (the monitor's indicator).
    """
    from ..frames import inverse_park, inverse_park_derivative
    from ..monitor import synchronous_indicators

    a_fn, B_fn, pvals = inverse
    d0, q0, f0 = point
    wound = "i_f" in model.state_names
    col = {s: j for j, s in enumerate(model.state_names)}
    e = {"d": (1.0, 0.0, 0.0), "q": (0.0, 1.0, 0.0), "f": (0.0, 0.0, 1.0)}[axis]
    s_, c_ = np.sin(wh * tk), np.cos(wh * tk)
    i_d = d0 + e[0] * A * s_
    i_q = q0 + e[1] * A * s_
    i_ff = f0 + e[2] * A * s_
    di_d, di_q, di_f = e[0] * A * wh * c_, e[1] * A * wh * c_, e[2] * A * wh * c_
    th = w * tk
    ia, ib = inverse_park(i_d, i_q, th)
    dia, dib = inverse_park_derivative(di_d, di_q, i_d, i_q, th, w)
    X = np.zeros((tk.size, model.n))
    X[:, col["i_sa"]], X[:, col["i_sb"]] = ia, ib
    X[:, col["omega"]], X[:, col["theta"]] = w, th
    target = [dia, dib]
    if wound:
        X[:, col["i_f"]] = i_ff
        target.append(di_f)
    av = np.array([np.broadcast_to(v, tk.shape) for v in a_fn(*X.T, *pvals)])
    Bm = np.array([[np.broadcast_to(v, tk.shape) for v in row] for row in B_fn(*X.T, *pvals)])
    rhs = (np.array(target) - av).T[:, :, None]
    u = np.linalg.solve(np.moveaxis(Bm, -1, 0), rhs)[:, :, 0]
    x0 = X[0].copy()
    x0[col["i_sa"]], x0[col["i_sb"]] = d0, q0  # the state at t = 0 (tk[0] is half a sample)
    if wound:
        x0[col["i_f"]] = f0
    x0[col["theta"]] = 0.0
    sig = {"i_sd": i_d, "i_sq": i_q, "di_sd": di_d, "di_sq": di_q, "omega": np.full(tk.shape, w)}
    if wound:
        sig.update(i_f=i_ff, di_f=di_f)
    q = synchronous_indicators(model, sig, determinant=False)["omega_minus_omega_O"]
    q_rms = finite_rms(q)
    return x0, u, math.nan if q_rms is None else q_rms


def _injection_result(
    model: Model,
    chosen: Sequence[str],
    speeds_: tuple[float, ...],
    amp: Axis,
    freq: Axis,
    fields: Mapping[str, np.ndarray],
    point: tuple[float, ...],
    T_target: float,
    samples_per_period: int,
    epsilon: float,
    seconds: float,
) -> ObservabilityMap:
    """The injection map from its fields on the grid (axis, speed, amplitude, frequency)."""
    n_ax, n_w = len(chosen), len(speeds_)
    n_pts = int(np.prod(fields["lambda_min"].shape))
    AX, WW, AA, FF = np.meshgrid(np.arange(n_ax), np.array(speeds_), amp.values(), freq.values(), indexing="ij")
    cols: dict[str, np.ndarray] = {
        "axis": np.array([chosen[i] for i in AX.ravel()], dtype=object),
        "omega": WW.ravel().astype(float),
        "I_HF": AA.ravel().astype(float),
        "f_HF": FF.ravel().astype(float),
        **{name: values.ravel() for name, values in fields.items()},
    }
    units = {
        "axis": "",
        "omega": "rad/s",
        "I_HF": "A",
        "f_HF": "Hz",
        "lambda_min": "1",
        "lambda_max": "1",
        "indicator": "rad/s",
        "direction": "",
        "direction_share": "1",
    }
    info = {
        "operating_point": dict(zip(("i_sd", "i_sq", "i_f"), point)),
        "axes": list(chosen),
        "speeds": list(speeds_),
        "injection": "I_HF sin(2 pi f_HF t) added to the current of the axis; ideal current control, voltages "
        "from the model's inverse dynamics",
        "lambda_min": "smallest eigenvalue of the empirical observability Gramian (scaled states and outputs) "
        "divided by the window length",
        "window": f"{T_target * 1e3:.4g} ms (whole injection periods), {samples_per_period} samples per period",
        "window_s": T_target,
        "epsilon": epsilon,
        "indicator": "RMS of omega - omega_O over the window (section 3.4)",
        "seconds": seconds,
        "points": n_pts,
    }
    axes_ = (
        Axis("axis", 0.0, float(n_ax - 1), n_ax, "", points=tuple(float(i) for i in range(n_ax))),
        Axis("omega", min(speeds_), max(speeds_), n_w, "rad/s", points=speeds_),
        amp,
        freq,
    )
    return ObservabilityMap(
        "sm_injection",
        model.name,
        axes_,
        cols,
        units,
        ("lambda_min", "lambda_max", "indicator", "direction_share"),
        info,
    )


def _injection_settings(
    model: Model,
    amplitude: Axis | None,
    frequency: Axis | None,
    axes: Sequence[str] | None,
    speeds: Sequence[float],
    point: tuple[float | None, float | None, float | None],
    periods: int,
    window: float | None,
    samples_per_period: int,
) -> tuple[tuple[str, ...], Axis, Axis, float, tuple[float, float, float], tuple[float, ...]]:
    """The checked settings of :func:`sm_injection_map` with their defaults: axes, amplitude and frequency
    axes, window (s), operating point (``i_sd, i_sq, i_f``, A) and speeds (rad/s)."""
    i_sd, i_sq, i_f = point
    _sm_checks(model)
    f_dyn = dict(zip(model.state_names, model.f))
    if f_dyn["omega"] != 0:
        raise MapError(
            f"model {model.name!r} has speed dynamics; the injection map uses the constant-speed model "
            f"(e.g. {model.name.removesuffix('_mech')!r}); --kind dq maps this one at speed"
        )
    wound = "i_f" in model.state_names
    chosen = _injection_axes(model, axes)
    i_nom = _nominal(model, "i_sa", 10.0)
    amp = amplitude or Axis("I_HF", 0.0, _default_amplitude(model), 11, "A")
    freq = frequency or Axis("f_HF", 50.0, 2000.0, 12, "Hz", log=True)
    if amp.lo < 0:
        raise MapError("--envelope I_HF: the amplitude must be non-negative")
    if freq.lo <= 0:
        raise MapError("--envelope f_HF: the frequency must be positive")
    if not (
        isinstance(periods, int) and periods >= 1 and isinstance(samples_per_period, int) and samples_per_period >= 8
    ):
        raise MapError("periods must be >= 1 and samples_per_period >= 8")
    T_target = periods / float(np.min(freq.values())) if window is None else float(window)
    if not (math.isfinite(T_target) and T_target > 0):
        raise MapError(f"window: expected a positive number of seconds, got {window!r}")
    d0 = 0.2 * i_nom if i_sd is None else float(i_sd)
    q0 = i_nom if i_sq is None else float(i_sq)
    f0 = (_nominal(model, "i_f", 1.0) if i_f is None else float(i_f)) if wound else 0.0
    speeds_ = tuple(float(s) for s in speeds)
    if not speeds_ or not all(math.isfinite(s) for s in speeds_):
        raise MapError(f"--speed: expected finite speeds in rad/s, got {speeds!r}")
    return chosen, amp, freq, T_target, (d0, q0, f0), speeds_


def sm_injection_map(
    model: Model,
    *,
    amplitude: Axis | None = None,
    frequency: Axis | None = None,
    axes: Sequence[str] | None = None,
    speeds: Sequence[float] = (0.0,),
    i_sd: float | None = None,
    i_sq: float | None = None,
    i_f: float | None = None,
    periods: int = 4,
    window: float | None = None,
    samples_per_period: int = 32,
    epsilon: float = 1e-3,
) -> ObservabilityMap:
    """A synchronous machine's observability at standstill and low speed under high-frequency injection.

    Parameters
    ----------
    model
        A synchronous machine with constant speed (``domega/dt = 0``, the paper's analysis model).
    amplitude
        Axis ``I_HF`` of the injected current amplitude, A (default 0 to a quarter of the nominal field current
        for a wound rotor, else to a tenth of the nominal stator current; 11 points).
    frequency
        Axis ``f_HF`` of the injection frequency, Hz (default 50 Hz to 2 kHz, logarithmic, 12 points).
    axes
        Injection axes among ``"d"``, ``"q"`` and (wound rotors) ``"f"`` (default: all).
    speeds
        Electrical speeds, rad/s (default: standstill).
    i_sd, i_sq, i_f
        The operating point the injection is added to, A (default: ``i_sd`` a fifth and ``i_sq`` all of the
        nominal stator current, the nominal field current).
    periods, window
        The Gramian window, s (default: ``periods`` periods of the lowest frequency); for each frequency it
        is rounded to whole injection periods, so that the maps compare injections over the same time.
    samples_per_period
        Samples per injection period (the sample time of the Gramian's simulation).
    epsilon
        Perturbation of the empirical Gramian, scaled units.
    """
    from ..observability.gramian import gramian_batch
    from ..observability.measures import name_direction

    chosen, amp, freq, T_target, (d0, q0, f0), speeds_ = _injection_settings(
        model, amplitude, frequency, axes, speeds, (i_sd, i_sq, i_f), periods, window, samples_per_period
    )
    wound = "i_f" in model.state_names
    t0 = time.perf_counter()
    a_fn, B_fn = _affine_inputs(model)
    vals = model.parameter_values
    pvals = [vals[p.name] for p in model.parameters]
    A_v, F_v = amp.values(), freq.values()
    n_ax, n_w, n_a, n_f = len(chosen), len(speeds_), len(A_v), len(F_v)
    shape = (n_ax, n_w, n_a, n_f)
    lam = np.zeros(shape)
    lam_max = np.zeros(shape)
    rms = np.zeros(shape)
    direction = np.empty(shape, dtype=object)
    share = np.zeros(shape)
    S = samples_per_period
    for fi, fh in enumerate(F_v):
        Ts = 1.0 / (fh * S)
        L = max(1, round(T_target * fh)) * S
        tk = (np.arange(L) + 0.5) * Ts  # the inputs at the middle of each sample, held over it
        wh = 2.0 * math.pi * fh
        X0s, Us = [], []
        idx = []
        for ai, axis in enumerate(chosen):
            for wi, w in enumerate(speeds_):
                for mi, A in enumerate(A_v):
                    x0, u, q_rms = _injected(model, (a_fn, B_fn, pvals), axis, w, A, wh, tk, (d0, q0, f0))
                    X0s.append(x0)
                    Us.append(u)
                    idx.append((ai, wi, mi))
                    rms[ai, wi, mi, fi] = q_rms
        U = np.concatenate(Us, axis=0)
        starts = np.arange(len(Us), dtype=np.int64) * L
        _, ev, vecs = gramian_batch(model, np.array(X0s), U, starts, L, Ts, epsilon=epsilon)
        T_w = L * Ts
        for k, (ai, wi, mi) in enumerate(idx):
            lam[ai, wi, mi, fi] = max(float(ev[k, 0]), 0.0) / T_w
            lam_max[ai, wi, mi, fi] = float(ev[k, -1]) / T_w
            v = vecs[k][:, 0]
            direction[ai, wi, mi, fi] = name_direction(v, model.state_names)
            share[ai, wi, mi, fi] = float(np.max(v * v))
    fields = {
        "lambda_min": lam,
        "lambda_max": lam_max,
        "indicator": rms,
        "direction": direction,
        "direction_share": share,
    }
    return _injection_result(
        model,
        chosen,
        speeds_,
        amp,
        freq,
        fields,
        (d0, q0, f0) if wound else (d0, q0),
        T_target,
        samples_per_period,
        epsilon,
        time.perf_counter() - t0,
    )


# ---------------------------------------------------------------------------------------------- figures
_LABEL = {
    "omega_e": r"$\omega_e$",
    "T_m": r"$T_m$",
    "i_sd": r"$i_{sd}$",
    "i_sq": r"$i_{sq}$",
    "I_HF": r"$I_{HF}$",
    "f_HF": r"$f_{HF}$",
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


def _figures(mp: ObservabilityMap, out: Path) -> list[Path]:
    if mp.kind == "im_operating":
        return [_im_figure(mp, out / "map.png")]
    if mp.kind == "sm_dq":
        return [_dq_figure(mp, out / "map.png")]
    return _injection_figures(mp, out)


def _im_figure(mp: ObservabilityMap, path: Path) -> Path:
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


def _dq_figure(mp: ObservabilityMap, path: Path) -> Path:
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


def _injection_figures(mp: ObservabilityMap, out: Path) -> list[Path]:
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


# ---------------------------------------------------------------------------------------------- CLI
_KINDS = ("operating", "injection", "dq")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``driveobs map``."""
    parser.add_argument("machine", nargs="?", help="library machine (im, wrsm, hesm, ipmsm, spmsm, syrm, ...)")
    parser.add_argument("--model-file", help="a TOML model file instead of a library machine")
    parser.add_argument(
        "--kind",
        choices=_KINDS,
        help="operating: the IM (omega_e, T_m) plane (default for induction machines); "
        "injection: HF injection at standstill/low speed (default for synchronous machines); "
        "dq: a synchronous machine at speed over (i_sd, i_sq)",
    )
    parser.add_argument(
        "--envelope",
        nargs="+",
        default=[],
        metavar="NAME=LO:HI[:N]",
        help="axis ranges: omega_e, T_m (operating); I_HF (A), f_HF (Hz) (injection); "
        "i_sd, i_sq (dq). N is the number of points",
    )
    parser.add_argument("--points", type=int, help="grid points per axis when an axis gives no N")
    parser.add_argument("--psi-rd", type=float, help="rotor flux of the IM steady states, Wb (default: nominal)")
    parser.add_argument("--speed", type=float, nargs="+", help="electrical speed(s), rad/s (injection: default 0)")
    parser.add_argument("--axis", nargs="+", help="injection axes: d, q, f (field winding)")
    parser.add_argument(
        "--at", nargs="+", default=[], metavar="NAME=VALUE", help="operating point currents i_sd, i_sq, i_f (A)"
    )
    parser.add_argument("--no-numeric", action="store_true", help="skip the numeric full-order measures")
    parser.add_argument("--no-figures", action="store_true", help="write no PNG")
    parser.add_argument("--threads", type=int, help="worker threads of the numeric measures")
    parser.add_argument("--out", required=True, help="output directory")
    add_parameter_arguments(parser)


def _parse_envelope(
    items: Sequence[str], allowed: Mapping[str, str], points: int | None, defaults: Mapping[str, Axis]
) -> dict[str, Axis]:
    out: dict[str, Axis] = {}
    for item in items:
        name, sep, spec = item.partition("=")
        name = name.strip()
        parts = spec.split(":")
        if not sep or not name or len(parts) not in (2, 3):
            raise MapError(f"--envelope {item!r}: expected NAME=LO:HI or NAME=LO:HI:N")
        if name not in allowed:
            raise MapError(f"--envelope {item!r}: {name!r} is not an axis of this map (axes: {', '.join(allowed)})")
        if name in out:
            raise MapError(f"--envelope: {name!r} is given twice")
        try:
            lo, hi = float(parts[0]), float(parts[1])
        except ValueError:
            raise MapError(f"--envelope {item!r}: the bounds must be numbers") from None
        try:
            n = int(parts[2]) if len(parts) == 3 else (points or defaults[name].n)
        except ValueError:
            raise MapError(f"--envelope {item!r}: the number of points must be an integer") from None
        if n < 2 or n > 4001:
            raise MapError(f"--envelope {item!r}: the number of points must be between 2 and 4001, got {n}")
        try:
            out[name] = Axis(name, lo, hi, n, allowed[name], log=defaults[name].log and lo > 0)
        except MapError as exc:
            raise MapError(f"--envelope {item!r}: {exc}") from None
    for name, ax in defaults.items():
        if name not in out:
            n = points if points else ax.n
            out[name] = Axis(name, ax.lo, ax.hi, n, ax.unit, ax.log)
    return out


def _parse_at(items: Sequence[str]) -> dict[str, float]:
    return parse_at(items, allowed=("i_sd", "i_sq", "i_f"), unit="A", error=MapError)


def run(args: argparse.Namespace) -> int:
    """``driveobs map``: compute the map and write ``map.parquet``, ``map.json`` and the figures."""
    from ..machines import get_machine

    if args.model_file and args.machine:
        raise MapError("give either a library MACHINE or --model-file, not both")
    if args.model_file:
        model = load_model(args.model_file)
    elif args.machine:
        model = get_machine(args.machine)
    else:
        raise MapError("name a machine (e.g. 'driveobs map im --out DIR') or give --model-file")
    given = read_parameter_options(args.param, args.params)
    model = apply_parameters(model, given)
    # the output folder is checked before anything is computed (map.png, map_omega_*.png: the figures)
    check_output_folder(
        args.out,
        files=("map.parquet", "map.json", "map.png"),
        inputs={"the model file": args.model_file, **given.files()},
    )
    if args.points is not None and not (2 <= args.points <= 4001):
        raise MapError(f"--points: expected 2..4001 points per axis, got {args.points}")
    if args.threads is not None and args.threads < 1:
        raise MapError(f"--threads: expected a positive number, got {args.threads}")
    if args.psi_rd is not None and not (math.isfinite(args.psi_rd) and args.psi_rd > 0):
        raise MapError(f"--psi-rd: the rotor flux must be a positive number of Wb, got {args.psi_rd}")
    names = set(model.state_names)
    is_im = {"psi_ra", "psi_rb", "omega_e"} <= names
    is_sm = {"omega", "theta"} <= names
    kind = args.kind or ("operating" if is_im else "injection" if is_sm else None)
    if kind is None:
        raise MapError(
            f"model {model.name!r} is neither an induction machine nor a synchronous machine; maps exist for those"
        )
    if kind == "operating" and not is_im:
        raise MapError(f"--kind operating: {model.name!r} is not an induction machine")
    if kind in ("injection", "dq") and not is_sm:
        raise MapError(f"--kind {kind}: {model.name!r} is not a synchronous machine")
    at = _parse_at(args.at)
    numeric = not args.no_numeric
    if kind == "operating":
        if args.speed or args.axis or at:
            raise MapError("--speed, --axis and --at apply to synchronous machines, not to the IM operating map")
        dw, dT = default_im_envelope(model, args.psi_rd)
        env = _parse_envelope(
            args.envelope, {"omega_e": "rad/s", "T_m": "N m"}, args.points, {"omega_e": dw, "T_m": dT}
        )
        mp = im_operating_map(
            model, omega_e=env["omega_e"], T_m=env["T_m"], psi_rd=args.psi_rd, numeric=numeric, threads=args.threads
        )
    elif kind == "dq":
        if args.axis:
            raise MapError("--axis applies to the injection map")
        if args.psi_rd is not None:
            raise MapError("--psi-rd applies to the induction machine")
        if args.speed is not None and len(args.speed) != 1:
            raise MapError("--speed: the dq map takes one speed")
        if "i_f" in at and "i_f" not in names:
            raise MapError(f"--at i_f: {model.name!r} has no field winding")
        i_f = at.get("i_f")
        dd, dq = default_dq_envelope(
            model, i_f if i_f is not None else (_nominal(model, "i_f", 1.0) if "i_f" in names else None)
        )
        env = _parse_envelope(args.envelope, {"i_sd": "A", "i_sq": "A"}, args.points, {"i_sd": dd, "i_sq": dq})
        mp = sm_dq_map(
            model,
            i_sd=env["i_sd"],
            i_sq=env["i_sq"],
            omega=args.speed[0] if args.speed else None,
            i_f=i_f,
            numeric=numeric,
            threads=args.threads,
        )
    else:
        if args.psi_rd is not None:
            raise MapError("--psi-rd applies to the induction machine")
        if "i_f" in at and "i_f" not in names:
            raise MapError(f"--at i_f: {model.name!r} has no field winding")
        env = _parse_envelope(
            args.envelope,
            {"I_HF": "A", "f_HF": "Hz"},
            args.points,
            {
                "I_HF": Axis("I_HF", 0.0, _default_amplitude(model), 11, "A"),
                "f_HF": Axis("f_HF", 50.0, 2000.0, 12, "Hz", log=True),
            },
        )
        mp = sm_injection_map(
            model,
            amplitude=env["I_HF"],
            frequency=env["f_HF"],
            axes=args.axis,
            speeds=tuple(args.speed) if args.speed else (0.0,),
            i_sd=at.get("i_sd"),
            i_sq=at.get("i_sq"),
            i_f=at.get("i_f"),
        )
    base = MODEL_FILE_SOURCE if args.model_file else LIBRARY_SOURCE
    mp.info["parameters"] = parameter_record(model, given, base=base, base_file=args.model_file)
    written = mp.write(args.out, figures=not args.no_figures)
    secs = mp.info.get("seconds", 0.0)
    print(f"{mp.kind} map of {mp.model}: {len(mp)} points in {secs:.2f} s -> " + ", ".join(str(p) for p in written))
    return 0
