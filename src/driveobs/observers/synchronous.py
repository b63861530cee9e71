"""The active-flux (back-EMF) observer with a phase-locked loop, for any synchronous machine model.

The observer follows the *active flux* concept of I. Boldea, M. C. Paicu and G.-D. Andreescu, "Active flux
concept for motion-sensorless unified AC drives", IEEE Transactions on Power Electronics 23(5), 2008: with
``psi_sq = L_q i_sq``, the vector

    psi_a = psi_s - L_q i_s = R(theta) [psi_sd - L_q i_sd, 0]

lies on the rotor's d axis for every synchronous machine (PMSM, IPMSM, SyRM, WRSM), so its angle is the
rotor angle. The stator flux ``psi_s`` (stationary frame) comes from the voltage model
``d psi_s/dt = v_s - R_s i_s`` (the integral of the back-EMF, N. Matsui, "Sensorless PM brushless DC motor
drives", IEEE Transactions on Industrial Electronics 43(2), 1996), with the drift of the open integrator
removed by pulling it toward the current model in the estimated rotor frame (the voltage-current model
with compensator of Boldea et al.):

    d psi_s/dt = v_s - R_s i_s - omega_c (psi_s - psi_s,cm(theta_hat, i_s)),
    psi_s,cm = R(theta_hat) [psi_sd(i_sd_hat, i_r), L_q i_sq_hat],  [i_sd_hat, i_sq_hat] = R(theta_hat)^T i_s.

The time derivative of the active flux, ``v_s - R_s i_s - L_q di_s/dt``, is the extended EMF of S. Morimoto,
K. Kawamoto, M. Sanada and Y. Takeda, "Sensorless control strategy for salient-pole PMSM based on extended
EMF in rotating reference frame", IEEE Transactions on Industry Applications 38(4), 2002: integrating it (as
here) rather than differentiating the current keeps the observer free of a derivative of measured noise.

Above ``omega_c`` the voltage model dominates and the angle of ``psi_a`` converges to the rotor angle; at
standstill the back-EMF vanishes, the estimate follows the current model in its *own* frame and a wrong
angle is never corrected (the machine is not observable there without injection). A PLL (a PI on
``sin(theta_a - theta_hat)``, the cross product of the unit vectors) gives the filtered angle ``theta_hat``
and the speed ``omega_hat`` (its integrator). The active flux must point along +d, ``psi_sd - L_q i_sd > 0``
(a SyRM with ``L_d > L_q`` needs ``i_sd > 0``); otherwise the PLL locks on ``theta + pi``. Per sample, ``v_s``
is the held voltage of the previous sample, ``i_s`` over it the mean of the two samples' currents
(trapezoidal), and the drift correction is implicit (stable for any ``omega_c Ts``).

Everything the observer needs is derived from the model: ``L_q = d psi_sq / d i_sq`` (``psi_sq`` must depend on
``i_sq`` alone, linearly, without offset); the current model's ``psi_sd = L_dd i_sd + sum_j M_j i_rj +
psi_0`` (affine: its derivatives and its value at zero current); ``R_s`` and the stator-voltage inputs from
the stator rows of ``f``: the time derivative of ``psi_s(x)`` along ``f`` must be ``v_s - R_s i_s`` (checked at
sample points). A model outside this family is refused with the reason.

Memory: ``mem[0]`` ``theta_hat``, ``mem[1]`` ``omega_hat``, ``mem[2:4]`` the stator flux ``psi_s`` (alpha,
beta), ``mem[4]`` ``|psi_a|``, ``mem[5]`` the angle of ``psi_a`` (outputs ``psi_sa_hat``, ``psi_sb_hat``,
``psi_a_hat``, ``theta_a_hat``), then the PLL's PI output, the previous stator current (alpha, beta) and the
number of samples done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sympy as sp
from numba import njit

from ..errors import DriveObsError
from ..flux import SynchronousFlux, rotor_frame_symbol
from ..model import Model
from ..names import check_identifier
from .base import ObserverError, ObserverStep, sample_time, wrap_pi

__all__ = ["ACTIVE_FLUX_CITATION", "ActiveFluxConfig", "SynchronousCoefficients", "build_active_flux", "coefficients"]

ACTIVE_FLUX_CITATION = (
    "I. Boldea, M. C. Paicu, G.-D. Andreescu, 'Active flux concept for motion-sensorless unified AC drives', "
    "IEEE Trans. Power Electron. 23(5), 2008; N. Matsui, 'Sensorless PM brushless DC motor drives', IEEE Trans. "
    "Ind. Electron. 43(2), 1996"
)

#: ``|psi_a|`` (Wb) below which its angle is undefined and the PLL runs on without a correction
PSI_A_MIN = 1e-9
#: the PLL must be slow against the sampling: ``pll_bandwidth * Ts`` at most this
PLL_TS_MAX = 0.2
#: sample points of the symbolic checks of ``d psi_s/dt = v_s - R_s i_s`` and their relative tolerance
_CHECK_POINTS = 6
_CHECK_RTOL = 1e-9

# par: R_s, L_q, L_dd, psi_0, omega_c, k_p, k_i, number of rotor circuits, their M_j
_P_RS, _P_LQ, _P_LDD, _P_PSI0, _P_WC, _P_KP, _P_KI, _P_NR, _P_M = range(9)
# mem beyond the outputs: PI output, previous current (alpha, beta), sample count
_M_PI, _M_IA, _M_IB, _M_COUNT = 6, 7, 8, 9
_OUTPUTS = ("theta_hat", "omega_hat", "psi_sa_hat", "psi_sb_hat", "psi_a_hat", "theta_a_hat")


@dataclass(frozen=True)
class ActiveFluxConfig:
    """Tuning of the active-flux observer.

    Attributes
    ----------
    pll_bandwidth
        ``omega_pll``, rad/s: the PLL's PI is ``k_p = 2 zeta omega_pll``, ``k_i = omega_pll^2`` (a double pole
        at ``-omega_pll`` for ``zeta = 1``). Default 20 Hz.
    drift_bandwidth
        ``omega_c``, rad/s: the crossover between the current model (below) and the voltage model (above);
        the initial flux error decays at this rate. Default 30 rad/s.
    theta0
        Initial angle estimate, rad (electrical).
    omega0
        Initial speed estimate, rad/s (electrical).
    pll_damping
        ``zeta`` of the PLL.
    label
        Name of the observer (an identifier: it names the output folder).
    """

    pll_bandwidth: float = 2.0 * math.pi * 20.0
    drift_bandwidth: float = 30.0
    theta0: float = 0.0
    omega0: float = 0.0
    pll_damping: float = 1.0
    label: str = "active_flux"

    def __post_init__(self) -> None:
        try:
            check_identifier(self.label, "ActiveFluxConfig.label")
        except DriveObsError as exc:
            raise ObserverError(str(exc)) from None
        for name in ("pll_bandwidth", "drift_bandwidth", "theta0", "omega0", "pll_damping"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ObserverError(f"ActiveFluxConfig.{name} must be a number, got {type(value).__name__}")
            if not math.isfinite(float(value)):
                raise ObserverError(f"ActiveFluxConfig.{name} must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("pll_bandwidth", "drift_bandwidth", "pll_damping"):
            if not getattr(self, name) > 0.0:
                raise ObserverError(f"ActiveFluxConfig.{name} must be positive, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class SynchronousCoefficients:
    """What the observer takes from a synchronous machine model (SI units).

    Attributes
    ----------
    R_s
        Stator resistance, from ``d psi_s/dt = v_s - R_s i_s`` along the model's ``f``.
    L_q
        ``d psi_sq / d i_sq``.
    L_dd
        ``d psi_sd / d i_sd``.
    psi_0
        ``psi_sd`` at zero currents (the magnet flux).
    M
        ``d psi_sd / d i_r`` for each rotor circuit.
    stator, voltages, rotor
        The stator-current states (alpha, beta), the stator-voltage inputs (alpha, beta) and the rotor
        current states of the model.
    """

    R_s: float
    L_q: float
    L_dd: float
    psi_0: float
    M: tuple[float, ...]
    stator: tuple[str, str]
    voltages: tuple[str, str]
    rotor: tuple[str, ...]


def _number(expr: sp.Expr, what: str, who: str) -> float:
    if expr.free_symbols:
        names = ", ".join(sorted(str(s) for s in expr.free_symbols))
        raise ObserverError(f"{who}: {what} depends on {names}; the observer supports constant coefficients only")
    value = float(expr)
    if not math.isfinite(value):
        raise ObserverError(f"{who}: {what} is not finite")
    return value


def _flux_coefficients(model: Model, roles: SynchronousFlux, who: str) -> tuple[float, float, float, list[float]]:
    """``L_q``, ``L_dd``, ``psi_0`` and the ``M_j`` from the declared flux linkages at the parameter values."""
    num = model.numeric_substitution()
    i_sd, i_sq = rotor_frame_symbol("i_sd"), rotor_frame_symbol("i_sq")
    psi_sq = sp.expand(sp.sympify(model.expand(roles.psi_sq)).xreplace(num))
    psi_sd = sp.expand(sp.sympify(model.expand(roles.psi_sd)).xreplace(num))
    other = psi_sq.free_symbols - {i_sq}
    if other:
        names = ", ".join(sorted(str(s) for s in other))
        raise ObserverError(
            f"{who}: [flux] psi_sq = {roles.psi_sq} depends on {names}; the active flux psi_s - L_q i_s needs "
            "psi_sq = L_q*i_sq (a function of i_sq alone)"
        )
    L_q = _number(sp.diff(psi_sq, i_sq), "[flux] psi_sq: d psi_sq/d i_sq", who)
    if psi_sq.xreplace({i_sq: 0}) != 0 or not L_q > 0.0:
        raise ObserverError(
            f"{who}: [flux] psi_sq = {roles.psi_sq} is not L_q*i_sq with L_q > 0 (an offset or a sign); the active "
            "flux needs it"
        )
    rotor = [model.sym(n) for n in roles.rotor_currents]
    currents = [i_sd, *rotor]
    other = psi_sd.free_symbols - set(currents)
    if other:
        names = ", ".join(sorted(str(s) for s in other))
        raise ObserverError(f"{who}: [flux] psi_sd depends on {names}, not only on i_sd and the rotor currents")
    coeffs = [_number(sp.diff(psi_sd, c), f"[flux] psi_sd: d psi_sd/d {c} (affine psi_sd)", who) for c in currents]
    psi_0 = _number(psi_sd.xreplace({c: 0 for c in currents}), "[flux] psi_sd at zero current", who)
    return L_q, coeffs[0], psi_0, coeffs[1:]


def _stator_flux_rows(model: Model, roles: SynchronousFlux) -> tuple[sp.Matrix, list[sp.Symbol]]:
    """``d psi_s/dt`` (stationary frame) along ``f`` at the parameter values, and the stator-current symbols."""
    num = model.numeric_substitution()
    theta = model.sym(roles.angle)
    i_a, i_b = (model.sym(n) for n in roles.stator)
    c, s = sp.cos(theta), sp.sin(theta)
    dq = {rotor_frame_symbol("i_sd"): c * i_a + s * i_b, rotor_frame_symbol("i_sq"): -s * i_a + c * i_b}
    psi_d = sp.sympify(model.expand(roles.psi_sd)).xreplace(dq).xreplace(num)
    psi_q = sp.sympify(model.expand(roles.psi_sq)).xreplace(dq).xreplace(num)
    psi_s = sp.Matrix([c * psi_d - s * psi_q, s * psi_d + c * psi_q])
    f = sp.Matrix(model.expand(model.f)).xreplace(num)
    return psi_s.jacobian(model.x) * f, [i_a, i_b]


def _sample_points(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic sample points of the states and inputs, on the scale of their nominal values."""
    rng = np.random.default_rng(20080501)
    scale = np.array([math.pi if v.angle else v.nominal for v in model.states])  # angles: the whole circle
    xs = rng.uniform(-1.0, 1.0, (_CHECK_POINTS, model.n)) * scale
    us = rng.uniform(-1.0, 1.0, (_CHECK_POINTS, len(model.inputs))) * np.array([v.nominal for v in model.inputs])
    return xs, us


