"""A synchronous machine at standstill and low speed under high-frequency injection: the empirical Gramian's
smallest eigenvalue, the least observable direction and the RMS of ``omega - omega_O`` over amplitude and
frequency, for injection on the d axis, the q axis or the field winding.

The winding currents (stator alpha, beta and the field winding) and the angle and speed are found through
the model's declared roles (``[flux]``), whatever their names; ``d``, ``q``, ``f``, ``I_HF``, ``f_HF`` and
``omega`` are the map's names."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from functools import cache
from typing import Any

import numpy as np
import sympy as sp

from ...errors import MapError
from ...flux import derivative_name
from ...model import Model
from ...report.metrics import finite_rms
from .grid import Axis, FloatArray, ObservabilityMap, field_current, nominal_value, synchronous_roles
from .sm import check_synchronous

__all__ = ["sm_injection_map"]


# ---------------------------------------------------------------------------------------------- injection
def _current_states(model: Model) -> list[str]:
    """The winding currents of the ideal current control, found through the roles: the stator currents
    ``(alpha, beta)`` and the field winding's current."""
    roles = synchronous_roles(model)
    field = field_current(model)
    return [*roles.stator, *([field] if field is not None else [])]


@cache
def _affine_inputs(model: Model) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """``a(x)`` and ``B(x)`` of the current rows ``dI/dt = a(x) + B(x) u`` (vectorised), the rows in the order
    of :func:`_current_states`."""
    rows = [model.state_names.index(n) for n in _current_states(model)]
    fI = sp.Matrix([model.expand(model.f[j]) for j in rows])
    B = fI.jacobian(model.u)
    if any(e.free_symbols & set(model.u) for e in B):
        raise MapError(f"model {model.name!r}: the current dynamics are not affine in the voltages")
    if B.rows != B.cols:
        currents = ", ".join(_current_states(model))
        raise MapError(
            f"model {model.name!r}: {B.cols} inputs for {B.rows} winding currents ({currents}); the ideal current "
            "control of the injection map needs one voltage per winding"
        )
    a = fI.xreplace({s: 0 for s in model.u})
    args = [*model.x, *[p.symbol for p in model.parameters]]
    return (
        sp.lambdify(args, list(a), modules="numpy", cse=True),
        sp.lambdify(args, [list(B.row(i)) for i in range(B.rows)], modules="numpy", cse=True),
    )


def _injection_axes(model: Model, axes: Sequence[str] | None) -> tuple[str, ...]:
    wound = field_current(model) is not None
    allowed = ("d", "q", "f") if wound else ("d", "q")
    chosen = tuple(axes) if axes else allowed
    for a in chosen:
        if a not in allowed:
            raise MapError(
                f"--axis: {a!r} is not an injection axis of {model.name!r} (choose from {', '.join(allowed)})"
            )
    return chosen


