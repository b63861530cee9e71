"""Sensorless field-oriented speed control in the compiled loop, fed by any observer (issue "Sensorless in
the loop").

Field orientation after F. Blaschke, "The principle of field orientation as applied to the new TRANSVECTOR
closed-loop control system for rotating-field machines", Siemens Review 34, 1972; the current loops tuned
by internal-model control as in L. Harnefors and H.-P. Nee, "Model-based current control of AC machines
using the internal model control method", IEEE Trans. Ind. Appl. 34(1), 1998.

:class:`SensorlessSpeedControl` is a controller piece (the protocol of :mod:`.assembly`): at every control
sample

1. the observer's compiled step (:class:`~driveobs.observers.base.ObserverStep`, the contract
   ``step(mem, par, Ts, y, u_prev)``) runs once with the measured states it names (``observer.measurements``,
   default the plant's declared stator currents, then its rotor-circuit currents) and the inputs applied over
   the previous sample (``observer.inputs``, default the two stator voltages the controller drives);
2. a speed PI on ``omega_ref - omega_hat`` gives ``i_q_ref``, limited to the current circle
   ``i_d_ref^2 + i_q_ref^2 <= i_max^2`` (the d current has priority), with the anti-windup of
   :func:`driveobs.simulation.control.dq_pi_step`'s integrators (clamping or back-calculation);
3. the dq current PI of :func:`~driveobs.simulation.control.dq_pi_step` (the same law and parameter layout as
   :class:`~driveobs.simulation.control.CurrentPI`: decoupling, circular voltage limit) runs in the
   *estimated* frame, Park with ``theta_hat``, decoupled with ``omega_hat``; an observer that injects
   (``observer.injection_at``, e.g. :mod:`driveobs.observers.injection`) has its alpha-beta injection voltage
   added to the current loop's output, and the current loop uses the observer's fundamental currents
   (``observer.currents_at``) instead of the raw measurement.

``i_d_ref`` is a profile: the rated flux current of an induction machine (:func:`speed_control_tuning` derives
it from the model's rotor-flux equations and a flux level), zero or a constant for a PMSM.

:class:`ObserverOnly` runs an observer beside any other controller or driver (e.g. the V/f source of
:func:`~driveobs.simulation.control.v_over_f`) and records its estimates; it must come after the piece that
drives the observer's inputs (drivers are bound first; among controllers, list order).

Recorded channels (``prefix`` + name): ``omega_ref``, ``i_d_ref``, ``i_q_ref`` (the controller's), every
output of the observer (``theta_hat``, ``omega_hat``, ...), ``theta_field`` (the true angle of field
orientation from the plant's declared roles: the rotor angle state of a synchronous machine, ``atan2`` of the
rotor-flux states of an induction machine) and ``angle_error = theta_hat - theta_field`` wrapped to
``[-pi, pi)``.

Implementation: one :class:`~.assembly.LoopStep` whose numba step calls the observer's compiled step. It is
made by a factory closing over the observer's dispatcher (numba treats a captured compiled function as a
constant), memoised per observer step; such a step cannot be imported by name, so the loop is compiled in
the process (not cached on disk). ``mem = [controller integrators | u_prev | y | observer memory | log]``,
the log holding one row per sample (the reference columns are filled before the run, the others by the
step); ``par = [speed PI | dq PI | observer parameters]``.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import sympy as sp
from numba import njit
from numpy.typing import NDArray

from ..errors import SimulationError
from ..flux import InductionRoles, SynchronousFlux
from ..frames import wrap_angle
from ..model import Model
from ..observers.base import ObserverError, ObserverStep, wrap_pi
from .assembly import Assembly, Channel, LoopStep, Role
from .control import _AW_CODES, AntiWindup, CurrentPI, _integrate_axis, dq_pi_parameters, dq_pi_step
from .profiles import Profile, ProfileLike, as_profile

__all__ = [
    "ObserverOnly",
    "SensorlessError",
    "SensorlessSpeedControl",
    "SpeedControlConfig",
    "SpeedControlTuning",
    "field_angle",
    "speed_control_tuning",
    "stator_voltages",
    "true_field_observer",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class SensorlessError(ObserverError, SimulationError):
    """A sensorless loop that cannot be set up (the message names the model, the field or the symbol)."""


# ---------------------------------------------------------------------------------------------- layouts
#: index vector: plant positions and the offsets into ``mem``; the lists of ``y`` and ``u_prev`` follow
I_IA, I_IB, I_VA, I_VB, I_NY, I_NU, I_OY, I_OU, I_OO, I_NO, I_OL, I_NL, I_NOUT, I_INJ, I_CUR = range(15)
I_LIST = 15
#: parameter vector of the speed PI (then the 13 of :func:`~.control.dq_pi_parameters`, then the observer's)
P_KP, P_KI, P_IMAX, P_KAW, P_AW = range(5)
P_DQ = 5
P_OBS = P_DQ + 13
#: log columns before the observer's outputs
L_WREF, L_IDREF, L_IQREF = range(3)
_N_INTEG = 3  # speed, d and q integrators


def _check_positive(where: str, value: Any, *, allow_inf: bool = False, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise SensorlessError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    ok = (v >= 0 if allow_zero else v > 0) and (math.isfinite(v) or (allow_inf and v == math.inf))
    if not ok:
        raise SensorlessError(f"{where}: must be {'non-negative' if allow_zero else 'positive'} and finite, got {v!r}")
    return v


@dataclass(frozen=True)
class SpeedControlConfig:
    """Gains and limits of :class:`SensorlessSpeedControl` (SI units).

    Attributes
    ----------
    kp_speed, ki_speed
        Speed PI: A per rad/s and A per rad (``i_q_ref = kp e + ki int e``, ``e = omega_ref - omega_hat``).
    i_max
        Limit of the current vector length, A.
    kp_d, ki_d, kp_q, ki_q
        dq current PI, V/A and V/(A s) (:func:`~driveobs.simulation.control.imc_gains`).
    v_max
        Limit of the dq voltage vector length, V (``inf``: none).
    anti_windup
        ``"clamping"`` or ``"back_calculation"`` (gain ``k_i/k_p`` per loop), for the three integrators.
    decoupling
        Feed forward the speed cross terms of the dq loop with ``omega_hat`` (needs ``L_d``, ``L_q``).
    L_d, L_q, psi_r
        The controller's decoupling inductances (H) and back-EMF flux (Wb): ``v_d -= omega L_q i_q``,
        ``v_q += omega (L_d i_d + psi_r)``.
    """

    kp_speed: float
    ki_speed: float
    i_max: float
    kp_d: float
    ki_d: float
    kp_q: float
    ki_q: float
    v_max: float = math.inf
    anti_windup: AntiWindup = "clamping"
    decoupling: bool = False
    L_d: float | None = None
    L_q: float | None = None
    psi_r: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kp_speed", "ki_speed", "kp_d", "ki_d", "kp_q", "ki_q"):
            where = f"SpeedControlConfig.{name}"
            zero_ok = name in ("ki_d", "ki_q")  # a proportional current loop is a loop; the speed PI needs both
            object.__setattr__(self, name, _check_positive(where, getattr(self, name), allow_zero=zero_ok))
        object.__setattr__(self, "i_max", _check_positive("SpeedControlConfig.i_max", self.i_max))
        object.__setattr__(self, "v_max", _check_positive("SpeedControlConfig.v_max", self.v_max, allow_inf=True))
        if self.anti_windup not in _AW_CODES:
            known = ", ".join(_AW_CODES)
            raise SensorlessError(
                f"SpeedControlConfig.anti_windup: unknown anti-windup {self.anti_windup!r} (one of {known})"
            )
        if not isinstance(self.decoupling, bool):
            raise SensorlessError(f"SpeedControlConfig.decoupling: expected true or false, got {self.decoupling!r}")
        for name in ("L_d", "L_q"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _check_positive(f"SpeedControlConfig.{name}", v))
            elif self.decoupling:
                raise SensorlessError(f"SpeedControlConfig.{name}: decoupling needs the controller's {name}")
        if isinstance(self.psi_r, bool) or not isinstance(self.psi_r, (int, float)) or not math.isfinite(self.psi_r):
            raise SensorlessError(f"SpeedControlConfig.psi_r: expected a finite number of Wb, got {self.psi_r!r}")
        object.__setattr__(self, "psi_r", float(self.psi_r))

    def parameters(self) -> FloatArray:
        """``[kp, ki, i_max, k_aw, aw]`` of the speed PI, then the layout of :func:`~.control.dq_pi_parameters`."""
        dq = CurrentPI(
            0.0,
            0.0,
            self.kp_d,
            self.ki_d,
            self.kp_q,
            self.ki_q,
            v_max=self.v_max,
            anti_windup=self.anti_windup,
            decoupling=self.decoupling,
            L_d=self.L_d,
            L_q=self.L_q,
            psi_r=self.psi_r,
        )
        speed = [self.kp_speed, self.ki_speed, self.i_max, self.ki_speed / self.kp_speed, _AW_CODES[self.anti_windup]]
        return np.concatenate([speed, dq_pi_parameters(dq)])

    def describe(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["v_max"] = self.v_max if math.isfinite(self.v_max) else None
        return out


# ---------------------------------------------------------------------------------------------- from the model
def stator_voltages(model: Model) -> tuple[str, str]:
    """The inputs that drive the declared stator currents: the input ``u`` with ``d f[i_alpha]/du != 0`` and
    the one with ``d f[i_beta]/du != 0`` at the field point (the field along alpha, every state and input
    zero; see :func:`speed_control_tuning`), read from the equations, not from names.

    Raises
    ------
    SensorlessError
        If the model declares no roles, or not exactly one distinct input drives each stator current.
    """
    roles = _roles(model, "stator_voltages")
    f = dict(zip(model.state_names, model.expand(model.f), strict=True))
    point = _field_point(model, roles, None, 0.0)
    found: list[str] = []
    for cur in roles.stator:
        drive = [
            u.name
            for u in model.inputs
            if u.name not in found and _number(model, sp.diff(f[cur], u.symbol), point, f"d f[{cur}]/d {u.name}") != 0
        ]
        if len(drive) != 1:
            raise SensorlessError(
                f"model {model.name!r}: expected one input driving the stator current {cur!r}, found "
                f"{', '.join(drive) or 'none'}"
            )
        found.append(drive[0])
    return found[0], found[1]


def _roles(model: Model, who: str) -> SynchronousFlux | InductionRoles:
    if not isinstance(model, Model):
        raise SensorlessError(f"{who}: expected a driveobs Model, got {type(model).__name__}")
    roles = model.flux
    if not isinstance(roles, (SynchronousFlux, InductionRoles)):
        raise SensorlessError(
            f"{who}: model {model.name!r} declares no machine roles ([flux] table): the stator currents, the angle "
            "of field orientation and the speed cannot be found among its states"
        )
    return roles


def field_angle(model: Model, X: FloatArray) -> FloatArray:
    """The true angle of field orientation along the states ``X`` (rows: samples, columns: ``model``'s
    states), wrapped to ``[-pi, pi)``: the rotor angle state of a synchronous machine, ``atan2`` of the
    rotor-flux states of an induction machine (from the declared roles)."""
    roles = _roles(model, "field_angle")
    names = list(model.state_names)
    if isinstance(roles, SynchronousFlux):
        theta = X[:, names.index(roles.angle)]
    else:
        theta = np.arctan2(X[:, names.index(roles.rotor_flux[1])], X[:, names.index(roles.rotor_flux[0])])
    return wrap_angle(theta)


@dataclass(frozen=True)
class SpeedControlTuning:
    """What :func:`speed_control_tuning` read from a model and the gains it chose.

    Attributes
    ----------
    config
        The gains and limits.
    i_d_ref
        The d current at the operating flux: ``psi_ref / M`` of an induction machine (from its rotor-flux
        equations), the given ``i_d`` (default 0) of a synchronous machine, A.
    psi_ref
        The rotor-flux level of an induction machine, Wb (``None`` for a synchronous machine).
    L_d, L_q, R_d, R_q
        The current loops' plant ``L di/dt = v - R i`` along d and q at the field point, H and ohm.
    speed_gain
        ``d(domega/dt)/d i_q`` at the field point, rad/s^2 per A (the speed loop's plant).
    psi_emf
        The back-EMF flux of the decoupling, ``-L_q d f[i_beta]/d omega`` at zero current, Wb.
    voltages
        The stator-voltage inputs (alpha, beta), from the equations.
    """

    config: SpeedControlConfig
    i_d_ref: float
    psi_ref: float | None
    L_d: float
    L_q: float
    R_d: float
    R_q: float
    speed_gain: float
    psi_emf: float
    voltages: tuple[str, str]


def _field_point(
    model: Model, roles: SynchronousFlux | InductionRoles, psi: float | None, i_d: float
) -> dict[Any, Any]:
    """States at the field point: the field (rotor flux or rotor angle) along alpha, ``i_alpha = i_d``, all
    other states and every input zero."""
    point: dict[Any, Any] = {v.symbol: sp.Integer(0) for v in (*model.states, *model.inputs)}
    point[model.sym(roles.stator[0])] = sp.Float(i_d)
    if isinstance(roles, InductionRoles) and psi is not None:
        point[model.sym(roles.rotor_flux[0])] = sp.Float(psi)
    return point


def _number(model: Model, expr: sp.Expr, point: dict[Any, Any], what: str) -> float:
    value = sp.sympify(expr).xreplace(model.numeric_substitution()).xreplace(point)
    try:
        out = float(value)
    except TypeError:
        raise SensorlessError(f"model {model.name!r}: {what} is not a number at the field point ({value})") from None
    if not math.isfinite(out):
        raise SensorlessError(f"model {model.name!r}: {what} is not finite at the field point")
    return out


def _rated_flux(model: Model, roles: InductionRoles, flux: float | None) -> float:
    if flux is not None:
        return _check_positive("speed_control_tuning: flux", flux)
    var = next(v for v in model.states if v.name == roles.rotor_flux[0])
    return float(var.nominal)


def speed_control_tuning(
    model: Model,
    *,
    current_bandwidth: float,
    speed_bandwidth: float,
    i_max: float,
    v_max: float = math.inf,
    flux: float | None = None,
    i_d: float = 0.0,
    decoupling: bool = True,
    anti_windup: AntiWindup = "clamping",
) -> SpeedControlTuning:
    """Gains of :class:`SensorlessSpeedControl` from the controller's model (its equations and parameter values).

    At the field point (the field along alpha: rotor flux ``(psi_ref, 0)`` of an induction machine, rotor
    angle 0 of a synchronous machine; ``i_alpha = i_d_ref``, speed and inputs zero) the model's ``f`` gives
    the current loops' ``L = 1 / (d f[i]/d v)`` and ``R = -L d f[i]/d i`` (alpha: d axis, beta: q axis), the
    speed loop's ``K = d f[omega]/d i_q``, the induction machine's ``i_d_ref = psi_ref (-d f[psi]/d psi) /
    (d f[psi]/d i)`` and the back-EMF flux of the decoupling. Current PI by internal-model control
    (``k_p = L w_c``, ``k_i = R w_c``); speed PI ``k_p = w_s / K``, ``k_i = w_s^2 / (4 K)`` (a double closed-loop
    pole at ``-w_s / 2`` for ``domega/dt = K i_q``).

    Parameters
    ----------
    model
        The controller's model (with declared roles): a plant or an observer model with a speed equation.
    current_bandwidth, speed_bandwidth
        ``w_c`` and ``w_s``, rad/s.
    i_max, v_max
        Current (A) and voltage (V) vector limits.
    flux
        The rotor-flux level of an induction machine, Wb; default the nominal of its rotor-flux state.
    i_d
        The d current of a synchronous machine, A.
    decoupling, anti_windup
        As in :class:`SpeedControlConfig`.

    Raises
    ------
    SensorlessError
        If the model has no roles, no voltage drives a stator current, or the speed does not respond to the
        q current at the field point (the message names the model and the quantity).
    """
    roles = _roles(model, "speed_control_tuning")
    w_c = _check_positive("speed_control_tuning: current_bandwidth", current_bandwidth)
    w_s = _check_positive("speed_control_tuning: speed_bandwidth", speed_bandwidth)
    va, vb = stator_voltages(model)
    f = dict(zip(model.state_names, model.expand(model.f), strict=True))
    s = model.sym
    ia, ib = roles.stator
    psi_ref: float | None = None
    if isinstance(roles, InductionRoles):
        psi_ref = _rated_flux(model, roles, flux)
        pa = roles.rotor_flux[0]
        gain = _number(model, sp.diff(f[pa], s(ia)), _field_point(model, roles, psi_ref, 0.0), f"d f[{pa}]/d {ia}")
        decay = _number(model, -sp.diff(f[pa], s(pa)), _field_point(model, roles, psi_ref, 0.0), f"-d f[{pa}]/d {pa}")
        if gain == 0.0 or decay <= 0.0:
            raise SensorlessError(f"model {model.name!r}: the rotor flux {pa!r} has no stable steady state in {ia!r}")
        i_d_ref = psi_ref * decay / gain
    else:
        if isinstance(i_d, bool) or not isinstance(i_d, (int, float)) or not math.isfinite(i_d):
            raise SensorlessError(f"speed_control_tuning: i_d must be a finite number of A, got {i_d!r}")
        i_d_ref = float(i_d)
    point = _field_point(model, roles, psi_ref, i_d_ref)
    zero = _field_point(model, roles, psi_ref, 0.0)
    b_d = _number(model, sp.diff(f[ia], s(va)), point, f"d f[{ia}]/d {va}")
    b_q = _number(model, sp.diff(f[ib], s(vb)), point, f"d f[{ib}]/d {vb}")
    if b_d <= 0.0 or b_q <= 0.0:
        raise SensorlessError(f"model {model.name!r}: d f[{ia}]/d {va} and d f[{ib}]/d {vb} must be positive")
    L_d, L_q = 1.0 / b_d, 1.0 / b_q
    R_d = -L_d * _number(model, sp.diff(f[ia], s(ia)), point, f"d f[{ia}]/d {ia}")
    R_q = -L_q * _number(model, sp.diff(f[ib], s(ib)), point, f"d f[{ib}]/d {ib}")
    K = _number(model, sp.diff(f[roles.speed], s(ib)), point, f"d f[{roles.speed}]/d {ib}")
    if K <= 0.0:
        raise SensorlessError(
            f"model {model.name!r}: the speed {roles.speed!r} does not rise with the q current at the field point "
            f"(d f[{roles.speed}]/d {ib} = {K:g}); no speed loop can be tuned"
        )
    psi_emf = -L_q * _number(model, sp.diff(f[ib], s(roles.speed)), zero, f"d f[{ib}]/d {roles.speed}")
    config = SpeedControlConfig(
        kp_speed=w_s / K,
        ki_speed=w_s**2 / (4.0 * K),
        i_max=i_max,
        kp_d=L_d * w_c,
        ki_d=R_d * w_c,
        kp_q=L_q * w_c,
        ki_q=R_q * w_c,
        v_max=v_max,
        anti_windup=anti_windup,
        decoupling=decoupling,
        L_d=L_d,
        L_q=L_q,
        psi_r=psi_emf,
    )
    return SpeedControlTuning(config, i_d_ref, psi_ref, L_d, L_q, R_d, R_q, K, psi_emf, (va, vb))


# ---------------------------------------------------------------------------------------------- the sensor
TRUE_FIELD_CITATION = "no observer: the plant's true angle of field orientation and speed (a sensored drive)"


@njit(cache=True, error_model="numpy")
def true_flux_step(mem, par, Ts, y, u_prev):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """``y = (psi_alpha, psi_beta, omega)`` of the plant: ``theta = atan2(psi_beta, psi_alpha)``, ``omega``."""
    mem[0] = math.atan2(y[1], y[0])
    mem[1] = y[2]


@njit(cache=True, error_model="numpy")
def true_angle_step(mem, par, Ts, y, u_prev):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """``y = (theta, omega)`` of the plant: the angle wrapped to ``[-pi, pi)`` and the speed."""
    mem[0] = wrap_pi(y[0])
    mem[1] = y[1]


def true_field_observer(model: Model, name: str = "sensored") -> ObserverStep:
    """A "perfect observer" of the plant ``model``: the true angle of field orientation and speed, read from the
    states its roles declare (rotor-flux states of an induction machine, rotor angle of a synchronous one).

    With it :class:`SensorlessSpeedControl` is the sensored drive (the reference response of a scenario).
    """
    roles = _roles(model, "true_field_observer")
    if isinstance(roles, InductionRoles):
        meas: tuple[str, ...] = (*roles.rotor_flux, roles.speed)
        step = true_flux_step
    else:
        meas = (roles.angle, roles.speed)
        step = true_angle_step
    return ObserverStep(name, step, np.zeros(1), np.zeros(2), ("theta_hat", "omega_hat"), TRUE_FIELD_CITATION, meas)


# ---------------------------------------------------------------------------------------------- the steps
_FACTORY_LOCK = threading.Lock()
_CONTROL_STEPS: dict[int, tuple[Any, Any]] = {}
_OBSERVER_STEPS: dict[int, tuple[Any, Any]] = {}


def _control_step(observe: Any) -> Any:
    """The loop step of :class:`SensorlessSpeedControl` around the observer's compiled ``observe``."""

    @njit(error_model="numpy")
    def sensorless_speed_step(k, x, xm, u, Ts, idx, par, ref, mem):  # type: ignore[no-untyped-def]  # pragma: no cover
        ny = idx[I_NY]
        nu = idx[I_NU]
        oy = idx[I_OY]
        ou = idx[I_OU]
        oo = idx[I_OO]
        for j in range(ny):
            mem[oy + j] = xm[idx[I_LIST + j]]
        obs = mem[oo : oo + idx[I_NO]]
        observe(obs, par[P_OBS:], Ts, mem[oy : oy + ny], mem[ou : ou + nu])
        theta = obs[0]
        omega = obs[1]
        row = idx[I_OL] + k * idx[I_NL]
        e = mem[row + L_WREF] - omega
        i_d = mem[row + L_IDREF]
        i_un = par[P_KP] * e + mem[0]
        lim = math.sqrt(max(par[P_IMAX] * par[P_IMAX] - i_d * i_d, 0.0))
        i_q = min(max(i_un, -lim), lim)
        mem[0] = _integrate_axis(mem[0], e, i_un, i_q, par[P_KI], par[P_KAW], par[P_AW], Ts)
        i_a = xm[idx[I_IA]]
        i_b = xm[idx[I_IB]]
        if idx[I_CUR] >= 0:  # the observer's currents without the injection's response
            i_a = obs[idx[I_CUR]]
            i_b = obs[idx[I_CUR] + 1]
        v_a, v_b = dq_pi_step(i_a, i_b, theta, omega, 0.0, i_d, i_q, mem[1:3], par[P_DQ:P_OBS], Ts)
        if idx[I_INJ] >= 0:  # the observer's injection, added after the current loop
            v_a += obs[idx[I_INJ]]
            v_b += obs[idx[I_INJ] + 1]
        u[idx[I_VA]] = v_a
        u[idx[I_VB]] = v_b
        for j in range(nu):
            mem[ou + j] = u[idx[I_LIST + ny + j]]
        mem[row + L_IQREF] = i_q
        for j in range(idx[I_NOUT]):
            mem[row + 3 + j] = obs[j]

    return sensorless_speed_step


def _observer_step(observe: Any) -> Any:
    """The loop step of :class:`ObserverOnly` around the observer's compiled ``observe``."""

    @njit(error_model="numpy")
    def observer_only_step(k, x, xm, u, Ts, idx, par, ref, mem):  # type: ignore[no-untyped-def]  # pragma: no cover
        ny = idx[I_NY]
        nu = idx[I_NU]
        oy = idx[I_OY]
        ou = idx[I_OU]
        for j in range(ny):
            mem[oy + j] = xm[idx[I_LIST + j]]
        obs = mem[idx[I_OO] : idx[I_OO] + idx[I_NO]]
        observe(obs, par, Ts, mem[oy : oy + ny], mem[ou : ou + nu])
        for j in range(nu):
            mem[ou + j] = u[idx[I_LIST + ny + j]]
        row = idx[I_OL] + k * idx[I_NL]
        for j in range(idx[I_NOUT]):
            mem[row + j] = obs[j]

    return observer_only_step


def _memoised(cache: dict[int, tuple[Any, Any]], factory: Any, observer: ObserverStep) -> Any:
    with _FACTORY_LOCK:
        hit = cache.get(id(observer.step))
        if hit is None or hit[0] is not observer.step:
            hit = (observer.step, factory(observer.step))
            cache[id(observer.step)] = hit
        return hit[1]


# ---------------------------------------------------------------------------------------------- binding
@dataclass(frozen=True)
class _Wiring:
    """Where the observer's ``y`` and ``u_prev`` come from in the plant, and the true field angle."""

    y: tuple[int, ...]
    u: tuple[int, ...]
    y_names: tuple[str, ...]
    u_names: tuple[str, ...]


def _wiring(asm: Assembly, observer: ObserverStep, voltages: tuple[str, str], who: str) -> _Wiring:
    model = asm.model
    roles = _roles(model, who)
    if observer.measurements:
        y_names = observer.measurements
    elif isinstance(roles, SynchronousFlux):
        y_names = (*roles.stator, *roles.rotor_currents)
    else:
        y_names = tuple(roles.stator)
    for name in y_names:
        if name not in model.state_names:
            raise SensorlessError(
                f"{who}: observer {observer.name!r} measures {name!r}, which is not a state of the plant "
                f"{model.name!r} (states: {', '.join(model.state_names)})"
            )
    u_names = observer.inputs or voltages
    for name in u_names:
        if name not in model.input_names:
            raise SensorlessError(
                f"{who}: observer {observer.name!r} reads the input {name!r}, which is not an input of the plant "
                f"{model.name!r} (inputs: {', '.join(model.input_names)})"
            )
    y = tuple(model.state_names.index(n) for n in y_names)
    u = tuple(model.input_names.index(n) for n in u_names)
    return _Wiring(y, u, tuple(y_names), tuple(u_names))


def _prefix(where: str, prefix: str) -> str:
    if not isinstance(prefix, str) or (prefix and not (prefix.replace("_", "a").isalnum() and prefix.isascii())):
        raise SensorlessError(f"{where}: expected an identifier-like prefix, got {prefix!r}")
    return prefix


def _output_units(asm: Assembly, observer: ObserverStep) -> dict[str, str]:
    units = {"theta_hat": "rad", "omega_hat": "rad/s"}
    plant_units = {v.name: v.unit for v in asm.model.states}
    for name in observer.outputs[2:]:
        base = name.removesuffix("_hat")
        units[name] = plant_units.get(base, "") if name.endswith("_hat") else ""
    return units


def _layout(
    asm: Assembly, observer: ObserverStep, wiring: _Wiring, n_head: int, n_before: int
) -> tuple[IntArray, int, int]:
    """The index header (plant positions left at -1) and ``mem``'s size and log offset."""
    ny, nu, no, nout = len(wiring.y), len(wiring.u), observer.mem0.size, len(observer.outputs)
    idx = np.full(I_LIST + ny + nu, -1, dtype=np.int64)
    idx[I_NY], idx[I_NU] = ny, nu
    idx[I_OU] = n_head
    idx[I_OY] = n_head + nu
    idx[I_OO] = n_head + nu + ny
    idx[I_NO] = no
    idx[I_OL] = n_head + nu + ny + no
    idx[I_NL] = n_before + nout
    idx[I_NOUT] = nout
    idx[I_INJ], idx[I_CUR] = observer.injection_at, observer.currents_at
    idx[I_LIST : I_LIST + ny] = wiring.y
    idx[I_LIST + ny :] = wiring.u
    size = int(idx[I_OL] + (asm.n_steps + 1) * idx[I_NL])
    return idx, size, int(idx[I_OL])


def _log(asm: Assembly, position: int, idx: IntArray) -> FloatArray:
    """The log rows of the step at ``position`` after the run, shape ``(N + 1, columns)``."""
    mem = asm.final_memories[position]
    start = int(idx[I_OL])
    return mem[start:].reshape(asm.n_steps + 1, int(idx[I_NL]))


def _observer_channels(
    asm: Assembly, observer: ObserverStep, log: FloatArray, first: int, prefix: str, X: FloatArray
) -> list[Channel]:
    units = _output_units(asm, observer)
    out: list[Channel] = []
    for j, name in enumerate(observer.outputs):
        out.append((prefix + name, log[:, first + j].copy(), units[name], f"observer {observer.name!r}"))
    theta_true = field_angle(asm.model, X)
    err = wrap_angle(log[:, first] - theta_true)
    out.append((prefix + "theta_field", theta_true, "rad", "true angle of field orientation"))
    out.append((prefix + "angle_error", np.asarray(err, dtype=np.float64), "rad", "theta_hat - theta_field"))
    return out


@dataclass(frozen=True)
class SensorlessSpeedControl:
    """Field-oriented speed control on the estimated angle and speed of any observer (see the module docstring).

    Attributes
    ----------
    observer
        The compiled observer (:class:`~driveobs.observers.base.ObserverStep`).
    omega_ref
        Electrical speed reference, rad/s (a profile).
    i_d_ref
        d-current reference, A (a profile; e.g. :attr:`SpeedControlTuning.i_d_ref`).
    config
        Gains and limits (:class:`SpeedControlConfig`, e.g. :attr:`SpeedControlTuning.config`).
    voltages
        The stator-voltage inputs (alpha, beta); empty: found from the plant's equations
        (:func:`stator_voltages`).
    prefix
        Put before every recorded channel's name.
    """

    role: ClassVar[Role] = "controller"
    observer: ObserverStep
    omega_ref: ProfileLike
    i_d_ref: ProfileLike
    config: SpeedControlConfig
    voltages: tuple[str, ...] = ()
    prefix: str = field(default="")

    def __post_init__(self) -> None:
        if not isinstance(self.observer, ObserverStep):
            raise SensorlessError(
                f"SensorlessSpeedControl.observer: expected an ObserverStep, got {type(self.observer).__name__}"
            )
        if not isinstance(self.config, SpeedControlConfig):
            raise SensorlessError(
                f"SensorlessSpeedControl.config: expected a SpeedControlConfig, got {type(self.config).__name__}"
            )
        try:
            object.__setattr__(self, "omega_ref", as_profile(self.omega_ref, "SensorlessSpeedControl.omega_ref"))
            object.__setattr__(self, "i_d_ref", as_profile(self.i_d_ref, "SensorlessSpeedControl.i_d_ref"))
        except SimulationError as exc:
            raise SensorlessError(str(exc)) from None
        pair = tuple(self.voltages)
        if pair and (len(pair) != 2 or pair[0] == pair[1] or not all(isinstance(v, str) for v in pair)):
            raise SensorlessError(f"SensorlessSpeedControl.voltages: expected two distinct input names, got {pair!r}")
        object.__setattr__(self, "voltages", pair)
        _prefix("SensorlessSpeedControl.prefix", self.prefix)

    def bind(self, asm: Assembly, who: str) -> None:
        """Take the voltage inputs and add the compiled step and its recorder (see the module docstring)."""
        model = asm.model
        roles = _roles(model, who)
        voltages = (self.voltages[0], self.voltages[1]) if self.voltages else stator_voltages(model)
        wiring = _wiring(asm, self.observer, voltages, who)
        idx, size, log0 = _layout(asm, self.observer, wiring, _N_INTEG, 3)
        idx[I_IA] = asm.state(roles.stator[0], f"{who}: stator current")
        idx[I_IB] = asm.state(roles.stator[1], f"{who}: stator current")
        idx[I_VA] = asm.claim(voltages[0], who)
        idx[I_VB] = asm.claim(voltages[1], who)
        assert isinstance(self.omega_ref, Profile) and isinstance(self.i_d_ref, Profile)
        w_ref, id_ref = self.omega_ref(asm.t), self.i_d_ref(asm.t)
        if not (np.isfinite(w_ref).all() and np.isfinite(id_ref).all()):
            raise SensorlessError(f"{who}: omega_ref and i_d_ref must be finite")
        if np.any(np.abs(id_ref) > self.config.i_max):
            raise SensorlessError(f"{who}: i_d_ref exceeds config.i_max = {self.config.i_max:g} A")
        mem = np.zeros(size)
        o = int(idx[I_OO])
        mem[o : o + self.observer.mem0.size] = self.observer.mem0
        rows = mem[log0:].reshape(asm.n_steps + 1, int(idx[I_NL]))
        rows[:, L_WREF], rows[:, L_IDREF] = w_ref, id_ref
        par = np.concatenate([self.config.parameters(), self.observer.par])
        step = _memoised(_CONTROL_STEPS, _control_step, self.observer)
        position = len(asm.steps)
        asm.add_step(LoopStep(step, idx, par, (), mem))
        prefix = self.prefix

        def channels(X: FloatArray, U: FloatArray, Y: FloatArray) -> list[Channel]:
            log = _log(asm, position, idx)
            out: list[Channel] = [
                (prefix + "omega_ref", log[:, L_WREF].copy(), "rad/s", "speed reference"),
                (prefix + "i_d_ref", log[:, L_IDREF].copy(), "A", "d-current reference (estimated frame)"),
                (prefix + "i_q_ref", log[:, L_IQREF].copy(), "A", "q-current reference (estimated frame)"),
            ]
            return out + _observer_channels(asm, self.observer, log, 3, prefix, X)

        asm.add_recorder("controller", channels)

    def describe(self) -> dict[str, Any]:
        assert isinstance(self.omega_ref, Profile) and isinstance(self.i_d_ref, Profile)
        return {
            "type": "sensorless_speed_control",
            "observer": self.observer.name,
            "citation": self.observer.citation,
            "omega_ref": self.omega_ref.describe(),
            "i_d_ref": self.i_d_ref.describe(),
            "config": self.config.describe(),
            "voltages": list(self.voltages),
            "prefix": self.prefix,
        }


@dataclass(frozen=True)
class ObserverOnly:
    """An observer run beside another controller or driver: it records its estimates, drives nothing.

    Attributes
    ----------
    observer
        The compiled observer.
    voltages
        The inputs the observer reads when ``observer.inputs`` is empty; empty: found from the plant's
        equations (:func:`stator_voltages`).
    prefix
        Put before every recorded channel's name.
    """

    role: ClassVar[Role] = "controller"
    observer: ObserverStep
    voltages: tuple[str, ...] = ()
    prefix: str = ""

    def __post_init__(self) -> None:
        if isinstance(self.observer, ObserverStep) and self.observer.injection_at >= 0:
            raise SensorlessError(
                f"ObserverOnly: observer {self.observer.name!r} injects a voltage, which only a controller that "
                "drives the voltages can apply (use SensorlessSpeedControl)"
            )
        if not isinstance(self.observer, ObserverStep):
            raise SensorlessError(
                f"ObserverOnly.observer: expected an ObserverStep, got {type(self.observer).__name__}"
            )
        pair = tuple(self.voltages)
        if pair and (len(pair) != 2 or pair[0] == pair[1] or not all(isinstance(v, str) for v in pair)):
            raise SensorlessError(f"ObserverOnly.voltages: expected two distinct input names, got {pair!r}")
        object.__setattr__(self, "voltages", pair)
        _prefix("ObserverOnly.prefix", self.prefix)

    def bind(self, asm: Assembly, who: str) -> None:
        """Add the compiled observer step and its recorder; the observer's inputs must be driven already."""
        voltages = (self.voltages[0], self.voltages[1]) if self.voltages else stator_voltages(asm.model)
        wiring = _wiring(asm, self.observer, voltages, who)
        undriven = [n for n in wiring.u_names if n not in asm.owner]
        if undriven:
            raise SensorlessError(
                f"{who}: the observer reads the input {undriven[0]!r}, which nothing before it drives (put the "
                "driver or controller of that input before the ObserverOnly piece)"
            )
        idx, size, _ = _layout(asm, self.observer, wiring, 0, 0)
        mem = np.zeros(size)
        o = int(idx[I_OO])
        mem[o : o + self.observer.mem0.size] = self.observer.mem0
        step = _memoised(_OBSERVER_STEPS, _observer_step, self.observer)
        position = len(asm.steps)
        asm.add_step(LoopStep(step, idx, self.observer.par, (), mem))
        prefix = self.prefix

        def channels(X: FloatArray, U: FloatArray, Y: FloatArray) -> list[Channel]:
            return _observer_channels(asm, self.observer, _log(asm, position, idx), 0, prefix, X)

        asm.add_recorder("controller", channels)

    def describe(self) -> dict[str, Any]:
        return {
            "type": "observer_only",
            "observer": self.observer.name,
            "citation": self.observer.citation,
            "voltages": list(self.voltages),
            "prefix": self.prefix,
        }
