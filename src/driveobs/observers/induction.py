"""Observers of the induction machine for sensorless drives (issue "Sensorless in the loop").

Every observer here is derived from the user's model: its declared roles (:class:`~driveobs.flux.InductionRoles`:
the stator-current, rotor-flux and speed states) and its equations. With ``x_e = (i_s, psi_r)`` the electrical
states (stationary frame), the model's electrical rows of ``f`` must be linear,
``dx_e/dt = (A_0 + omega A_1) x_e + B u``, and isotropic (every 2x2 block ``a I + b J``), so that they are written
with complex space vectors ``i = i_a + j i_b``, ``psi = psi_a + j psi_b``::

    di/dt   = a11(omega) i + a12(omega) psi + b_i u
    dpsi/dt = a21(omega) i + a22(omega) psi + b_psi u

The coefficients are sympy derivatives of ``model.f`` at the model's (exact) parameter values. From them the
inverse-Gamma equivalent circuit is identified (:func:`induction_coefficients`): ``L_sigma = 1/b_i``,
``alpha = -a22(0)``, ``psi_R = kappa psi_r`` with ``kappa = L_sigma a12(0) / alpha``, ``R_R = kappa a21``,
``R_s = -L_sigma a11 - R_R``, ``L_M = R_R / alpha``; a model without this structure is refused.

The observers (``build_<name>(model, config, Ts) -> ObserverStep``; contract :mod:`.base`):

* :func:`build_current_model`, :func:`build_voltage_model`, :func:`build_flux_blend`: the reduced-order rotor-flux
  observers and their blend of P. L. Jansen and R. D. Lorenz, "A physically insightful approach to the design and
  accuracy assessment of flux observers for field oriented induction machine drives", IEEE Trans. Ind. Appl.
  30(1), 1994. The current model is the model's own rotor-flux rows with the measured currents and a speed. The
  voltage model is found by the scalar ``c`` with ``d(f_psi + c f_i)/d omega = 0`` (:func:`voltage_model_coefficient`):
  ``d(psi_r + c i_s)/dt = f_psi + c f_i`` is then free of the speed.
* :func:`build_mras`: the model-reference adaptive speed estimator of C. Schauder, "Adaptive speed identification
  for vector control of induction motors without rotational transducers", IEEE Trans. Ind. Appl. 28(5), 1992.
* :func:`build_adaptive_observer`: the speed-adaptive full-order observer of H. Kubota, K. Matsuse and T. Nakano,
  "DSP-based speed adaptive flux observer of induction motor", IEEE Trans. Ind. Appl. 29(2), 1993, with Kubota's
  pole-proportional gain or the regeneration-stabilising gain of M. Hinkkanen, "Analysis and design of full-order
  flux observers for sensorless induction motors", IEEE Trans. Ind. Electron. 51(5), 2004 (and M. Hinkkanen and
  J. Luomi, "Stabilization of regenerating-mode operation in sensorless induction motor drives by full-order flux
  observer design", IEEE Trans. Ind. Electron. 51(6), 2004).

Timing (as :func:`driveobs.observers.replay.replay`): call ``k`` receives the currents ``y = i_s(t_k)`` and the
voltage ``u_prev`` held over ``[t_k-1, t_k)``. The first call only initialises (it stores the currents).

Discretisation at ``Ts``: the voltage-model integral is exact for the held voltage and trapezoidal in the current;
the current model is the exact solution of its linear equation for the mean current of the sample; the
full-order observer is forward Euler (one-sample delayed current-error feedback); the PI regulators are forward
Euler. Angles are electrical, wrapped to ``[-pi, pi)``; SI units throughout.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import sympy as sp
from numba import njit

from ..flux import InductionRoles
from ..model import Model
from .base import ObserverError, ObserverStep, sample_time, wrap_pi

__all__ = [
    "ADAPTIVE_CITATION",
    "JANSEN_LORENZ_CITATION",
    "SCHAUDER_CITATION",
    "AdaptiveObserverConfig",
    "CurrentModelConfig",
    "FluxBlendConfig",
    "InductionCoefficients",
    "MRASConfig",
    "VoltageModelConfig",
    "build_adaptive_observer",
    "build_current_model",
    "build_flux_blend",
    "build_mras",
    "build_voltage_model",
    "induction_coefficients",
    "voltage_model_coefficient",
]

JANSEN_LORENZ_CITATION = (
    "P. L. Jansen and R. D. Lorenz, 'A physically insightful approach to the design and accuracy assessment of flux "
    "observers for field oriented induction machine drives', IEEE Trans. Ind. Appl. 30(1), 1994"
)
SCHAUDER_CITATION = (
    "C. Schauder, 'Adaptive speed identification for vector control of induction motors without rotational "
    "transducers', IEEE Trans. Ind. Appl. 28(5), 1992"
)
ADAPTIVE_CITATION = (
    "H. Kubota, K. Matsuse and T. Nakano, 'DSP-based speed adaptive flux observer of induction motor', IEEE Trans. "
    "Ind. Appl. 29(2), 1993"
)
HINKKANEN_CITATION = (
    "M. Hinkkanen, 'Analysis and design of full-order flux observers for sensorless induction motors', IEEE Trans. "
    "Ind. Electron. 51(5), 2004; M. Hinkkanen and J. Luomi, 'Stabilization of regenerating-mode operation in "
    "sensorless induction motor drives by full-order flux observer design', IEEE Trans. Ind. Electron. 51(6), 2004"
)

#: relative tolerance of the structural checks on the identified coefficients
_RTOL = 1e-9
#: size of the common coefficient block at the head of every parameter vector
_NC = 25
_FLUX_OUTPUTS = ("theta_hat", "omega_hat", "psi_ra_hat", "psi_rb_hat")


# ============================================================================================== coefficients
@dataclass(frozen=True)
class InductionCoefficients:
    """The complex space-vector coefficients of an induction machine model and its inverse-Gamma circuit.

    Attributes
    ----------
    model
        The model's name.
    stator, rotor_flux, inputs
        Names of the stator-current states, rotor-flux states and voltage inputs, (alpha, beta).
    a11, a12, a21, a22
        ``(value at omega = 0, derivative with respect to omega)`` of the complex coefficients.
    b_i, b_psi
        Complex input coefficients of the current and flux rows.
    c
        Voltage-model coefficient: ``d(f_psi + c f_i)/d omega = 0``.
    g_i, g_u
        Voltage model ``d(psi_r + c i_s)/dt = g_i i_s + g_u u``.
    R_s, R_R, L_sigma, L_M
        Inverse-Gamma parameters (ohm, ohm, H, H).
    kappa
        ``psi_R = kappa psi_r``: the model's rotor flux scaled to the inverse-Gamma rotor flux.
    q
        Electrical speed per unit of the model's speed state (``Im d a22 / d omega``; 1 for an electrical speed).
    """

    model: str
    stator: tuple[str, str]
    rotor_flux: tuple[str, str]
    inputs: tuple[str, str]
    a11: tuple[complex, complex]
    a12: tuple[complex, complex]
    a21: tuple[complex, complex]
    a22: tuple[complex, complex]
    b_i: complex
    b_psi: complex
    c: float
    g_i: complex
    g_u: complex
    R_s: float
    R_R: float
    L_sigma: float
    L_M: float
    kappa: float
    q: float

    @property
    def alpha(self) -> float:
        """Inverse rotor time constant ``R_R / L_M``, 1/s."""
        return self.R_R / self.L_M

    def vector(self) -> np.ndarray:
        """The common head of every observer's parameter vector (``_NC`` values)."""
        out: list[float] = []
        for pair in (self.a11, self.a12, self.a21, self.a22):
            for z in pair:
                out += [z.real, z.imag]
        for z in (self.b_i, self.b_psi):
            out += [z.real, z.imag]
        out.append(self.c)
        for z in (self.g_i, self.g_u):
            out += [z.real, z.imag]
        return np.array(out, dtype=np.float64)