def default_amplitude(model: Model) -> float:
    """A quarter of the nominal field current for a wound rotor, else a tenth of the nominal stator current
    (the states found through the model's roles)."""
    field = field_current(model)
    if field is not None:
        return 0.25 * nominal_value(model, field)
    return 0.1 * nominal_value(model, synchronous_roles(model).stator[0])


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
    from ...frames import inverse_park, inverse_park_derivative
    from ...monitor import synchronous_indicators

    a_fn, B_fn, pvals = inverse
    d0, q0, f0 = point
    roles = synchronous_roles(model)
    field = field_current(model)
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
    X = np.zeros((tk.size, model.n))  # every state has a role (checked by _injection_settings)
    X[:, col[roles.stator[0]]], X[:, col[roles.stator[1]]] = ia, ib
    X[:, col[roles.speed]], X[:, col[roles.angle]] = w, th
    target = [dia, dib]
    if field is not None:
        X[:, col[field]] = i_ff
        target.append(di_f)
    av = np.array([np.broadcast_to(v, tk.shape) for v in a_fn(*X.T, *pvals)])
    Bm = np.array([[np.broadcast_to(v, tk.shape) for v in row] for row in B_fn(*X.T, *pvals)])
    rhs = (np.array(target) - av).T[:, :, None]
    u = np.linalg.solve(np.moveaxis(Bm, -1, 0), rhs)[:, :, 0]
    x0 = X[0].copy()
    x0[col[roles.stator[0]]], x0[col[roles.stator[1]]] = d0, q0  # the state at t = 0 (tk[0] is half a sample)
    if field is not None:
        x0[col[field]] = f0
    x0[col[roles.angle]] = 0.0
    sig = {"i_sd": i_d, "i_sq": i_q, "di_sd": di_d, "di_sq": di_q, "omega": np.full(tk.shape, w)}
    if field is not None:
        sig.update({field: i_ff, derivative_name(field): di_f})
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
    roles = check_synchronous(model)
    f_dyn = dict(zip(model.state_names, model.f))
    if f_dyn[roles.speed] != 0:
        raise MapError(
            f"model {model.name!r} has speed dynamics; the injection map uses the constant-speed model "
            f"(e.g. {model.name.removesuffix('_mech')!r}); --kind dq maps this one at speed"
        )
    outside = [n for n in model.state_names if n not in roles.role_names]
    if outside:
        raise MapError(
            f"model {model.name!r}: the state {outside[0]!r} has no role in [flux]; the injection map's ideal "
            "current control fixes the states of the roles only"
        )
    field = field_current(model)
    chosen = _injection_axes(model, axes)
    i_nom = nominal_value(model, roles.stator[0])
    amp = amplitude or Axis("I_HF", 0.0, default_amplitude(model), 11, "A")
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
    f0 = (nominal_value(model, field) if i_f is None else float(i_f)) if field is not None else 0.0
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
        A synchronous machine with constant speed (``domega/dt = 0``, the paper's analysis model) that declares
        its flux linkages (``[flux]`` of kind ``"synchronous"``; at most one rotor circuit, the field winding
        with its voltage input; no state outside the roles).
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
    chosen, amp, freq, T_target, (d0, q0, f0), speeds_ = _injection_settings(
        model, amplitude, frequency, axes, speeds, (i_sd, i_sq, i_f), periods, window, samples_per_period
    )
    wound = field_current(model) is not None
    t0 = time.perf_counter()
    a_fn, B_fn = _affine_inputs(model)
    vals = model.parameter_values
    inverse = (a_fn, B_fn, [vals[p.name] for p in model.parameters])
    A_v, F_v = amp.values(), freq.values()
    shape = (len(chosen), len(speeds_), len(A_v), len(F_v))
    fields = {
        "lambda_min": np.zeros(shape),
        "lambda_max": np.zeros(shape),
        "indicator": np.zeros(shape),
        "direction": np.empty(shape, dtype=object),
        "direction_share": np.zeros(shape),
    }
    cases = [
        (ai, axis, wi, w, mi, A)
        for ai, axis in enumerate(chosen)
        for wi, w in enumerate(speeds_)
        for mi, A in enumerate(A_v)
    ]
    for fi, fh in enumerate(F_v):
        _at_frequency(model, inverse, cases, float(fh), T_target, samples_per_period, epsilon, (d0, q0, f0), fields, fi)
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


def _at_frequency(
    model: Model,
    inverse: tuple[Callable[..., Any], Callable[..., Any], Sequence[float]],
    cases: Sequence[tuple[int, str, int, float, int, float]],
    fh: float,
    T_target: float,
    S: int,
    epsilon: float,
    point: tuple[float, float, float],
    fields: Mapping[str, np.ndarray],
    fi: int,
) -> None:
    """The measures of every case ``(axis, speed, amplitude)`` injected at the frequency ``fh`` (Hz), index
    ``fi`` of the frequency axis, into ``fields``: one batch of empirical Gramians over whole injection
    periods of ``S`` samples, about ``T_target`` s long."""
    from ...observability.gramian import gramian_batch
    from ...observability.measures import name_direction

    Ts = 1.0 / (fh * S)
    L = max(1, round(T_target * fh)) * S
    tk: FloatArray = np.asarray((np.arange(L) + 0.5) * Ts, dtype=np.float64)  # the inputs at the middle of each sample
    wh = 2.0 * math.pi * fh
    X0s, Us = [], []
    for ai, axis, wi, w, mi, A in cases:
        x0, u, q_rms = _injected(model, inverse, axis, w, A, wh, tk, point)
        X0s.append(x0)
        Us.append(u)
        fields["indicator"][ai, wi, mi, fi] = q_rms
    starts = np.arange(len(Us), dtype=np.int64) * L
    _, ev, vecs = gramian_batch(model, np.array(X0s), np.concatenate(Us, axis=0), starts, L, Ts, epsilon=epsilon)
    T_w = L * Ts
    for k, (ai, _, wi, _, mi, _) in enumerate(cases):
        at = (ai, wi, mi, fi)
        fields["lambda_min"][at] = max(float(ev[k, 0]), 0.0) / T_w
        fields["lambda_max"][at] = float(ev[k, -1]) / T_w
        v = vecs[k][:, 0]
        fields["direction"][at] = name_direction(v, model.state_names)
        fields["direction_share"][at] = float(np.max(v * v))