def _resistance(model: Model, roles: SynchronousFlux, who: str) -> tuple[float, tuple[str, str]]:
    """``R_s`` and the stator-voltage inputs: ``d psi_s/dt = v_s - R_s i_s`` checked at sample points."""
    dpsi, i_s = _stator_flux_rows(model, roles)
    args = [*model.x, *model.u]
    rate = sp.lambdify(args, dpsi, modules="numpy")
    B = sp.lambdify(args, dpsi.jacobian(model.u), modules="numpy")
    A = sp.lambdify(args, -dpsi.jacobian(sp.Matrix(i_s)), modules="numpy")
    xs, us = _sample_points(model)
    Bs = np.array([np.asarray(B(*x, *u), dtype=float) for x, u in zip(xs, us, strict=True)])
    As = np.array([np.asarray(A(*x, *u), dtype=float) for x, u in zip(xs, us, strict=True)])
    cols = []
    for row in range(2):
        hits = [j for j in range(Bs.shape[2]) if np.allclose(Bs[:, :, j], np.eye(2)[:, row], rtol=0, atol=1e-9)]
        if len(hits) != 1:
            raise ObserverError(
                f"{who}: model {model.name!r}: the stator flux of [flux] does not follow d psi_s/dt = v_s - R_s i_s "
                "with one voltage input per axis (the derivative of psi_s along f has no unit input column)"
            )
        cols.append(hits[0])
    others = [j for j in range(Bs.shape[2]) if j not in cols]
    if others and not np.allclose(Bs[:, :, others], 0.0, rtol=0, atol=1e-9):
        raise ObserverError(f"{who}: model {model.name!r}: the stator flux derivative depends on other inputs")
    r = float(np.mean(As[:, 0, 0]))
    if not (r > 0.0 and np.allclose(As, r * np.eye(2), rtol=0.0, atol=_CHECK_RTOL * r)):
        raise ObserverError(
            f"{who}: model {model.name!r}: -d(d psi_s/dt)/d i_s is not a constant R_s*I with R_s > 0 "
            f"(got {As[0].tolist()}); the observer needs an isotropic constant stator resistance"
        )
    for x, u in zip(xs, us, strict=True):
        got = np.asarray(rate(*x, *u), dtype=float).ravel()
        v = u[cols]
        i = x[[model.state_names.index(str(s)) for s in i_s]]
        want = v - r * i
        if not np.allclose(
            got, want, rtol=_CHECK_RTOL, atol=_CHECK_RTOL * float(np.max(np.abs(v)) + r * np.max(np.abs(i)))
        ):
            raise ObserverError(
                f"{who}: model {model.name!r}: d psi_s/dt along f is not v_s - R_s i_s (a further term of "
                f"{np.max(np.abs(got - want)):.3g} V at a sample point)"
            )
    names = model.input_names
    return r, (names[cols[0]], names[cols[1]])