def _roles(model: Model, who: str) -> InductionRoles:
    if not isinstance(model, Model):
        raise ObserverError(f"{who}: expected a driveobs Model, got {type(model).__name__}")
    roles = model.flux
    if not isinstance(roles, InductionRoles):
        raise ObserverError(
            f"{who}: model {model.name!r} declares no induction-machine roles ([flux] kind = 'induction'): its "
            "stator currents, rotor fluxes and speed cannot be found"
        )
    return roles


def _isotropic(block: sp.Matrix, model: Model, what: str) -> complex:
    """``a + j b`` of a 2x2 block ``[[a, -b], [b, a]]``; refuses another structure."""
    a, mb, b, a2 = (sp.nsimplify(v) if v.is_number else v for v in block)
    if not all(v.is_number for v in (a, mb, b, a2)) or sp.simplify(a - a2) != 0 or sp.simplify(b + mb) != 0:
        raise ObserverError(
            f"model {model.name!r}: the {what} is not isotropic (a rotation-invariant 2x2 block "
            f"[[a, -b], [b, a]] of numbers), got {list(block)}"
        )
    return complex(float(a), float(b))


def _electrical(model: Model, roles: InductionRoles) -> tuple[sp.Matrix, list[sp.Symbol], sp.Symbol, dict]:
    """The electrical rows (currents then fluxes) at the model's exact parameter values, the electrical state
    symbols, the speed symbol and the exact numeric substitution."""
    names = list(model.state_names)
    sub = model.numeric_substitution()
    rows = [names.index(s) for s in (*roles.stator, *roles.rotor_flux)]
    f = sp.Matrix([sp.expand(model.f[r].xreplace(sub)) for r in rows])
    xe = [model.x[r] for r in rows]
    return f, xe, model.x[names.index(roles.speed)], sub


def voltage_model_coefficient(model: Model) -> float:
    """The scalar ``c`` with ``d(f_psi + c f_i)/d omega == 0`` (sympy, at the model's parameter values).

    ``f_i`` and ``f_psi`` are the stator-current and rotor-flux rows of ``model.f`` (found through the declared
    roles), ``omega`` the speed state. Then ``d(psi_r + c i_s)/dt = f_psi + c f_i`` is free of the speed: the
    voltage model.

    Raises
    ------
    ObserverError
        If the model has no induction roles, its flux rows do not depend on the speed, or no constant ``c`` exists.
    """
    return float(_exact_c(model, _roles(model, "voltage model")))


