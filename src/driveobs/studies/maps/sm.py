"""A synchronous machine at speed over the ``(i_sd, i_sq)`` plane: steady states with constant rotor-frame
currents solved from the model, the observability vector ``|Psi_O|``, the determinant ``Delta`` and the
numeric measures.

The stator currents, angle, speed and field winding are found through the model's declared roles
(``[flux]``), the voltages through its equations; ``i_sd``, ``i_sq``, ``i_f`` and ``omega`` are the map's
names (rotor-frame signals), not model symbols."""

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
from ...flux import SynchronousFlux, derivative_name, rotor_frame_symbol
from ...model import Model
from .grid import (
    Axis,
    FloatArray,
    ObservabilityMap,
    field_current,
    nominal_value,
    numeric_measures,
    signal_columns,
    synchronous_roles,
    winding_inputs,
)

__all__ = ["default_dq_envelope", "sm_dq_map", "sm_steady_state"]


@dataclass(frozen=True, eq=False)
class _SmSteady:
    unknowns: tuple[str, ...]
    fn: Callable[..., Any]


def check_synchronous(model: Model) -> SynchronousFlux:
    """The model's declared flux linkages, checked for the maps: ``dtheta/dt = omega`` (the angle and speed of
    the roles), at most one rotor circuit with its voltage (the field winding), and every state outside the
    roles constant; refused with a :class:`MapError` naming the model and what is missing."""
    roles = synchronous_roles(model)
    f = dict(zip(model.state_names, model.f))
    if sp.simplify(f[roles.angle] - model.sym(roles.speed)) != 0:
        raise MapError(
            f"model {model.name!r}: d{roles.angle}/dt = {f[roles.angle]}, not the speed {roles.speed!r} of [flux]; "
            "the maps' steady states turn the rotor at that speed"
        )
    field_current(model)
    winding_inputs(model)
    moving = [n for n in model.state_names if n not in roles.role_names and f[n] != 0]
    if moving:
        raise MapError(
            f"model {model.name!r}: the state {moving[0]!r} has no role in [flux] and is not constant; the maps' "
            "steady states take the roles' states and constant ones (e.g. a load torque)"
        )
    return roles


@cache
def _sm_steady(model: Model) -> _SmSteady:
    """Inputs (and a constant load torque) of the steady state with constant rotor-frame currents at
    ``theta = 0``: ``dI_ab/dt = omega J_2 I_ab``, ``di_f/dt = 0``, ``domega/dt = 0``.

    The states are found through the model's roles (``model.flux``): stator currents, angle, speed and the
    field winding; the unknowns are the inputs and, with speed dynamics, the constant states outside the roles.
    """
    roles = check_synchronous(model)
    f = dict(zip(model.state_names, model.f))
    (sa, sb), field = roles.stator, field_current(model)
    ia, ib, w, th = model.syms(" ".join((sa, sb, roles.speed, roles.angle)))
    i_d, i_q = rotor_frame_symbol("i_sd"), rotor_frame_symbol("i_sq")
    sub = {ia: i_d, ib: i_q, th: sp.Integer(0)}
    eqs = [f[sa].xreplace(sub) + w * i_q, f[sb].xreplace(sub) - w * i_d]
    unknowns = list(model.u)
    if field is not None:
        eqs.append(f[field].xreplace(sub))
    extra = [s for s in model.x if str(s) not in roles.role_names]
    if f[roles.speed] != 0:
        eqs.append(f[roles.speed].xreplace(sub))
        unknowns += extra
    elif extra:
        raise MapError(
            f"model {model.name!r}: the state {str(extra[0])!r} has no role in [flux] and, without speed dynamics, "
            "no value in the steady state"
        )
    sol = sp.solve(eqs, unknowns, dict=True)
    if len(sol) != 1:
        raise MapError(f"model {model.name!r}: the dq steady state has {len(sol)} solutions, expected one")
    args = [i_d, i_q, *([model.sym(field)] if field is not None else []), w, *[p.symbol for p in model.parameters]]
    fn = sp.lambdify(args, [sol[0][u] for u in unknowns], modules="numpy", cse=True)
    return _SmSteady(tuple(str(u) for u in unknowns), fn)


