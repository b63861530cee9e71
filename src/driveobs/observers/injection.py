"""High-frequency injection with demodulation: the angle of a salient synchronous machine at standstill.

At zero speed the back-EMF vanishes and a synchronous machine without injection is not observable (paper,
section 3.4: the observability vector vanishes with the speed unless a signal excites the saliency). A
voltage injected in the *estimated* d axis at a frequency far above the fundamental makes the machine's
magnetic saliency show in the current: with the angle error ``delta = theta - theta_hat`` the
high-frequency current in the estimated q axis is proportional to ``(1/L_dh - 1/L_qh)/2 * sin(2 delta)``,
where ``L_dh``, ``L_qh`` are the machine's high-frequency (incremental) inductances. Demodulated, it is an
angle error signal that a PLL drives to zero.

Two injections (:class:`InjectionConfig`, ``kind``):

- ``"pulsating"``: ``v_dh = V cos(omega_h t)`` in the estimated d axis; the estimated-q current is
  demodulated with ``sin(omega_h t)`` (the sampled, zero-order-held response, phase-corrected by half a
  sample) and low-pass filtered. M. J. Corley and R. D. Lorenz, "Rotor position and velocity estimation for
  a salient-pole permanent magnet synchronous machine at standstill and high speeds", IEEE Trans. Ind.
  Appl. 34(4), 1998; J.-H. Jang, S.-K. Sul, J.-I. Ha, K. Ide, M. Sawamura, "Sensorless drive of
  surface-mounted permanent-magnet motor by high-frequency signal injection based on magnetic saliency",
  IEEE Trans. Ind. Appl. 39(4), 2003. The fundamental currents for the current loop are the measured
  ones with the injection's frequency notched out in the estimated frame.
- ``"square"``: ``v_dh = +-V`` alternating every sample (half the sampling frequency), the error signal
  from the difference of two consecutive current increments, the fundamental current from the mean of two
  consecutive samples: Y.-D. Yoon, S.-K. Sul, S. Morimoto, K. Ide, "High-bandwidth sensorless algorithm for
  AC machines based on square-wave-type voltage injection", IEEE Trans. Ind. Appl. 47(3), 2011 (the
  injection of motulator's ``SignalInjectionControl``).

Both feed the normalised error ``epsilon = sin(2 delta)/2`` (``~ delta`` near zero) to a type-2 PLL,
``omega_hat = 2 zeta w_p epsilon + w_p^2 int(epsilon)``, ``theta_hat += Ts omega_hat`` (``w_p`` the PLL's
bandwidth, ``zeta`` its damping, 1 by default). The saliency's period is ``pi``: the estimate converges to
``theta`` or to ``theta + pi``, whichever the initial estimate is nearer to (no magnet-polarity detection).

The high-frequency inductances are derived from the model's declared flux linkages
(:class:`~driveobs.flux.SynchronousFlux`): the Jacobian of ``(psi_sd, psi_sq, psi_<rotor circuits>)`` with
respect to ``(i_sd, i_sq, rotor currents)`` at zero current, with the rotor circuits' flux held (the Schur
complement: at the injection frequency a rotor circuit behaves as a short circuit), never read from named
parameters. A machine without saliency (``L_dh = L_qh``: the SPMSM) is refused: its high-frequency response
carries no angle.

The observer follows the contract of :mod:`.base`; ``mem[injection_at : +2]`` is the alpha-beta injection
voltage for the coming sample, ``mem[currents_at : +2]`` the fundamental currents for the current loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import sympy as sp
from numba import njit
from numpy.typing import NDArray

from ..flux import ROTOR_FRAME_CURRENTS, SynchronousFlux, rotor_frame_symbol
from ..model import Model
from .base import ObserverError, ObserverStep, sample_time, wrap_pi

__all__ = ["InjectionConfig", "build_injection", "hf_inductances"]

FloatArray = NDArray[np.float64]
Kind = Literal["pulsating", "square"]

CITATION = (
    "M. J. Corley and R. D. Lorenz, IEEE Trans. Ind. Appl. 34(4), 1998 (pulsating injection); Y.-D. Yoon, "
    "S.-K. Sul, S. Morimoto, K. Ide, 'High-bandwidth sensorless algorithm for AC machines based on "
    "square-wave-type voltage injection', IEEE Trans. Ind. Appl. 47(3), 2011"
)

# memory layout
M_EPS, M_INJ, M_CUR, M_K, M_PLL, M_LPF, M_PREV, M_DPREV, M_NOTCH = 2, 3, 5, 7, 8, 9, 10, 12, 14
MEM_SIZE = M_NOTCH + 8
# parameter layout
P_V, P_PHASE, P_DEMOD, P_KP, P_KI, P_ALPHA, P_KIND, P_NOTCH, P_SQUARE = 0, 1, 2, 3, 4, 5, 6, 7, 12
PAR_SIZE = P_SQUARE + 1


@dataclass(frozen=True)
class InjectionConfig:
    """Tuning of the high-frequency injection estimator.

    Attributes
    ----------
    amplitude
        Injected voltage amplitude ``V``, V (> 0).
    kind
        ``"pulsating"`` (sinusoid in the estimated d axis) or ``"square"`` (+-V every sample).
    frequency
        Injection frequency of ``"pulsating"``, Hz; at most a quarter of the sampling frequency (four
        samples per period). Ignored by ``"square"`` (half the sampling frequency).
    pll_bandwidth
        The PLL's bandwidth ``w_p``, rad/s (> 0).
    pll_damping
        Damping ``zeta`` of the PLL's characteristic polynomial ``s^2 + 2 zeta w_p s + w_p^2`` (> 0; 1:
        critically damped; motulator's signal-injection PLL has 0.5).
    demodulation_bandwidth
        Bandwidth of the low-pass filter after the demodulation of ``"pulsating"``, rad/s; ``None``: four
        times the PLL's.
    theta0, omega0
        Initial angle (rad, electrical) and speed (rad/s) estimates.
    label
        The observer's name.
    """

    amplitude: float
    kind: Kind = "pulsating"
    frequency: float = 500.0
    pll_bandwidth: float = 2 * math.pi * 10.0
    pll_damping: float = 1.0
    demodulation_bandwidth: float | None = None
    theta0: float = 0.0
    omega0: float = 0.0
    label: str = "hf_injection"

    def __post_init__(self) -> None:
        for name in ("amplitude", "frequency", "pll_bandwidth", "pll_damping"):
            _positive(f"InjectionConfig.{name}", getattr(self, name))
        if self.demodulation_bandwidth is not None:
            _positive("InjectionConfig.demodulation_bandwidth", self.demodulation_bandwidth)
        if self.kind not in ("pulsating", "square"):
            raise ObserverError(f"InjectionConfig.kind: expected 'pulsating' or 'square', got {self.kind!r}")
        for name in ("theta0", "omega0"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                raise ObserverError(f"InjectionConfig.{name}: expected a finite number, got {value!r}")
        if not (isinstance(self.label, str) and self.label.isidentifier()):
            raise ObserverError(f"InjectionConfig.label: expected an identifier, got {self.label!r}")


def _positive(where: str, value: object) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not (math.isfinite(value) and value > 0):
        raise ObserverError(f"{where}: expected a positive number, got {value!r}")


def hf_inductances(model: Model) -> tuple[float, float]:
    """The high-frequency d and q inductances ``(L_dh, L_qh)`` of a synchronous machine model, H.

    The incremental inductance matrix of ``(psi_sd, psi_sq, psi_<rotor circuits>)`` with respect to
    ``(i_sd, i_sq, rotor currents)`` at zero current and the model's parameter values, reduced to the stator
    with the rotor circuits' flux linkages held (Schur complement ``L_ss - L_sr L_rr^-1 L_rs``).

    Raises
    ------
    ObserverError
        If the model declares no synchronous-machine flux linkages, the reduced matrix has d-q coupling (cross
        saturation is not supported) or an inductance that is not positive and finite.
    """
    roles = model.flux
    if not isinstance(roles, SynchronousFlux):
        raise ObserverError(
            f"HF injection on model {model.name!r}: it declares no synchronous-machine flux linkages ([flux] table "
            "with kind = 'synchronous'); the injection needs the machine's saliency"
        )
    currents = [rotor_frame_symbol(n) for n in ROTOR_FRAME_CURRENTS] + [model.sym(n) for n, _ in roles.rotor]
    fluxes = [roles.psi_sd, roles.psi_sq] + [e for _, e in roles.rotor]
    jac = sp.Matrix([[sp.diff(model.expand(p), i) for i in currents] for p in fluxes])
    point = {i: 0 for i in currents}
    point.update(model.numeric_substitution())
    try:
        L = np.array(jac.xreplace(point).evalf(), dtype=float)
    except (TypeError, ValueError):
        raise ObserverError(
            f"HF injection on model {model.name!r}: the flux linkages' Jacobian at zero current is not a number "
            "(does a flux linkage depend on a state other than the currents?)"
        ) from None
    if L.shape[0] > 2:
        try:
            L = L[:2, :2] - L[:2, 2:] @ np.linalg.solve(L[2:, 2:], L[2:, :2])
        except np.linalg.LinAlgError:
            raise ObserverError(
                f"HF injection on model {model.name!r}: the rotor circuits' inductance is singular"
            ) from None
    L_dh, L_qh = float(L[0, 0]), float(L[1, 1])
    if not (math.isfinite(L_dh) and math.isfinite(L_qh) and L_dh > 0 and L_qh > 0):
        raise ObserverError(
            f"HF injection on model {model.name!r}: HF inductances {L_dh:g}, {L_qh:g} H are not positive"
        )
    if abs(L[0, 1]) + abs(L[1, 0]) > 1e-9 * (L_dh + L_qh):
        raise ObserverError(
            f"HF injection on model {model.name!r}: d-q cross coupling of the HF inductances is not supported"
        )
    return L_dh, L_qh


def _notch(w: float, Ts: float, width: float) -> tuple[float, float, float, float, float]:
    """A discrete notch at ``w`` rad/s (bilinear transform with pre-warping), ``width`` its -3 dB width."""
    k = math.tan(w * Ts / 2.0)
    q = w / width
    norm = 1.0 + k / q + k * k
    b0 = (1.0 + k * k) / norm
    b1 = 2.0 * (k * k - 1.0) / norm
    a2 = (1.0 - k / q + k * k) / norm
    return b0, b1, b0, b1, a2


def build_injection(model: Model, config: InjectionConfig, Ts: float) -> ObserverStep:
    """The HF-injection angle and speed estimator of ``model`` (see the module docstring).

    Parameters
    ----------
    model
        The observer's synchronous machine model (its flux linkages give ``L_dh``, ``L_qh``).
    config
        The injection and the PLL (:class:`InjectionConfig`).
    Ts
        The control sample time, s.

    Raises
    ------
    ObserverError
        If the model has no saliency, the frequency is above a quarter of the sampling rate, or ``Ts`` is
        not a positive number.
    """
    if not isinstance(config, InjectionConfig):
        raise ObserverError(f"HF injection: expected an InjectionConfig, got {type(config).__name__}")
    Ts = sample_time(Ts, f"HF injection {config.label!r}")
    L_dh, L_qh = hf_inductances(model)
    k_s = 1.0 / L_dh - 1.0 / L_qh
    if abs(k_s) < 1e-3 * (1.0 / L_dh + 1.0 / L_qh):
        raise ObserverError(
            f"HF injection on model {model.name!r}: no magnetic saliency (L_dh = {L_dh:g} H, L_qh = {L_qh:g} H): the "
            "high-frequency current carries no angle"
        )
    if config.kind == "pulsating" and config.frequency > 0.25 / Ts:
        raise ObserverError(
            f"InjectionConfig.frequency: {config.frequency:g} Hz is above a quarter of the sampling rate "
            f"({0.25 / Ts:g} Hz)"
        )
    w_h = 2.0 * math.pi * config.frequency
    V = float(config.amplitude)
    gain = Ts * V / (2.0 * math.sin(w_h * Ts / 2.0))  # sampled response amplitude per 1/L (~ V / w_h)
    w_lp = config.demodulation_bandwidth or 4.0 * config.pll_bandwidth
    wp = config.pll_bandwidth
    par = np.zeros(PAR_SIZE)
    par[P_V], par[P_PHASE] = V, w_h * Ts
    # LPF(i_qh sin) = gain k_s/4 sin(2 delta); epsilon = sin(2 delta)/2
    par[P_DEMOD] = 2.0 / (gain * k_s)
    par[P_KP], par[P_KI] = 2.0 * config.pll_damping * wp, wp * wp
    par[P_ALPHA] = 1.0 - math.exp(-w_lp * Ts)
    par[P_KIND] = 0.0 if config.kind == "pulsating" else 1.0
    par[P_NOTCH : P_NOTCH + 5] = _notch(w_h, Ts, w_h / 2.0) if config.kind == "pulsating" else 0.0
    par[P_SQUARE] = 1.0 / (Ts * V * k_s)
    mem = np.zeros(MEM_SIZE)
    mem[0] = wrap_pi(config.theta0)
    mem[1] = mem[M_PLL] = config.omega0
    return ObserverStep(
        name=config.label,
        step=injection_step,
        par=par,
        mem0=mem,
        outputs=("theta_hat", "omega_hat", "epsilon"),
        citation=CITATION,
        measurements=tuple(model.flux.stator) if isinstance(model.flux, SynchronousFlux) else (),
        injection_at=M_INJ,
        currents_at=M_CUR,
    )


@njit(cache=True, error_model="numpy")
def _notch_step(mem: FloatArray, at: int, par: FloatArray, x: float) -> float:  # pragma: no cover - compiled
    """One sample of the notch (direct form I); ``mem[at : at + 4]`` = x1, x2, y1, y2."""
    b0, b1, b2, a1, a2 = par[P_NOTCH], par[P_NOTCH + 1], par[P_NOTCH + 2], par[P_NOTCH + 3], par[P_NOTCH + 4]
    y = b0 * x + b1 * mem[at] + b2 * mem[at + 1] - a1 * mem[at + 2] - a2 * mem[at + 3]
    mem[at + 1] = mem[at]
    mem[at] = x
    mem[at + 3] = mem[at + 2]
    mem[at + 2] = y
    return y


@njit(cache=True, error_model="numpy")
def injection_step(mem, par, Ts, y, u_prev):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """One sample of the HF-injection estimator (contract of :mod:`driveobs.observers.base`)."""
    th = mem[0]
    c = math.cos(th)
    s = math.sin(th)
    i_a = y[0]
    i_b = y[1]
    k = mem[M_K]
    if par[P_KIND] == 0.0:  # pulsating: demodulate the estimated-q HF current
        i_d = c * i_a + s * i_b
        i_q = -s * i_a + c * i_b
        f_d = _notch_step(mem, M_NOTCH, par, i_d)
        f_q = _notch_step(mem, M_NOTCH + 4, par, i_q)
        demod = math.sin(par[P_PHASE] * (k - 0.5)) if k > 0 else 0.0
        mem[M_LPF] += par[P_ALPHA] * ((i_q - f_q) * demod - mem[M_LPF])
        eps = par[P_DEMOD] * mem[M_LPF]
        fund_a = c * f_d - s * f_q
        fund_b = s * f_d + c * f_q
    else:  # square wave: the difference of two consecutive increments is the HF response
        d_a = i_a - mem[M_PREV]
        d_b = i_b - mem[M_PREV + 1]
        h_a = 0.5 * (d_a - mem[M_DPREV])
        h_b = 0.5 * (d_b - mem[M_DPREV + 1])
        sign_prev = 1.0 if (int(k) % 2) == 1 else -1.0  # the sign applied over the last sample
        eps = sign_prev * (-s * h_a + c * h_b) * par[P_SQUARE] if k > 1 else 0.0
        fund_a = 0.5 * (i_a + mem[M_PREV]) if k > 0 else i_a
        fund_b = 0.5 * (i_b + mem[M_PREV + 1]) if k > 0 else i_b
        mem[M_DPREV] = d_a
        mem[M_DPREV + 1] = d_b
        mem[M_PREV] = i_a
        mem[M_PREV + 1] = i_b
    mem[M_EPS] = eps
    mem[M_PLL] += Ts * par[P_KI] * eps
    w = par[P_KP] * eps + mem[M_PLL]
    th = th + Ts * w
    th = wrap_pi(th)
    mem[0] = th
    mem[1] = mem[M_PLL]
    mem[M_CUR] = fund_a
    mem[M_CUR + 1] = fund_b
    square = par[P_V] if (int(k) % 2) == 0 else -par[P_V]
    v = par[P_V] * math.cos(par[P_PHASE] * k) if par[P_KIND] == 0.0 else square
    mem[M_INJ] = v * math.cos(th)
    mem[M_INJ + 1] = v * math.sin(th)
    mem[M_K] = k + 1.0