def coefficients(model: Model, who: str = "active-flux observer") -> SynchronousCoefficients:
    """The observer's coefficients of ``model``, derived from its equations and declared flux linkages.

    Raises
    ------
    ObserverError
        If ``model.flux`` is not a :class:`~driveobs.flux.SynchronousFlux`, ``psi_sq`` is not ``L_q i_sq``,
        ``psi_sd`` is not affine in the currents, or the stator rows of ``f`` are not
        ``d psi_s/dt = v_s - R_s i_s`` with a constant isotropic ``R_s``.
    """
    if not isinstance(model, Model):
        raise ObserverError(f"{who}: expected a driveobs Model, got {type(model).__name__}")
    roles = model.flux
    if not isinstance(roles, SynchronousFlux):
        kind = "none" if roles is None else type(roles).__name__
        raise ObserverError(
            f"{who}: model {model.name!r} declares no synchronous-machine flux linkages ([flux] kind = "
            f"'synchronous'; it has {kind}); the active-flux observer needs them"
        )
    L_q, L_dd, psi_0, M = _flux_coefficients(model, roles, who)
    R_s, voltages = _resistance(model, roles, who)
    return SynchronousCoefficients(
        R_s=R_s,
        L_q=L_q,
        L_dd=L_dd,
        psi_0=psi_0,
        M=tuple(M),
        stator=roles.stator,
        voltages=voltages,
        rotor=roles.rotor_currents,
    )