def sm_steady_state(model: Model, i_sd: Any, i_sq: Any, omega: Any, i_f: Any = None) -> dict[str, FloatArray]:
    """The steady state of a synchronous machine with constant rotor-frame currents ``i_sd, i_sq`` (A) (and
    field current ``i_f``) at electrical speed ``omega`` (rad/s), at ``theta = 0``: every state and input
    of the model under the model's own names (the states found through its roles), as arrays of the
    broadcast shape. ``i_sd``, ``i_sq``, ``i_f`` and ``omega`` are the map's names, not model symbols."""
    roles = check_synchronous(model)
    field = field_current(model)
    if field is not None and i_f is None:
        raise MapError(f"model {model.name!r} has a field winding ({field!r}): give the field current i_f")
    parts = [np.asarray(i_sd, dtype=float), np.asarray(i_sq, dtype=float), np.asarray(omega, dtype=float)]
    if field is not None:
        parts.append(np.asarray(i_f, dtype=float))
    arrs = np.broadcast_arrays(*parts)
    d, q, w = arrs[0], arrs[1], arrs[2]
    st = _sm_steady(model)
    vals = model.parameter_values
    args = [d, q, *([arrs[3]] if field is not None else []), w, *[vals[p.name] for p in model.parameters]]
    with np.errstate(all="ignore"):
        res = st.fn(*args)
    out = {n: np.broadcast_to(np.asarray(v, dtype=float), d.shape).copy() for n, v in zip(st.unknowns, res)}
    out[roles.stator[0]] = d.astype(float).copy()
    out[roles.stator[1]] = q.astype(float).copy()
    out[roles.speed] = w.astype(float).copy()
    out[roles.angle] = np.zeros(d.shape)
    if field is not None:
        out[field] = arrs[3].astype(float).copy()
    missing = [n for n in (*model.state_names, *model.input_names) if n not in out]
    if missing:  # check_synchronous refuses such models; nothing undefined is filled in
        raise MapError(f"model {model.name!r}: the steady state does not fix {missing[0]!r}")
    return out


def rotor_frame_signals(
    model: Model, i_sd: FloatArray, i_sq: FloatArray, omega: FloatArray, i_f: FloatArray | None
) -> dict[str, Any]:
    """The rotor-frame signals of the observability vector in steady state (zero current derivatives):
    ``i_sd, i_sq, di_sd, di_sq, omega`` and the field current and its derivative under the model's name."""
    sig: dict[str, Any] = {"i_sd": i_sd, "i_sq": i_sq, "di_sd": 0.0 * i_sd, "di_sq": 0.0 * i_sd, "omega": omega}
    field = field_current(model)
    if field is not None:
        if i_f is None:
            raise MapError(f"model {model.name!r} has a field winding ({field!r}): give the field current i_f")
        sig.update({field: i_f, derivative_name(field): 0.0 * i_sd})
    return sig


@cache
def _delta(model: Model) -> tuple[Callable[..., Any], tuple[str, ...]] | None:
    """The rotor-frame determinant ``Delta`` of the currents and their first derivatives (eqs. ``delta_wrsm``
    ... ``delta_syrm``), derived from the declared flux linkages, lambdified in the rotor-frame signals; None
    when that selection is not square (a model with more states, e.g. speed dynamics)."""
    from ...observability.conditions import observability_vector

    roles = synchronous_roles(model)
    if 4 + len(roles.rotor) != model.n:
        return None
    vec = observability_vector(model)
    syms = [*vec.currents, *vec.current_derivatives]
    w = model.sym(roles.speed)
    expr = model.expand(vec.determinant)
    fn = sp.lambdify([*syms, w, *[p.symbol for p in model.parameters]], expr, modules="numpy", cse=True)
    return fn, tuple(str(s) for s in syms)