def _exact_c(model: Model, roles: InductionRoles) -> sp.Expr:
    f, _, w, _ = _electrical(model, roles)
    variables = [*model.x, *model.u]
    dpsi, di = f[2:, 0].diff(w), f[:2, 0].diff(w)
    if all(e == 0 for e in dpsi):
        raise ObserverError(f"model {model.name!r}: the rotor-flux equations do not depend on the speed {w}")
    cs = sp.Symbol("c_voltage_model")
    eqs: list[sp.Expr] = []
    for j in range(2):
        e = sp.expand(dpsi[j] + cs * di[j])
        eqs += sp.Poly(e, *variables).coeffs() if e != 0 else []
    sol = sp.solve(eqs, cs, dict=True)
    if len(sol) != 1 or cs not in sol[0] or not sol[0][cs].is_number or sol[0][cs] == 0:
        raise ObserverError(
            f"model {model.name!r}: no constant c makes d(f_psi + c f_i)/d{w} vanish, so no speed-free voltage "
            "model exists"
        )
    return sp.nsimplify(sol[0][cs])


def _voltage_model(model: Model, roles: InductionRoles, pair: tuple[int, int]) -> tuple[float, complex, complex]:
    """``c``, ``g_i``, ``g_u`` of ``d(psi_r + c i_s)/dt = g_i i_s + g_u u``; refuses a flux-dependent one."""
    c = _exact_c(model, roles)
    f, xe, _, _ = _electrical(model, roles)
    g = sp.Matrix([sp.expand(f[2 + j] + c * f[j]) for j in range(2)])
    u = [model.u[k] for k in pair]
    Gi, Gu = g.jacobian(xe[:2]), g.jacobian(u)
    rest = sp.expand(g - Gi * sp.Matrix(xe[:2]) - Gu * sp.Matrix(u))
    if any(e != 0 for e in rest):
        raise ObserverError(
            f"model {model.name!r}: f_psi + c f_i depends on more than the stator currents and voltages: "
            f"{list(rest)}; no voltage model"
        )
    return (
        float(c),
        _isotropic(Gi, model, "voltage-model current term"),
        _isotropic(Gu, model, "voltage-model voltage term"),
    )


def _linear_parts(model: Model, roles: InductionRoles) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix, sp.Symbol]:
    """``A_0``, ``A_1`` (4x4) and ``B`` (4 x inputs) of the electrical rows; refuses a nonlinear structure."""
    f, xe, w, _ = _electrical(model, roles)
    A = f.jacobian(xe)
    B = f.jacobian(list(model.u))
    A1 = A.diff(w)
    A0 = A.xreplace({w: 0})
    rest = sp.expand(f - (A0 + w * A1) * sp.Matrix(xe) - B * model.u)
    if any(e != 0 for e in rest) or any(not v.is_number for v in (*A0, *A1, *B)):
        raise ObserverError(
            f"model {model.name!r}: the stator-current and rotor-flux equations are not of the linear form "
            f"(A_0 + {w} A_1) [i_s, psi_r] + B u with constant A_0, A_1, B"
        )
    return A0, A1, B, w


def _voltage_pair(model: Model, B: sp.Matrix) -> tuple[tuple[int, int], complex, complex]:
    """The two voltage inputs (alpha, beta) and the complex input coefficients of the current and flux rows."""
    used = [k for k in range(B.shape[1]) if any(B[r, k] != 0 for r in range(4))]
    if len(used) != 2:
        raise ObserverError(
            f"model {model.name!r}: the electrical equations must be driven by exactly two (alpha, beta) voltage "
            f"inputs, found {[model.input_names[k] for k in used]}"
        )
    for pair in ((used[0], used[1]), (used[1], used[0])):
        blk = B.extract([0, 1], list(pair))
        if sp.simplify(blk[0, 0] - blk[1, 1]) == 0 and sp.simplify(blk[0, 1] + blk[1, 0]) == 0:
            b_i = _isotropic(blk, model, "voltage coefficient of the stator-current rows")
            b_psi = _isotropic(B.extract([2, 3], list(pair)), model, "voltage coefficient of the rotor-flux rows")
            return pair, b_i, b_psi
    raise ObserverError(f"model {model.name!r}: the voltage inputs do not enter the stator equations isotropically")


def _close(a: complex, b: complex, scale: float) -> bool:
    return abs(a - b) <= _RTOL * max(scale, abs(a), abs(b))


def induction_coefficients(model: Model) -> InductionCoefficients:
    """The complex coefficients, the voltage model and the inverse-Gamma circuit of an induction machine model.

    Raises
    ------
    ObserverError
        Naming the model, if it has no :class:`~driveobs.flux.InductionRoles`, its electrical equations are not
        linear and isotropic in ``(i_s, psi_r)``, the stator currents are not its outputs, or the identified
        circuit is not physical (non-positive resistance or inductance).
    """
    roles = _roles(model, "induction observer")
    outs = [str(e) for e in model.h]
    for s in roles.stator:
        if s not in outs:
            raise ObserverError(f"model {model.name!r}: the stator current {s!r} must be a measured output")
    A0, A1, B, _ = _linear_parts(model, roles)
    pair, b_i, b_psi = _voltage_pair(model, B)
    blocks = {}
    for name, (r, k) in {"a11": (0, 0), "a12": (0, 2), "a21": (2, 0), "a22": (2, 2)}.items():
        blocks[name] = tuple(
            _isotropic(M.extract([r, r + 1], [k, k + 1]), model, f"coefficient {name} of the electrical rows")
            for M in (A0, A1)
        )
    c, g_i, g_u = _voltage_model(model, roles, pair)
    return _identify(model, roles, pair, blocks, b_i, b_psi, c, g_i, g_u)


