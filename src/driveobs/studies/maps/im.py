"""The induction machine's operating map over the ``(omega_e, T_m)`` plane (section 4.4, figure
``obsv_line_im``): rotating steady states solved from the model, the paper's indicator, ``Delta_y2``, the
numeric measures and the unobservability line.

The stator currents, rotor flux and speed are found through the model's declared roles (``[flux]`` of kind
``"induction"``), the stator voltages through its equations; ``omega_e``, ``T_m``, ``psi_rd``, ``omega_s``
are the map's names, not model symbols."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
import sympy as sp

from ...errors import MapError
from ...model import Model
from .grid import (
    Axis,
    FloatArray,
    ObservabilityMap,
    check_signal_names,
    induction_roles,
    nominal_value,
    numeric_measures,
    signal_columns,
    winding_inputs,
)

__all__ = ["default_im_envelope", "im_operating_map", "im_operating_points", "im_steady_state"]


@dataclass(frozen=True, eq=False)
class _ImSteady:
    unknowns: tuple[str, ...]
    fn: Callable[..., Any]
    params: tuple[str, ...]


@cache
def _im_steady(model: Model) -> _ImSteady:
    """The rotating steady state of an induction machine model, solved by sympy (see the module docstring).

    The states are found through the model's roles (``model.flux``), never by their names: the stator currents
    ``I_s``, the rotor flux ``Psi_r`` (``psi_rd`` along alpha at ``t = 0``) and the speed; every input and every
    constant state outside the roles (e.g. the resistant torque) is an unknown.
    """
    from ...observability.conditions import induction_conditions

    roles = induction_roles(model)
    cond = induction_conditions(model)
    f = dict(zip(model.state_names, model.f))
    (sa, sb), (ra, rb) = roles.stator, roles.rotor_flux
    ia, ib, pa, pb, we = model.syms(" ".join((sa, sb, ra, rb, roles.speed)))
    # dummies: the map's quantities, never confused with a model symbol of the same name
    ws, prd, Tm = sp.Dummy("omega_s", real=True), sp.Dummy("psi_rd", positive=True), sp.Dummy("T_m", real=True)
    sub = {pa: prd, pb: sp.Integer(0)}
    eqs = [
        f[ra].xreplace(sub),  # d psi_ra/dt = -omega_s psi_rb = 0
        f[rb].xreplace(sub) - ws * prd,  # d psi_rb/dt = omega_s psi_ra
        cond.T_m.xreplace(sub) - Tm,
        f[sa].xreplace(sub) + ws * ib,  # dI/dt = omega_s J_2 I
        f[sb].xreplace(sub) - ws * ia,
        f[roles.speed].xreplace(sub),
    ]
    unknowns = [ia, ib, ws, *model.u]
    outside = [s for s in model.x if str(s) not in roles.role_names]
    moving = [str(s) for s in outside if f[str(s)] != 0]
    if moving:
        raise MapError(
            f"model {model.name!r}: the state {moving[0]!r} has no role in [flux] and is not constant; the rotating "
            "steady state takes the roles' states and constant ones (e.g. a resistant torque)"
        )
    unknowns += outside  # e.g. the resistant torque T_r, constant in the model
    if len(unknowns) != len(eqs):
        raise MapError(f"model {model.name!r}: cannot set up its rotating steady state ({len(unknowns)} unknowns)")
    sol = sp.solve(eqs, unknowns, dict=True)
    if len(sol) != 1:
        raise MapError(f"model {model.name!r}: the steady state has {len(sol)} solutions, expected one")
    exprs = [model.expand(sol[0][u]) for u in unknowns]
    params = [p.symbol for p in model.parameters]
    fn = sp.lambdify([we, Tm, prd, *params], exprs, modules="numpy", cse=True)
    names = tuple("omega_s" if u is ws else str(u) for u in unknowns)
    return _ImSteady(names, fn, tuple(p.name for p in model.parameters))


@cache
def _im_line(model: Model) -> Any:
    """The IM's unobservability line (derived once per model)."""
    from ...observability.conditions import induction_conditions, unobservability_line

    return unobservability_line(induction_conditions(model))


def im_steady_state(model: Model, omega_e: Any, T_m: Any, psi_rd: float | Any) -> dict[str, FloatArray]:
    """The rotating steady state of an induction machine at electrical speed ``omega_e`` (rad/s), torque
    ``T_m`` (N m) and rotor flux ``psi_rd`` (Wb).

    Returns every state and input of the model under the model's own names (the states found through its
    roles, the rotor flux along alpha at ``t = 0``) and ``omega_s``, the stator angular frequency (rad/s), as
    arrays of the broadcast shape.
    """
    roles = induction_roles(model)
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
    out[roles.rotor_flux[0]] = p.astype(float).copy()
    out[roles.rotor_flux[1]] = np.zeros(w.shape)
    out[roles.speed] = w.astype(float).copy()
    return out


#: the operating map's own columns (axes and measures): the map's names, not model symbols
IM_COLUMNS = (
    "omega_e",
    "T_m",
    "indicator",
    "omega_s",
    "darctan",
    "delta_y2",
    "sigma_min",
    "sigma_max",
    "condition",
    "rank",
    "psi_rd",
    "omega_e_line",
)


