"""The induction machine's operating map over the ``(omega_e, T_m)`` plane (section 4.4, figure
``obsv_line_im``): rotating steady states solved from the model, the paper's indicator, ``Delta_y2``, the
numeric measures and the unobservability line."""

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
from ...flux import InductionRoles
from ...model import Model
from .grid import Axis, FloatArray, ObservabilityMap, numeric_measures, require_kind

__all__ = ["default_im_envelope", "im_operating_map", "im_operating_points", "im_steady_state"]


@dataclass(frozen=True, eq=False)
class _ImSteady:
    unknowns: tuple[str, ...]
    fn: Callable[..., Any]
    params: tuple[str, ...]


@cache
def _im_steady(model: Model) -> _ImSteady:
    """The rotating steady state of an induction machine model, solved by sympy (see the module docstring)."""
    from ...observability.conditions import induction_conditions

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
    from ...observability.conditions import induction_conditions, unobservability_line

    return unobservability_line(induction_conditions(model))


def im_steady_state(model: Model, omega_e: Any, T_m: Any, psi_rd: float | Any) -> dict[str, FloatArray]:
    """The rotating steady state of an induction machine at electrical speed ``omega_e`` (rad/s), torque
    ``T_m`` (N m) and rotor flux ``psi_rd`` (Wb).

    Returns every state and input of the model (the flux along alpha at ``t = 0``) and ``omega_s``, the
    stator angular frequency (rad/s), as arrays of the broadcast shape.
    """
    require_kind(model, "induction")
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
    from ...machines import get_machine
    from ...monitor import induction_indicators

    m = model if model is not None else get_machine("im")
    require_kind(m, "induction")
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
        num_cols, num_units = numeric_measures(m, ss, ss["omega_s"], threads)
        cols.update(num_cols)
        units.update(num_units)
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
    threads
        Worker threads of the numeric measures (default: numba's).
    """
    from ...machines import get_machine

    m = model if model is not None else get_machine("im")
    require_kind(m, "induction")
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