def _identify(
    model: Model,
    roles: InductionRoles,
    pair: tuple[int, int],
    blocks: dict,
    b_i: complex,
    b_psi: complex,
    c: float,
    g_i: complex,
    g_u: complex,
) -> InductionCoefficients:
    """The inverse-Gamma parameters from the complex coefficients, with the structural checks."""
    (a11, a11w), (a12, a12w), (a21, a21w), (a22, a22w) = (blocks[k] for k in ("a11", "a12", "a21", "a22"))
    who = f"model {model.name!r}"

    def need(ok: bool, what: str) -> None:
        if not ok:
            raise ObserverError(f"{who}: not an induction machine of the inverse-Gamma structure: {what}")

    need(abs(b_psi) == 0.0, "the voltage enters the rotor-flux equations")
    need(abs(b_i.imag) <= _RTOL * abs(b_i) and b_i.real > 0, f"the voltage coefficient 1/L_sigma = {b_i} is not >0")
    need(abs(a22w.real) <= _RTOL * abs(a22w) and a22w.imag > 0, f"d a22/d omega = {a22w} is not j q with q > 0")
    need(abs(a22.imag) <= _RTOL * abs(a22) and a22.real < 0, f"a22(0) = {a22} is not -alpha with alpha > 0")
    need(a11w == 0 and a21w == 0, "the speed enters the stator-current or the i_s-to-flux coefficient")
    L_sigma, q, alpha = 1.0 / b_i.real, a22w.imag, -a22.real
    kappa = (L_sigma * a12 / alpha).real
    need(kappa > 0 and _close(L_sigma * a12 / alpha, kappa, kappa), f"a12(0) = {a12} is not kappa alpha / L_sigma")
    need(_close(a12w, -1j * q * kappa / L_sigma, abs(a12w)), f"d a12/d omega = {a12w} is not -j q kappa / L_sigma")
    R_R = (a21 * kappa).real
    need(R_R > 0 and _close(a21 * kappa, R_R, R_R), f"a21 = {a21} is not R_R / kappa with R_R > 0")
    R_s = (-L_sigma * a11).real - R_R
    need(R_s > 0 and abs(a11.imag) <= _RTOL * abs(a11), f"a11 = {a11} gives R_s = {R_s} (not > 0)")
    need(_close(c, L_sigma / kappa, c), f"the voltage-model coefficient c = {c} is not L_sigma / kappa")
    names = model.input_names
    return InductionCoefficients(
        model.name,
        roles.stator,
        roles.rotor_flux,
        (names[pair[0]], names[pair[1]]),
        (a11, a11w),
        (a12, a12w),
        (a21, a21w),
        (a22, a22w),
        b_i,
        b_psi,
        c,
        g_i,
        g_u,
        R_s,
        R_R,
        L_sigma,
        R_R / alpha,
        kappa,
        q,
    )