@njit(cache=True, error_model="numpy")
def _current_model(theta, i_a, i_b, L_dd, L_q, psi_rotor):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The stator flux (alpha, beta) of the current model in the frame at ``theta``."""
    c = math.cos(theta)
    s = math.sin(theta)
    psi_d = L_dd * (c * i_a + s * i_b) + psi_rotor
    psi_q = L_q * (-s * i_a + c * i_b)
    return c * psi_d - s * psi_q, s * psi_d + c * psi_q


@njit(cache=True, error_model="numpy")
def active_flux_step(mem, par, Ts, y, u_prev):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """One sample of the active-flux observer and its PLL (see the module docstring for mem and par)."""
    i_a = y[0]
    i_b = y[1]
    L_dd = par[_P_LDD]
    L_q = par[_P_LQ]
    psi_rotor = par[_P_PSI0]
    for j in range(int(par[_P_NR])):
        psi_rotor += par[_P_M + j] * y[2 + j]
    if mem[_M_COUNT] == 0.0:  # the first sample: the current model at the initial angle
        theta = mem[0]
        cm_a, cm_b = _current_model(theta, i_a, i_b, L_dd, L_q, psi_rotor)
        mem[2] = cm_a
        mem[3] = cm_b
    else:
        theta = mem[0] + Ts * mem[_M_PI]
        theta = wrap_pi(theta)
        cm_a, cm_b = _current_model(theta, i_a, i_b, L_dd, L_q, psi_rotor)
        R_s = par[_P_RS]
        wc = Ts * par[_P_WC]
        # v - R_s i over the sample (trapezoidal current), the drift correction implicit (stable for any wc)
        e_a = u_prev[0] - R_s * 0.5 * (i_a + mem[_M_IA])
        e_b = u_prev[1] - R_s * 0.5 * (i_b + mem[_M_IB])
        mem[2] = (mem[2] + Ts * e_a + wc * cm_a) / (1.0 + wc)
        mem[3] = (mem[3] + Ts * e_b + wc * cm_b) / (1.0 + wc)
    pa = mem[2] - L_q * i_a
    pb = mem[3] - L_q * i_b
    mag = math.sqrt(pa * pa + pb * pb)
    mem[4] = mag
    mem[5] = math.atan2(pb, pa)
    err = 0.0
    if mag > PSI_A_MIN:  # sin(theta_a - theta): the cross product of the unit vectors
        err = (pb * math.cos(theta) - pa * math.sin(theta)) / mag
    mem[1] += Ts * par[_P_KI] * err
    mem[_M_PI] = mem[1] + par[_P_KP] * err
    mem[0] = theta
    mem[_M_IA] = i_a
    mem[_M_IB] = i_b
    mem[_M_COUNT] += 1.0


def build_active_flux(model: Model, config: ActiveFluxConfig, Ts: float) -> ObserverStep:
    """The active-flux observer with a PLL (Boldea, Paicu and Andreescu 2008) on a synchronous machine model.

    Parameters
    ----------
    model
        The observer's model; ``model.flux`` a :class:`~driveobs.flux.SynchronousFlux` (PMSM, IPMSM, SyRM,
        WRSM, HESM) with ``psi_sq = L_q i_sq`` and an affine ``psi_sd``. Its parameter values are the
        observer's (a detuned model is a mismatch).
    config
        The tuning (:class:`ActiveFluxConfig`).
    Ts
        The control sample time, s.

    Returns
    -------
    ObserverStep
        ``par = [R_s, L_q, L_dd, psi_0, omega_c, k_p, k_i, n_r, M_1..M_nr]``; the measurements are the
        stator currents then the rotor currents, the inputs the stator voltages (found from the model).

    Raises
    ------
    ObserverError
        If the config or ``Ts`` is not usable, or the model is outside the observer's family (see
        :func:`coefficients`).
    """
    if not isinstance(config, ActiveFluxConfig):
        raise ObserverError(f"active-flux observer: expected an ActiveFluxConfig, got {type(config).__name__}")
    who = f"active-flux observer {config.label!r}"
    ts = sample_time(Ts, who)
    if config.pll_bandwidth * ts > PLL_TS_MAX:
        raise ObserverError(
            f"{who}: ActiveFluxConfig.pll_bandwidth = {config.pll_bandwidth:.6g} rad/s is too fast for Ts = "
            f"{ts:.6g} s (pll_bandwidth * Ts must be at most {PLL_TS_MAX})"
        )
    co = coefficients(model, who)
    w = config.pll_bandwidth
    gains = [config.drift_bandwidth, 2.0 * config.pll_damping * w, w * w]
    par = np.array([co.R_s, co.L_q, co.L_dd, co.psi_0, *gains, len(co.M), *co.M])
    mem0 = np.zeros(_M_COUNT + 1)
    mem0[0] = wrap_pi(config.theta0)
    mem0[1] = config.omega0
    mem0[_M_PI] = config.omega0
    return ObserverStep(
        name=config.label,
        step=active_flux_step,
        par=par,
        mem0=mem0,
        outputs=_OUTPUTS,
        citation=ACTIVE_FLUX_CITATION,
        measurements=(*co.stator, *co.rotor),
        inputs=co.voltages,
    )