def _shown_signals(model: Model) -> list[str]:
    """The steady-state signals the map shows under the model's names: every state and input but the speed
    (the axis ``omega_e``); refused when one has the name of a map column."""
    speed = induction_roles(model).speed
    names = [n for n in (*model.state_names, *model.input_names) if n != speed]
    check_signal_names(model, IM_COLUMNS, names)
    return names


def _default_psi(model: Model) -> float:
    """The nominal rotor flux: the nominal value of the alpha rotor-flux state of the roles."""
    return nominal_value(model, induction_roles(model).rotor_flux[0])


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
        ``delta_y2`` (for a model of six states, where its rows are square), and with ``numeric``
        ``sigma_min``, ``sigma_max``, ``condition``, ``rank`` of the scaled full observability matrix; then the
        steady state (``psi_rd``, the states but the speed and the inputs under the model's names) and
        ``omega_e_line``, the speed of the unobservability line at that torque. The map's own columns are the
        paper's names, not model symbols.
    """
    from ...machines import get_machine
    from ...monitor import induction_indicators

    m = model if model is not None else get_machine("im")
    shown = _shown_signals(m)
    psi = _default_psi(m) if psi_rd is None else float(psi_rd)
    w = np.ravel(np.asarray(omega_e, dtype=float))
    T = np.ravel(np.asarray(T_m, dtype=float))
    w, T = np.broadcast_arrays(w, T)
    ss = im_steady_state(m, w, T, psi)
    line = _im_line(m)
    # Delta_y2 (the stator currents and their first two derivatives: six rows) needs six states
    square = m.n == 6
    wanted = ("darctan", "condition", *(("delta_y2",) if square else ()))
    c = induction_indicators(m, ss, determinant=square, quantities=wanted)
    cols: dict[str, FloatArray] = {"omega_e": w.astype(float).copy(), "T_m": T.astype(float).copy()}
    units = {"omega_e": "rad/s", "T_m": "N m"}
    cols["indicator"] = np.asarray(c["condition"], dtype=float)
    cols["omega_s"] = ss["omega_s"]
    cols["darctan"] = np.broadcast_to(np.asarray(c["darctan"], dtype=float), w.shape).copy()
    units.update(indicator="rad/s", omega_s="rad/s", darctan="rad/s")
    if square:  # Delta_y2 of the monitor: over the states in the order of the roles, whatever the model's order
        cols["delta_y2"] = np.asarray(c["delta_y2"], dtype=float)
        units["delta_y2"] = "SI"
    if numeric:
        num_cols, num_units = numeric_measures(m, ss, ss["omega_s"], threads)
        cols.update(num_cols)
        units.update(num_units)
    cols["psi_rd"] = np.full(w.shape, psi)
    units["psi_rd"] = "Wb"
    # the steady state under the model's names; the speed is the axis omega_e
    signal_columns(m, ss, cols, units, shown)
    cols["omega_e_line"] = line.omega_e(T, psi, m.parameter_values)
    units["omega_e_line"] = "rad/s"
    return cols, units


def _im_line_slope(model: Model, psi: float) -> float:
    line = _im_line(model)
    return float(line.omega_e(1.0, psi, model.parameter_values))


def default_im_envelope(model: Model, psi_rd: float | None = None, n: int = 201) -> tuple[Axis, Axis]:
    """All four quadrants: ``T_m`` within +-10 times the nominal load torque, ``omega_e`` within +- the larger
    of the nominal speed and twice the unobservability line's speed at the largest torque.

    The load torque is what has no electrical role: the states outside the roles and the inputs other than the
    stator voltages (e.g. a resistant torque). A model without one takes the torque of its roles at the nominal
    stator current in quadrature with the nominal rotor flux.
    """
    psi = _default_psi(model) if psi_rd is None else float(psi_rd)
    roles = induction_roles(model)
    voltages = winding_inputs(model).stator
    loads = [v.nominal for v in model.states if v.name not in roles.role_names]
    loads += [v.nominal for v in model.inputs if v.name not in voltages]
    if loads:
        t_max = 10.0 * max(loads)
    else:
        ia, ib, pa, pb = model.syms(" ".join((*roles.stator, *roles.rotor_flux)))
        at = {ia: 0, ib: nominal_value(model, roles.stator[1]), pa: psi, pb: 0, **model.numeric_substitution()}
        t_max = 10.0 * abs(float(sp.sympify(model.expand(roles.torque)).xreplace(at)))
        if not (math.isfinite(t_max) and t_max > 0):
            raise MapError(f"model {model.name!r}: no torque range (the [flux] torque vanishes at the nominal current)")
    w_max = max(nominal_value(model, roles.speed), 2.0 * abs(_im_line_slope(model, psi)) * t_max)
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
    threads
        Worker threads of the numeric measures (default: numba's).
    """
    from ...machines import get_machine

    m = model if model is not None else get_machine("im")
    _shown_signals(m)  # the roles, and no model symbol named like a map column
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