# ============================================================================================== configs
def _positive(value: float, field: str, cls: str, allow_zero: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        need = "a non-negative" if allow_zero else "a positive"
        raise ObserverError(f"{cls}.{field} must be {need} finite number, got {value!r}")


def _finite(value: float, field: str, cls: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ObserverError(f"{cls}.{field} must be a finite number, got {value!r}")


@dataclass(frozen=True)
class CurrentModelConfig:
    """The current model (rotor-flux rows with the measured currents) at a given speed.

    Attributes
    ----------
    speed
        The speed fed to the current model, in the unit of the model's speed state (rad/s, electrical): a
        sensorless drive takes it from another estimator; standalone it is given.
    psi0
        Initial rotor flux (alpha, beta), Wb.
    """

    speed: float
    psi0: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        _finite(self.speed, "speed", "CurrentModelConfig")
        _pair(self.psi0, "psi0", "CurrentModelConfig")


@dataclass(frozen=True)
class VoltageModelConfig:
    """The voltage model with a low-pass drift correction and its speed estimate.

    Attributes
    ----------
    omega_c
        Corner of the low-pass filter that replaces the pure integrator, rad/s (``1/(s + omega_c)``; 0: pure
        integrator, which drifts with any offset).
    speed_bandwidth
        Bandwidth of the first-order filter of the speed estimate (flux frequency minus slip), rad/s.
    """

    omega_c: float = 1.0
    speed_bandwidth: float = 100.0

    def __post_init__(self) -> None:
        _positive(self.omega_c, "omega_c", "VoltageModelConfig", allow_zero=True)
        _positive(self.speed_bandwidth, "speed_bandwidth", "VoltageModelConfig")


@dataclass(frozen=True)
class FluxBlendConfig:
    """The Jansen-Lorenz blend: the voltage model corrected towards the current model by a PI.

    ``k_p = 2 zeta omega_x``, ``k_i = omega_x^2``: below the crossover ``omega_x`` the estimate follows the current
    model, above it the voltage model.

    Attributes
    ----------
    crossover
        Crossover bandwidth ``omega_x``, rad/s.
    damping
        ``zeta`` of the correction loop.
    speed
        The current model's speed (rad/s, electrical); None: sensorless, the blend's own speed estimate (flux
        frequency minus slip).
    speed_bandwidth
        Bandwidth of the speed estimate's filter, rad/s.
    """

    crossover: float = 10.0
    damping: float = 1.0
    speed: float | None = None
    speed_bandwidth: float = 100.0

    def __post_init__(self) -> None:
        _positive(self.crossover, "crossover", "FluxBlendConfig")
        _positive(self.damping, "damping", "FluxBlendConfig")
        _positive(self.speed_bandwidth, "speed_bandwidth", "FluxBlendConfig")
        if self.speed is not None:
            _finite(self.speed, "speed", "FluxBlendConfig")


@dataclass(frozen=True)
class MRASConfig:
    """Schauder's MRAS: reference = voltage model, adjustable = current model at ``omega_hat``.

    The error ``epsilon = Im(psi_v conj(psi_i)) / (|psi_v| |psi_i|)`` (the sine of the angle between the two
    fluxes, both through the same filter ``1/(s + omega_c)``) drives ``omega_hat = k_p eps + k_i int eps``.

    Attributes
    ----------
    kp, ki
        PI gains, rad/s and rad/s^2 per unit of ``epsilon``.
    omega_c
        Corner of the low-pass filter of both models, rad/s.
    omega0
        Initial speed estimate, rad/s.
    """

    kp: float = 200.0
    ki: float = 2.0e4
    omega_c: float = 2.0
    omega0: float = 0.0

    def __post_init__(self) -> None:
        _positive(self.kp, "kp", "MRASConfig", allow_zero=True)
        _positive(self.ki, "ki", "MRASConfig")
        _positive(self.omega_c, "omega_c", "MRASConfig")
        _finite(self.omega0, "omega0", "MRASConfig")


@dataclass(frozen=True)
class AdaptiveObserverConfig:
    """The speed-adaptive full-order observer.

    Adaptation: ``omega_hat = k_p eps + k_i int eps`` with the current error ``e = i_s - i_s_hat`` and
    ``eps = (R_s + R_R) (e x psi_R_hat) / |psi_R_hat|^2`` (``e x psi = e_a psi_b - e_b psi_a``; the scale makes
    ``eps`` about the speed error in steady state, so the gains are machine-independent).

    Attributes
    ----------
    kp, ki
        Adaptation PI gains (1 and 1/s).
    gain
        ``"kubota"``: the observer poles ``k`` times the machine's (Kubota et al.); ``"hinkkanen"``: in the
        inverse-Gamma (stator flux, rotor flux) form ``k_s = lambda (1 + j sign(omega_hat))``, ``k_r = -k_s``,
        which keeps regeneration stable (Hinkkanen 2004); ``"zero"``: no current feedback.
    kubota_k
        Pole ratio ``k >= 1`` of the Kubota gain.
    hinkkanen_lambda
        ``lambda`` of the Hinkkanen gain as a fraction of ``R_s + R_R`` of the model.
    omega0
        Initial speed estimate, rad/s.
    psi0
        Initial rotor-flux estimate (alpha, beta), Wb.
    """

    kp: float = 10.0
    ki: float = 1000.0
    gain: Literal["kubota", "hinkkanen", "zero"] = "hinkkanen"
    kubota_k: float = 1.5
    hinkkanen_lambda: float = 0.25
    omega0: float = 0.0
    psi0: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        cls = "AdaptiveObserverConfig"
        _positive(self.kp, "kp", cls, allow_zero=True)
        _positive(self.ki, "ki", cls)
        if self.gain not in ("kubota", "hinkkanen", "zero"):
            raise ObserverError(f"{cls}.gain must be 'kubota', 'hinkkanen' or 'zero', got {self.gain!r}")
        _positive(self.kubota_k, "kubota_k", cls)
        if self.kubota_k < 1:
            raise ObserverError(f"{cls}.kubota_k must be >= 1 (observer poles faster than the machine's)")
        _positive(self.hinkkanen_lambda, "hinkkanen_lambda", cls)
        _finite(self.omega0, "omega0", cls)
        _pair(self.psi0, "psi0", cls)


def _pair(value: tuple[float, float], field: str, cls: str) -> None:
    if not isinstance(value, tuple) or len(value) != 2:
        raise ObserverError(f"{cls}.{field} must be a pair (alpha, beta) of numbers, got {value!r}")
    for v in value:
        _finite(v, field, cls)


def _config(config: object, cls: type, who: str) -> None:
    if not isinstance(config, cls):
        raise ObserverError(f"{who}: expected a {cls.__name__}, got {type(config).__name__}")


def _step_data(model: Model, who: str, Ts: float) -> tuple[InductionCoefficients, float]:
    ts = sample_time(Ts, who)
    _roles(model, who)
    return induction_coefficients(model), ts


def _angle(psi: tuple[float, float]) -> float:
    return math.atan2(psi[1], psi[0]) if (psi[0] or psi[1]) else 0.0


def _observer(
    name: str, step: object, co: InductionCoefficients, extra: list[float], mem0: np.ndarray, outputs: tuple, cite: str
) -> ObserverStep:
    par = np.concatenate([co.vector(), np.array(extra, dtype=np.float64)])
    return ObserverStep(name, step, par, mem0, outputs, cite, measurements=co.stator, inputs=co.inputs)


# ============================================================================================== kernels
@njit(cache=True, error_model="numpy")
def _cpar(par, k):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    return par[k] + 1j * par[k + 1]


@njit(cache=True, error_model="numpy")
def _current_model(par, psi, i_m, w, Ts):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Exact step of ``dpsi/dt = a21(w) i + a22(w) psi`` for the current ``i_m`` held over the sample."""
    a21 = _cpar(par, 8) + w * _cpar(par, 10)
    a22 = _cpar(par, 12) + w * _cpar(par, 14)
    phi = np.exp(a22 * Ts)
    return phi * psi + a21 * (phi - 1.0) / a22 * i_m


@njit(cache=True, error_model="numpy")
def _voltage_increment(par, i_prev, i_now, u, Ts):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Increment of the voltage-model flux over the sample: ``Ts (g_i i_mean + g_u u) - c (i_now - i_prev)``."""
    return Ts * (_cpar(par, 21) * 0.5 * (i_prev + i_now) + _cpar(par, 23) * u) - par[20] * (i_now - i_prev)


@njit(cache=True, error_model="numpy")
def _raw_speed(par, psi_old, psi_new, i_m, Ts):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Speed from the flux rotation minus the model's slip: ``Im(dpsi/psi) = Im(a21 i/psi) + Im(a22(w))``."""
    rot = psi_new * np.conj(psi_old)
    psi_m = 0.5 * (psi_old + psi_new)
    if rot == 0.0 or psi_m == 0.0:
        return False, 0.0
    w_psi = math.atan2(rot.imag, rot.real) / Ts
    slip = (_cpar(par, 8) * i_m / psi_m).imag + par[13]
    return True, (w_psi - slip) / par[15]


@njit(cache=True, error_model="numpy")
def _first_call(mem, y, k_count, k_i):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Store the currents at the first call; True if this was the first call."""
    first = mem[k_count] == 0.0
    mem[k_count] += 1.0
    if first:
        mem[k_i] = y[0]
        mem[k_i + 1] = y[1]
    return first


@njit(cache=True, error_model="numpy")
def _set_flux(mem, psi, w):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    mem[2] = psi.real
    mem[3] = psi.imag
    if psi != 0.0:
        mem[0] = wrap_pi(math.atan2(psi.imag, psi.real))
    mem[1] = w


# memory of the reduced-order observers: 0 theta, 1 omega, 2-3 psi (output), 4-5 psi_v / psi_i, 6-7 PI integral,
# 8-9 previous current, 10 calls
@njit(cache=True, error_model="numpy")
def current_model_step(mem, par, Ts, y, u_prev):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """The current model at the given speed ``par[_NC]`` (Jansen and Lorenz 1994)."""
    if _first_call(mem, y, 10, 8):
        return
    i_prev = mem[8] + 1j * mem[9]
    i_now = y[0] + 1j * y[1]
    psi = _current_model(par, mem[2] + 1j * mem[3], 0.5 * (i_prev + i_now), par[25], Ts)
    _set_flux(mem, psi, par[25])
    mem[8] = y[0]
    mem[9] = y[1]


@njit(cache=True, error_model="numpy")
def voltage_model_step(mem, par, Ts, y, u_prev):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """The voltage model with the low-pass drift correction ``par[_NC]`` and its speed estimate."""
    if _first_call(mem, y, 10, 8):
        return
    i_prev = mem[8] + 1j * mem[9]
    i_now = y[0] + 1j * y[1]
    u = u_prev[0] + 1j * u_prev[1]
    old = mem[2] + 1j * mem[3]
    psi = math.exp(-par[25] * Ts) * old + _voltage_increment(par, i_prev, i_now, u, Ts)
    ok, w = _raw_speed(par, old, psi, 0.5 * (i_prev + i_now), Ts)
    w_hat = mem[1] + (1.0 - math.exp(-par[26] * Ts)) * (w - mem[1]) if ok else mem[1]
    _set_flux(mem, psi, w_hat)
    mem[8] = y[0]
    mem[9] = y[1]


@njit(cache=True, error_model="numpy")
def flux_blend_step(mem, par, Ts, y, u_prev):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Jansen-Lorenz: voltage model + PI(current model - estimate); par: kp, ki, given-speed flag, speed, band."""
    if _first_call(mem, y, 10, 8):
        return
    i_prev = mem[8] + 1j * mem[9]
    i_now = y[0] + 1j * y[1]
    i_m = 0.5 * (i_prev + i_now)
    u = u_prev[0] + 1j * u_prev[1]
    w_cm = par[28] if par[27] != 0.0 else mem[1]
    psi_i = _current_model(par, mem[4] + 1j * mem[5], i_m, w_cm, Ts)
    old = mem[2] + 1j * mem[3]
    z = mem[6] + 1j * mem[7]
    err = psi_i - old
    psi = old + _voltage_increment(par, i_prev, i_now, u, Ts) + Ts * (par[25] * err + z)
    z = z + Ts * par[26] * err
    if par[27] != 0.0:
        w_hat = par[28]
    else:
        ok, w = _raw_speed(par, old, psi, i_m, Ts)
        w_hat = mem[1] + (1.0 - math.exp(-par[29] * Ts)) * (w - mem[1]) if ok else mem[1]
    _set_flux(mem, psi, w_hat)
    mem[4] = psi_i.real
    mem[5] = psi_i.imag
    mem[6] = z.real
    mem[7] = z.imag
    mem[8] = y[0]
    mem[9] = y[1]


# memory of the MRAS: 0 theta, 1 omega, 2-3 psi_i (current model, output), 4-5 psi_v (filtered voltage model),
# 6-7 psi_i filtered, 8 integral, 9-10 previous current, 11 calls
@njit(cache=True, error_model="numpy")
def mras_step(mem, par, Ts, y, u_prev):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Schauder's MRAS; par after the coefficients: omega_c, kp, ki."""
    if _first_call(mem, y, 11, 9):
        return
    i_prev = mem[9] + 1j * mem[10]
    i_now = y[0] + 1j * y[1]
    u = u_prev[0] + 1j * u_prev[1]
    decay = math.exp(-par[25] * Ts)
    psi_v = decay * (mem[4] + 1j * mem[5]) + _voltage_increment(par, i_prev, i_now, u, Ts)
    old = mem[2] + 1j * mem[3]
    psi_i = _current_model(par, old, 0.5 * (i_prev + i_now), mem[1], Ts)
    psi_f = decay * (mem[6] + 1j * mem[7]) + (psi_i - old)
    den = abs(psi_v) * abs(psi_f)
    eps = (psi_v * np.conj(psi_f)).imag / den if den > 0.0 else 0.0
    mem[8] += Ts * par[27] * eps
    _set_flux(mem, psi_i, mem[8] + par[26] * eps)
    mem[4] = psi_v.real
    mem[5] = psi_v.imag
    mem[6] = psi_f.real
    mem[7] = psi_f.imag
    mem[9] = y[0]
    mem[10] = y[1]


@njit(cache=True, error_model="numpy")
def _gain(par, w):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Current-error feedback gains (to the current row, to the flux row) at the speed estimate ``w``."""
    mode = par[27]
    if mode == 0.0:
        return 0.0 + 0.0j, 0.0 + 0.0j
    if mode == 2.0:  # Hinkkanen: k_s = lambda (1 + j sign w), k_r = -k_s in the (psi_s, psi_R) form
        k_s = par[29] * (1.0 + 1j * (1.0 if w >= 0.0 else -1.0))
        return 2.0 * k_s / par[30], -k_s / par[31]
    a11 = _cpar(par, 0) + w * _cpar(par, 2)
    a12 = _cpar(par, 4) + w * _cpar(par, 6)
    a21 = _cpar(par, 8) + w * _cpar(par, 10)
    a22 = _cpar(par, 12) + w * _cpar(par, 14)
    k = par[28]
    g1 = (1.0 - k) * (a11 + a22)
    g2 = (k * k * (a11 * a22 - a12 * a21) - (a11 - g1) * a22 + a12 * a21) / a12
    return g1, g2


@njit(cache=True, error_model="numpy")
def _expm2(m11, m12, m21, m22):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """``exp(M)`` and ``phi1(M) = M^-1 (exp(M) - I)`` of a complex 2x2 matrix (closed form; series near
    ``delta = 0``)."""
    tau = 0.5 * (m11 + m22)
    det = m11 * m22 - m12 * m21
    delta = cmath.sqrt(tau * tau - det)
    et = cmath.exp(tau)
    if abs(delta) > 1e-6:
        ch, sh = cmath.cosh(delta), cmath.sinh(delta) / delta
    else:
        ch, sh = 1.0 + 0.5 * delta * delta, 1.0 + delta * delta / 6.0
    e11 = et * (ch + sh * (m11 - tau))
    e12 = et * sh * m12
    e21 = et * sh * m21
    e22 = et * (ch + sh * (m22 - tau))
    # M^-1 (E - I) = adj(M) (E - I) / det
    p11 = (m22 * (e11 - 1.0) - m12 * e21) / det
    p12 = (m22 * e12 - m12 * (e22 - 1.0)) / det
    p21 = (-m21 * (e11 - 1.0) + m11 * e21) / det
    p22 = (-m21 * e12 + m11 * (e22 - 1.0)) / det
    return e11, e12, e21, e22, p11, p12, p21, p22


# memory of the adaptive observer: 0 theta, 1 omega, 2-3 psi_hat, 4-5 i_hat, 6-7 current error, 8 integral, 9 calls
@njit(cache=True, error_model="numpy")
def adaptive_observer_step(mem, par, Ts, y, u_prev):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Speed-adaptive full-order observer; par after the coefficients: kp, ki, gain mode, k, lambda, L_sigma,
    kappa, R_s + R_R."""
    i_now = y[0] + 1j * y[1]
    psi = mem[2] + 1j * mem[3]
    w = mem[1]
    if mem[9] == 0.0:
        i_hat = i_now
    else:
        i_hat = mem[4] + 1j * mem[5]
        e = mem[6] + 1j * mem[7]
        u = u_prev[0] + 1j * u_prev[1]
        g1, g2 = _gain(par, w)
        a11 = _cpar(par, 0) + w * _cpar(par, 2)
        a12 = _cpar(par, 4) + w * _cpar(par, 6)
        a21 = _cpar(par, 8) + w * _cpar(par, 10)
        a22 = _cpar(par, 12) + w * _cpar(par, 14)
        e11, e12, e21, e22, p11, p12, p21, p22 = _expm2(a11 * Ts, a12 * Ts, a21 * Ts, a22 * Ts)
        f1 = _cpar(par, 16) * u + g1 * e
        f2 = _cpar(par, 18) * u + g2 * e
        i_new = e11 * i_hat + e12 * psi + Ts * (p11 * f1 + p12 * f2)
        psi = e21 * i_hat + e22 * psi + Ts * (p21 * f1 + p22 * f2)
        i_hat = i_new
    mem[9] += 1.0
    e = i_now - i_hat
    n2 = (psi * np.conj(psi)).real
    eps = par[32] * (e.real * psi.imag - e.imag * psi.real) / (par[31] * n2) if n2 > 0.0 else 0.0
    mem[8] += Ts * par[26] * eps
    _set_flux(mem, psi, mem[8] + par[25] * eps)
    mem[4] = i_hat.real
    mem[5] = i_hat.imag
    mem[6] = e.real
    mem[7] = e.imag


# ============================================================================================== builders
def build_current_model(model: Model, config: CurrentModelConfig, Ts: float) -> ObserverStep:
    """The current model: the model's rotor-flux rows with the measured currents at a given speed.

    Jansen and Lorenz (1994), the "current model" flux observer; exact discretisation (see the module docstring).
    Outputs ``theta_hat``, ``omega_hat`` (the given speed), ``psi_ra_hat``, ``psi_rb_hat``.
    """
    who = "current model"
    _config(config, CurrentModelConfig, who)
    co, _ = _step_data(model, who, Ts)
    mem0 = np.zeros(11)
    mem0[0], mem0[1], mem0[2], mem0[3] = _angle(config.psi0), config.speed, *config.psi0
    return _observer(
        "current_model", current_model_step, co, [config.speed], mem0, _FLUX_OUTPUTS, JANSEN_LORENZ_CITATION
    )


def build_voltage_model(model: Model, config: VoltageModelConfig, Ts: float) -> ObserverStep:
    """The voltage model ``psi_r = (1/(s + omega_c)) [f_psi + c f_i] - c i_s`` (speed-free), and its speed estimate.

    Jansen and Lorenz (1994), the "voltage model"; ``c`` from :func:`voltage_model_coefficient`. The speed estimate
    is the flux's rotation speed minus the model's slip (``Im(a21 i_s / psi_r)``), low-pass filtered.
    """
    who = "voltage model"
    _config(config, VoltageModelConfig, who)
    co, _ = _step_data(model, who, Ts)
    return _observer(
        "voltage_model",
        voltage_model_step,
        co,
        [config.omega_c, config.speed_bandwidth],
        np.zeros(11),
        _FLUX_OUTPUTS,
        JANSEN_LORENZ_CITATION,
    )


def build_flux_blend(model: Model, config: FluxBlendConfig, Ts: float) -> ObserverStep:
    """The Jansen-Lorenz flux observer: the voltage model corrected towards the current model by a PI.

    ``dpsi/dt = [voltage model] + k_p (psi_i - psi) + k_i int (psi_i - psi)``, ``k_p = 2 zeta omega_x``,
    ``k_i = omega_x^2`` (Jansen and Lorenz 1994). The current model ``psi_i`` runs at ``config.speed`` or, if None,
    at the blend's own speed estimate.
    """
    who = "flux blend"
    _config(config, FluxBlendConfig, who)
    co, _ = _step_data(model, who, Ts)
    given = config.speed is not None
    w0 = float(config.speed) if config.speed is not None else 0.0
    extra = [2.0 * config.damping * config.crossover, config.crossover**2, float(given), w0, config.speed_bandwidth]
    mem0 = np.zeros(11)
    mem0[1] = w0
    return _observer("flux_blend", flux_blend_step, co, extra, mem0, _FLUX_OUTPUTS, JANSEN_LORENZ_CITATION)


def build_mras(model: Model, config: MRASConfig, Ts: float) -> ObserverStep:
    """Schauder's MRAS speed estimator (1992).

    Reference model: the voltage model; adjustable model: the current model at ``omega_hat``; both through the
    same filter ``1/(s + omega_c)``; ``omega_hat = PI(Im(psi_v conj psi_i) / (|psi_v| |psi_i|))``. The exposed flux
    (and ``theta_hat``) is the adjustable model's unfiltered flux.
    """
    who = "MRAS"
    _config(config, MRASConfig, who)
    co, _ = _step_data(model, who, Ts)
    mem0 = np.zeros(12)
    mem0[1] = mem0[8] = config.omega0
    return _observer(
        "mras", mras_step, co, [config.omega_c, config.kp, config.ki], mem0, _FLUX_OUTPUTS, SCHAUDER_CITATION
    )


def build_adaptive_observer(model: Model, config: AdaptiveObserverConfig, Ts: float) -> ObserverStep:
    """The speed-adaptive full-order observer of Kubota, Matsuse and Nakano (1993).

    ``d[i_hat, psi_hat]/dt = A(omega_hat) [i_hat, psi_hat] + B u + G e``, ``e = i_s - i_hat``, with Kubota's
    pole-proportional gain or Hinkkanen's (2004) regeneration-stabilising gain (:class:`AdaptiveObserverConfig`);
    forward Euler. Outputs ``theta_hat``, ``omega_hat``, ``psi_ra_hat``, ``psi_rb_hat``, ``i_sa_hat``, ``i_sb_hat``.
    """
    who = "adaptive observer"
    _config(config, AdaptiveObserverConfig, who)
    co, _ = _step_data(model, who, Ts)
    mode = {"zero": 0.0, "kubota": 1.0, "hinkkanen": 2.0}[config.gain]
    lam = config.hinkkanen_lambda * (co.R_s + co.R_R)
    extra = [config.kp, config.ki, mode, config.kubota_k, lam, co.L_sigma, co.kappa, co.R_s + co.R_R]
    mem0 = np.zeros(10)
    mem0[0], mem0[1], mem0[2], mem0[3] = _angle(config.psi0), config.omega0, *config.psi0
    mem0[8] = config.omega0
    outputs = (*_FLUX_OUTPUTS, "i_sa_hat", "i_sb_hat")
    cite = ADAPTIVE_CITATION + ("; gain: " + HINKKANEN_CITATION if config.gain == "hinkkanen" else "")
    return _observer(f"adaptive_{config.gain}", adaptive_observer_step, co, extra, mem0, outputs, cite)
