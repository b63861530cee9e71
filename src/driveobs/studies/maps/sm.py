"""A synchronous machine at speed over the ``(i_sd, i_sq)`` plane: steady states with constant rotor-frame
currents solved from the model, the observability vector ``|Psi_O|``, the determinant ``Delta`` and the
numeric measures."""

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
from .grid import Axis, FloatArray, ObservabilityMap, nominal_value, numeric_measures, require_kind

__all__ = ["default_dq_envelope", "sm_dq_map", "sm_steady_state"]


@dataclass(frozen=True, eq=False)
class _SmSteady:
    unknowns: tuple[str, ...]
    fn: Callable[..., Any]


def check_synchronous(model: Model) -> None:
    require_kind(model, "synchronous")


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
    check_synchronous(model)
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
    from ...observability.conditions import observability_vector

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


def default_dq_envelope(model: Model, i_f: float | None = None, n: int = 121) -> tuple[Axis, Axis]:
    """``i_sd, i_sq`` within +- the larger of three nominal currents and 1.5 times the d current where the
    observability vector vanishes (so that the weak point is on the map)."""
    i_nom = nominal_value(model, "i_sa", 10.0)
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
        A synchronous machine model of the library form (states ``i_sa, i_sb[, i_f], omega, theta``).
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

    check_synchronous(model)
    wound = "i_f" in model.state_names
    i_f0 = (nominal_value(model, "i_f", 1.0) if i_f is None else float(i_f)) if wound else None
    w = nominal_value(model, "omega", 100.0) if omega is None else float(omega)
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
        num_cols, num_units = numeric_measures(model, ss, ww, threads)
        cols.update(num_cols)
        units.update(num_units)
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