def _psi_o_zero(model: Model, i_f: float | None) -> float | None:
    """The d-axis current where ``Psi_Od`` vanishes (``i_sq = 0`` makes ``Psi_O = 0`` there), if any."""
    from ...observability.conditions import observability_vector

    vec = observability_vector(model)
    d = vec.symbols
    expr = vec.psi_Od
    field = field_current(model)
    if field is not None:
        if i_f is None:
            raise MapError(f"model {model.name!r} has a field winding ({field!r}): give the field current i_f")
        expr = expr.xreplace({d[field]: sp.Float(i_f)})
    expr = expr.xreplace(model.numeric_substitution())
    if not expr.has(d["i_sd"]):
        return None
    sol = sp.solve(expr, d["i_sd"])
    return float(sol[0]) if len(sol) == 1 else None


def default_dq_envelope(model: Model, i_f: float | None = None, n: int = 121) -> tuple[Axis, Axis]:
    """``i_sd, i_sq`` within +- the larger of three nominal currents and 1.5 times the d current where the
    observability vector vanishes (so that the weak point is on the map)."""
    i_nom = nominal_value(model, synchronous_roles(model).stator[0])
    zero = _psi_o_zero(model, i_f)
    lim = max(3.0 * i_nom, 1.5 * abs(zero) if zero is not None else 0.0)
    return Axis("i_sd", -lim, lim, n, "A"), Axis("i_sq", -lim, lim, n, "A")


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

    At each point the steady state with those constant rotor-frame currents (:func:`sm_steady_state`): the
    observability vector, the rotor-frame determinant and (``numeric``) the full-order measures; the d
    current where ``Psi_O`` vanishes is in ``info["psi_O_zero"]``.

    Parameters
    ----------
    model
        A synchronous machine model that declares its flux linkages (``[flux]`` of kind ``"synchronous"``:
        its stator currents, angle, speed and field winding are found through these roles, whatever their
        names). The map's axes ``i_sd``, ``i_sq`` and the measures are the map's names, not model symbols.
    i_sd, i_sq
        The axes (default: :func:`default_dq_envelope`).
    omega
        Electrical speed, rad/s (default: the model's nominal speed).
    i_f
        Field current of a wound rotor, A (default: its nominal value).
    numeric, threads
        Whether to add the numeric full-order measures (``sigma_min``, ``condition``, ...) at every point,
        and their worker threads (default: numba's).
    """
    from ...monitor import synchronous_indicators

    roles = check_synchronous(model)
    field = field_current(model)
    i_f0 = (nominal_value(model, field) if i_f is None else float(i_f)) if field is not None else None
    w = nominal_value(model, roles.speed) if omega is None else float(omega)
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
    sig = rotor_frame_signals(model, d, q, ww, ss[field] if field is not None else None)
    res = synchronous_indicators(model, sig, determinant=False)
    cols["psi_O"] = np.hypot(res["psi_Od"], res["psi_Oq"])
    cols["indicator"] = res["omega_minus_omega_O"]
    units.update(psi_O="Wb", indicator="rad/s")
    delta = _delta(model)
    if delta is not None:
        fn, names = delta
        vals = model.parameter_values
        with np.errstate(all="ignore"):
            value = fn(*[sig[n] for n in names], ww, *[vals[p.name] for p in model.parameters])
        cols["delta"] = np.broadcast_to(np.asarray(value, dtype=float), d.shape).copy()
        units["delta"] = "SI"
    if numeric:
        num_cols, num_units = numeric_measures(model, ss, ww, threads)
        cols.update(num_cols)
        units.update(num_units)
    # the steady state under the model's names; the stator currents are the axes (theta = 0), the angle is 0
    shown = (*model.input_names, *(n for n in model.state_names if n not in (*roles.stator, roles.angle)))
    signal_columns(model, ss, cols, units, shown)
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
