"""Online observability indicators: what a drive controller can run, sample by sample, next to its observer.

A :class:`ObservabilityMonitor` is updated with one sample at a time (the measured currents, the known
voltages and the observer's estimate) and keeps a fixed, small memory: the states of its derivative
filters, the previous sample, a first-order RMS filter and the flag's state. :func:`monitor_recording`
runs the same computation over a whole :class:`~driveobs.recording.Recording` (vectorised, same numbers
up to rounding) and writes the indicators into it as channels.

This module is the package's one indicator engine: ``driveobs reproduce``, ``driveobs estimate`` and
``driveobs maps`` evaluate their indicators through its functions :func:`model_signals` (rotor-frame
currents and their derivatives from the model's ``f``), :func:`synchronous_indicators`,
:func:`induction_indicators`, :func:`voltage_frequency`, :func:`flag_levels`, :func:`flag_spans` and
:func:`flag_summary`, and keep no copy of them.

Indicators (all reuse the symbolic conditions of :mod:`driveobs.observability.conditions`, lambdified: no
formula of the paper is typed in here). The monitor reads a model through the roles it declares (its
``[flux]`` table, :mod:`driveobs.flux`: stator currents, angle, speed, rotor currents or rotor fluxes), the
outputs that measure those currents (found from the outputs' expressions) and the stator voltages (the two
inputs that drive the stator currents, :func:`stator_voltages`); never by a symbol's name, so a user's model
with its own names gives the library machine's indicators. The indicator names (``i_sd``, ``omega_s``...)
are the monitor's own; a rotor circuit's signals are named after its current (``i_f``, ``di_f``).
Determinants are taken with the state columns in the roles' order, so that their sign does not depend on
the order in which a model lists its states.

* synchronous machines (WRSM, HESM, IPMSM, SPMSM, SyRM; section 3.4): the rotor-frame currents
  ``i_sd, i_sq`` (Park rotation with the estimated angle) and their derivatives, the observability
  vector ``Psi_O`` (``psi_Od, psi_Oq``), its angle ``theta_O``, its speed ``omega_O = d theta_O/dt`` and
  ``omega - omega_O``, and the determinant ``Delta`` of the paper's partial matrix in the rotor frame
  (eqs. ``delta_wrsm``, ``delta_ipmsm``, ``delta_spmsm``, ``delta_syrm``). Observability is guaranteed where
  ``omega != omega_O`` (proposition of section 3.4).
* induction machine (section 4.4): the stator frequency ``omega_s`` from the estimated rotor-flux angle
  and ``omega_s_v`` from the voltage frequency, ``d/dt arctan(tau_r omega_e)``, their sum, the condition
  of eq. ``cond_obsv_im``, and ``Delta_y2`` of eq. ``delta_im``.

Derivatives. ``derivatives="filter"`` (the default, the online path) differentiates the signals with a
causal second-order *state-variable filter*, :class:`DerivativeFilter`::

    value:       H_v(s) = omega_c^2 / (s^2 + 2 zeta omega_c s + omega_c^2)
    derivative:  H_d(s) = s H_v(s)

discretised exactly for signals that are linear between samples (first-order hold), so a ramp's slope is
exact and the filter uses only the present and past samples. Its bandwidth is ``omega_c`` (for the default
``zeta = 1/sqrt(2)``, the -3 dB frequency of ``H_v``), its low-frequency delay ``2 zeta / omega_c``. Every
signal of an indicator passes through the same filter, so values and derivatives stay aligned (all delayed
by the same ``2 zeta / omega_c``). ``derivatives="model"`` takes them from the model's own prediction
``f(x_hat, u)`` instead (no delay; as good as the model and the estimate). No non-causal smoother is used.
The bandwidth is chosen from the sample time and, when the configuration names it, the injected frequency
``f_inj``: ``omega_c = 2 pi max(fs / 5, 3 f_inj)`` while that stays below ``0.8`` of the Nyquist frequency; an
injection too fast for that (e.g. a square wave at ``fs / 2``) cannot pass any causal derivative filter at
this sample time, the summary says so, and the windowed measure (below) carries it.

Windowed measure. ``Delta`` and ``omega - omega_O`` look at one instant: a fast injection (the paper's
high-frequency signal, a square wave at half the sample rate) makes the state observable *over a window*
although the instantaneous first-order matrix stays singular, and a derivative filter slower than the
injection removes it from ``omega_O``. The monitor therefore also evaluates, at every sample, the model's
numeric observability matrix ``O_k = d/dx [h, L_f h, ..., L_f^K h]`` (:mod:`driveobs.observability.measures`;
every output up to the smallest order ``K`` that gives at least ``n`` rows; columns times the states' nominal
values, each row scaled to unit norm, as :func:`~driveobs.observability.measures.measures_at` does) and the
sliding-window Gram matrix ``G_k = (1/N_w) sum_{j=k-N_w+1..k} O_j^T O_j`` over the last ``N_w`` samples
(``window`` seconds). Reported: ``sigma_min`` (the smallest singular value of ``O_k``, the instantaneous
numeric measure, dimensionless) and ``sigma_window = sqrt(lambda_min(G_k))``: zero exactly when one
direction of the state space is invisible to every row of every sample of the window. ``G_k`` is the local
observability Gramian of the linearisation along the trajectory with the transition matrices taken as the
identity over the (short) window. The inputs' derivatives needed by ``K >= 2`` come from the derivative
filter; no derivative filter is involved for ``K = 1`` (the synchronous machines), so the windowed measure
sees an injection at any frequency below Nyquist.

Which indicator is necessary, which sufficient (for local weak observability at the sample, section 2.2):

* ``omega != omega_O`` (equivalently ``Delta != 0``; the IM's ``d/dt arctan(tau_r omega_e) + omega_s != 0``)
  is **sufficient**: the partial matrix is then regular. It is not necessary: ``omega = omega_O`` at one
  instant does not make the machine unobservable when the currents vary fast (injection).
* ``sigma_min > 0`` (full rank of the full-order matrix) is **sufficient** and, for analytic models, necessary
  on open sets (it can vanish on a thin set where the system is still observable).
* ``sigma_window > 0`` is **necessary** for the EKF to correct the direction in question over the window
  (a direction in the kernel of every ``O_j`` is not seen by any measurement of the window, to first order),
  and it is what the EKF uses when an injection makes the state observable.

Flag. The instantaneous indicator ``q`` (``omega - omega_O`` or the IM condition, rad/s) is turned into a
level by a causal RMS, ``q_rms^2 = LPF_tau(q^2)`` (first order, time constant ``tau``). The flag
"observability not guaranteed" is raised when ``q_rms < threshold`` *and* ``sigma_window < window_threshold``
(neither indicator sees the state), and lowered when ``q_rms > release`` *or* ``sigma_window >
window_release`` (hysteresis). An indicator that is undefined at a sample (``omega_O`` where ``Psi_O = 0``,
``omega_s`` at zero flux) is NaN in the outputs, never 0; where every indicator of the flag is undefined the
flag is *undefined* too (NaN in the channel ``obs_flag``; a third state, counted in the summary with its
time spans), and the hysteresis keeps its state across. A machine model that declares no roles (no
``[flux]`` table) but a rotor angle has no machine indicators: they are skipped (the reason is in the
summary) and the flag watches the windowed measure alone; without a windowed measure, or without an angle
state either, it is refused (:class:`MonitorError` naming the model and the missing ``[flux]`` table).
The spans where the flag is raised are returned, written into the Recording
(channel ``obs_flag``: 1 where raised, 0 where lowered, -1 where undefined, since a recording's channels
hold finite numbers; an indicator undefined somewhere is not made a channel, and the metadata says which and
where) and into the summary.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache, cached_property
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import sympy as sp
from numba import njit
from numpy.typing import NDArray
from scipy.linalg import expm

from .errors import DriveObsError, MonitorError
from .flux import InductionRoles, SynchronousFlux, derivative_name
from .frames import park, park_derivative
from .kernels import compile_model
from .model import Model, measuring_output
from .observability.conditions import induction_conditions, observability_vector
from .recording import Recording
from .structure import structure_cached

if TYPE_CHECKING:
    from .estimation.ekf import Estimate

FloatArray = NDArray[np.float64]
Derivatives = Literal["filter", "model"]
Kind = Literal["synchronous", "induction"]

__all__ = [
    "INDICATOR_UNITS",
    "DerivativeFilter",
    "MonitorConfig",
    "MonitorError",
    "MonitorResult",
    "ObservabilityMonitor",
    "flag_levels",
    "flag_runs",
    "flag_spans",
    "flag_summary",
    "induction_indicators",
    "machine_kind",
    "measuring_output",
    "model_derivatives",
    "model_signals",
    "monitor_recording",
    "stator_voltages",
    "synchronous_indicators",
    "voltage_frequency",
]


# ---------------------------------------------------------------------------------------------- filter
@njit(cache=True, error_model="numpy")
def _svf_run(
    P: FloatArray, G0: FloatArray, G1: FloatArray, u: FloatArray, z0: FloatArray, out_v: FloatArray, out_d: FloatArray
) -> None:  # pragma: no cover - compiled
    """The filter recursion over ``u (N, c)`` from the state ``z0 (2, c)`` (see :class:`DerivativeFilter`)."""
    N, c = u.shape
    for j in range(c):
        z1 = z0[0, j]
        z2 = z0[1, j]
        out_v[0, j] = z1
        out_d[0, j] = z2
        for k in range(1, N):
            up = u[k - 1, j]
            uk = u[k, j]
            n1 = (P[0, 0] * z1 + P[0, 1] * z2) + (G0[0] * up + G1[0] * uk)
            n2 = (P[1, 0] * z1 + P[1, 1] * z2) + (G0[1] * up + G1[1] * uk)
            z1 = n1
            z2 = n2
            out_v[k, j] = z1
            out_d[k, j] = z2


@dataclass(frozen=True, eq=False)
class DerivativeFilter:
    """A causal second-order state-variable filter that returns a signal and its derivative.

    Continuous prototype, with state ``z = (z_1, z_2)``::

        dz_1/dt = z_2
        dz_2/dt = omega_c^2 (u - z_1) - 2 zeta omega_c z_2

    so ``z_1 = H_v u`` with ``H_v(s) = omega_c^2 / (s^2 + 2 zeta omega_c s + omega_c^2)`` and
    ``z_2 = dz_1/dt = s H_v u``. The recursion ``z_k = Phi z_{k-1} + Gamma_0 u_{k-1} + Gamma_1 u_k`` is the
    exact solution for ``u`` linear between samples (first-order hold), so it is causal (the output at
    ``t_k`` uses ``u_0..u_k`` only), the slope of a ramp is exact in steady state, and the start from
    ``z = (u_0, 0)`` has no transient for a constant signal.

    Attributes
    ----------
    Ts
        Sample time, s.
    omega_c
        Bandwidth, rad/s (the natural frequency of the prototype).
    zeta
        Damping (default ``1/sqrt(2)``: Butterworth, ``|H_v(j omega_c)| = 1/sqrt(2)``).
    """

    Ts: float
    omega_c: float
    zeta: float = 1.0 / math.sqrt(2.0)
    Phi: FloatArray = field(init=False, repr=False)
    Gamma0: FloatArray = field(init=False, repr=False)
    Gamma1: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("Ts", "omega_c", "zeta"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise MonitorError(f"derivative filter: {name} must be a positive number, got {v!r}")
        if self.omega_c * self.Ts > math.pi:
            raise MonitorError(
                f"derivative filter: omega_c = {self.omega_c:g} rad/s is above the Nyquist frequency "
                f"pi/Ts = {math.pi / self.Ts:g} rad/s"
            )
        w, z, T = float(self.omega_c), float(self.zeta), float(self.Ts)
        A = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
        Bv = np.array([0.0, w * w])
        # augmented system: u(t) = w1, dw1/dt = w2 / T, dw2/dt = 0 (u linear over the sample)
        M = np.zeros((4, 4))
        M[:2, :2] = A * T
        M[:2, 2] = Bv * T
        M[2, 3] = 1.0
        E = expm(M)
        Phi = E[:2, :2].copy()
        E12, E13 = E[:2, 2], E[:2, 3]
        object.__setattr__(self, "Phi", Phi)
        object.__setattr__(self, "Gamma0", (E12 - E13).copy())
        object.__setattr__(self, "Gamma1", E13.copy())

    @property
    def delay(self) -> float:
        """Low-frequency group delay of both outputs, ``2 zeta / omega_c`` (s)."""
        return 2.0 * self.zeta / self.omega_c

    @property
    def bandwidth(self) -> float:
        """``omega_c`` in rad/s (the -3 dB frequency of the value output when ``zeta = 1/sqrt(2)``)."""
        return float(self.omega_c)

    def response(self, omega: Any) -> tuple[np.ndarray, np.ndarray]:
        """Continuous frequency responses ``H_v(j omega)`` and ``H_d(j omega)``."""
        s = 1j * np.asarray(omega, dtype=float)
        hv = self.omega_c**2 / (s * s + 2 * self.zeta * self.omega_c * s + self.omega_c**2)
        return hv, s * hv

    def describe(self) -> dict[str, Any]:
        return {
            "type": "second-order state-variable filter, first-order-hold discretisation",
            "omega_c": self.omega_c,
            "bandwidth_hz": self.omega_c / (2 * math.pi),
            "zeta": self.zeta,
            "delay": self.delay,
            "Ts": self.Ts,
        }

    def run(self, u: Any) -> tuple[FloatArray, FloatArray]:
        """Filter whole signals ``u (N,)`` or ``(N, c)``: returns (values, derivatives), same shape."""
        U = np.asarray(u, dtype=float)
        one = U.ndim == 1
        U2 = np.ascontiguousarray(U[:, None] if one else U)
        if U2.ndim != 2 or U2.shape[0] < 1:
            raise MonitorError(f"derivative filter: expected a signal of shape (N,) or (N, c), got {U.shape}")
        z0 = np.zeros((2, U2.shape[1]))
        z0[0] = U2[0]
        v = np.empty_like(U2)
        d = np.empty_like(U2)
        _svf_run(self.Phi, self.Gamma0, self.Gamma1, U2, z0, v, d)
        return (v[:, 0], d[:, 0]) if one else (v, d)


class _OnlineFilter:
    """The :class:`DerivativeFilter` recursion for a few named channels, one sample at a time."""

    __slots__ = ("c", "names", "p", "prev", "z1", "z2")

    def __init__(self, filt: DerivativeFilter, names: Sequence[str]) -> None:
        P, g0, g1 = filt.Phi, filt.Gamma0, filt.Gamma1
        self.c = (
            float(P[0, 0]),
            float(P[0, 1]),
            float(P[1, 0]),
            float(P[1, 1]),
            float(g0[0]),
            float(g0[1]),
            float(g1[0]),
            float(g1[1]),
        )
        self.names = tuple(names)
        self.p = False
        self.prev: list[float] = []
        self.z1: list[float] = []
        self.z2: list[float] = []

    def update(self, values: Sequence[float]) -> tuple[list[float], list[float]]:
        p00, p01, p10, p11, a0, a1, b0, b1 = self.c
        if not self.p:
            self.p = True
            self.z1 = [float(v) for v in values]
            self.z2 = [0.0 for _ in values]
        else:
            for j, uk in enumerate(values):
                up = self.prev[j]
                z1, z2 = self.z1[j], self.z2[j]
                self.z1[j] = (p00 * z1 + p01 * z2) + (a0 * up + b0 * uk)
                self.z2[j] = (p10 * z1 + p11 * z2) + (a1 * up + b1 * uk)
        self.prev = [float(v) for v in values]
        return list(self.z1), list(self.z2)


# ---------------------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class MonitorConfig:
    """Settings of an observability monitor.

    Attributes
    ----------
    Ts
        Sample time of the signals, s.
    derivatives
        ``"filter"`` (causal state-variable filter of the signals) or ``"model"`` (the model's prediction
        ``f(x_hat, u)``).
    omega_c
        Bandwidth of the derivative filter, rad/s (default: ``2 pi / (5 Ts)``, a fifth of the sample rate, or
        ``2 pi 3 f_inj`` when that is higher and below ``0.8`` of the Nyquist frequency; see the module).
    zeta
        Damping of the derivative filter.
    threshold
        The flag is raised when the RMS indicator falls below it, rad/s (default ``2 pi``: 1 Hz).
    release
        The flag is lowered when the RMS indicator exceeds it, rad/s (default ``1.5 threshold``).
    tau
        Time constant of the RMS filter of the indicator, s (default 20 ms).
    prefix
        Prefix of the channels written into a recording.
    injection_frequency
        Frequency of an injected test signal, Hz (``None``: no injection declared); sets the derivative
        filter's default bandwidth and the windowed measure's default window (at least four periods).
    window
        Length of the windowed measure's window, s (default ``tau``, at least four injection periods).
    window_threshold
        The windowed measure ``sigma_window`` (dimensionless, see the module) below which it does not see the
        state (default ``0.01``).
    window_release
        ``sigma_window`` above which it sees the state (default ``1.5 window_threshold``).
    windowed
        Evaluate the windowed measure (default ``True``); without it the flag watches ``q`` alone.
    """

    Ts: float
    derivatives: Derivatives = "filter"
    omega_c: float | None = None
    zeta: float = 1.0 / math.sqrt(2.0)
    threshold: float = 2.0 * math.pi
    release: float | None = None
    tau: float = 0.02
    prefix: str = "obs_"
    injection_frequency: float | None = None
    window: float | None = None
    window_threshold: float = 0.01
    window_release: float | None = None
    windowed: bool = True

    def __post_init__(self) -> None:
        if self.derivatives not in ("filter", "model"):
            raise MonitorError(f"monitor: derivatives must be 'filter' or 'model', got {self.derivatives!r}")
        for name in ("Ts", "threshold", "tau", "window_threshold"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise MonitorError(f"monitor: {name} must be a positive number, got {v!r}")
        for name in ("injection_frequency", "window", "omega_c"):
            v = getattr(self, name)
            if v is not None and (
                isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0)
            ):
                raise MonitorError(f"monitor: {name} must be a positive number, got {v!r}")
        if not isinstance(self.windowed, bool):
            raise MonitorError(f"monitor: windowed must be true or false, got {self.windowed!r}")
        if self.release is not None and not (math.isfinite(self.release) and self.release >= self.threshold):
            raise MonitorError(
                f"monitor: release ({self.release!r} rad/s) must be at least the threshold ({self.threshold!r} rad/s)"
            )
        if self.window_release is not None and not (
            math.isfinite(self.window_release) and self.window_release >= self.window_threshold
        ):
            raise MonitorError(
                f"monitor: window_release ({self.window_release!r}) must be at least the "
                f"window_threshold ({self.window_threshold!r})"
            )
        if self.injection_frequency is not None and self.injection_frequency * self.Ts > 0.5 + 1e-12:
            raise MonitorError(
                f"monitor: injection_frequency = {self.injection_frequency:g} Hz is above the Nyquist "
                f"frequency 1/(2 Ts) = {0.5 / self.Ts:g} Hz: it cannot be in the samples"
            )

    @property
    def release_level(self) -> float:
        return float(self.release) if self.release is not None else 1.5 * self.threshold

    @property
    def window_release_level(self) -> float:
        return float(self.window_release) if self.window_release is not None else 1.5 * self.window_threshold

    @property
    def window_samples(self) -> int:
        """Samples in the windowed measure's window (at least 2)."""
        w = self.window if self.window is not None else self.tau
        if self.window is None and self.injection_frequency is not None:
            w = max(w, 4.0 / self.injection_frequency)
        return max(2, round(w / self.Ts))

    def _bandwidth(self) -> tuple[float, str]:
        if self.omega_c is not None:
            return float(self.omega_c), "given"
        default = 2.0 * math.pi / (5.0 * self.Ts)
        if self.injection_frequency is None:
            return default, "a fifth of the sample rate"
        wanted = 2.0 * math.pi * 3.0 * self.injection_frequency
        limit = 0.8 * math.pi / self.Ts
        if wanted <= default:
            return default, "a fifth of the sample rate (above 3 f_inj)"
        if wanted <= limit:
            return wanted, "3 f_inj (the injection passes)"
        return default, (
            f"a fifth of the sample rate: the injection at {self.injection_frequency:g} Hz cannot pass "
            f"(3 f_inj = {3 * self.injection_frequency:g} Hz is above 0.8 of the Nyquist frequency "
            f"{0.5 / self.Ts:g} Hz), so omega_O misses it; the windowed measure sees it"
        )

    @cached_property
    def filter(self) -> DerivativeFilter:
        """The derivative filter, discretised once per configuration (shared by every monitor built with it)."""
        return DerivativeFilter(self.Ts, self._bandwidth()[0], self.zeta)

    @property
    def bandwidth_choice(self) -> str:
        """Why the derivative filter has its bandwidth (for the summary)."""
        return self._bandwidth()[1]

    @property
    def rms_pole(self) -> float:
        """``a = exp(-Ts / tau)`` of the RMS filter ``m_k = a m_{k-1} + (1 - a) q_k^2``."""
        return math.exp(-self.Ts / self.tau)


# ---------------------------------------------------------------------------------------------- roles
def _no_roles_reason(model: Model) -> str:
    return (
        f"model {model.name!r} declares no machine roles: the monitor needs its [flux] table (kind 'synchronous': "
        "stator currents, angle, speed and the rotor-frame flux linkages; kind 'induction': stator currents, rotor "
        "fluxes, speed and torque; see driveobs.flux)"
    )


def machine_kind(model: Model) -> Kind:
    """``"synchronous"`` or ``"induction"``: the kind of the roles the model declares (its ``[flux]`` table,
    :mod:`driveobs.flux`), never guessed from its symbol names.

    Raises
    ------
    MonitorError
        If the model declares no roles (the message names the model and the missing ``[flux]`` table).
    """
    roles = model.flux
    if isinstance(roles, SynchronousFlux):
        return "synchronous"
    if isinstance(roles, InductionRoles):
        return "induction"
    raise MonitorError(f"monitor: {_no_roles_reason(model)}")


def stator_voltages(model: Model) -> tuple[str, str]:
    """The inputs that drive the stator currents ``(alpha, beta)``, found from the equations: the two inputs
    ``u_j`` with ``d f[i_s] / d u_j != 0`` for the stator-current states ``i_s`` the model declares
    (:mod:`driveobs.flux`), ordered so that their coefficient matrix is a scalar times a rotation (an
    alpha-beta pair, e.g. ``diag(1/(sigma L_s))`` for the induction machine).

    Raises
    ------
    MonitorError
        If the model declares no roles, or not exactly two inputs drive its stator currents, or they do not
        form an alpha-beta pair.
    """
    roles = model.flux
    if not isinstance(roles, (SynchronousFlux, InductionRoles)):
        raise MonitorError(f"monitor: {_no_roles_reason(model)}")
    f = dict(zip(model.state_names, model.f))
    fa, fb = (model.expand(f[n]) for n in roles.stator)
    B = {u: (sp.diff(fa, u), sp.diff(fb, u)) for u in model.u}
    drive = [u for u, col in B.items() if any(c != 0 for c in col)]
    if len(drive) != 2:
        raise MonitorError(
            f"monitor: model {model.name!r}: the stator currents {roles.stator[0]!r}, {roles.stator[1]!r} are "
            f"driven by {len(drive)} inputs ({', '.join(map(str, drive)) or 'none'}); the monitor needs two stator "
            "voltages (d f[i_s]/du != 0)"
        )
    for a, b in (drive, drive[::-1]):
        (b00, b10), (b01, b11) = B[a], B[b]
        if b00 != 0 and sp.simplify(b00 - b11) == 0 and sp.simplify(b01 + b10) == 0:
            return (str(a), str(b))
    raise MonitorError(
        f"monitor: model {model.name!r}: the inputs {drive[0]} and {drive[1]} drive the stator currents "
        f"{roles.stator[0]!r}, {roles.stator[1]!r} anisotropically: they are no alpha-beta voltage pair"
    )


#: the synchronous monitor's own signal and indicator names (a rotor circuit's signals are named after it)
_SM_SIGNALS = (
    "i_sd",
    "i_sq",
    "di_sd",
    "di_sq",
    "omega",
    "psi_Od",
    "psi_Oq",
    "theta_O",
    "omega_O",
    "omega_minus_omega_O",
    "delta",
    "indicator",
    "flag",
    "sigma_min",
    "sigma_window",
)


@dataclass(frozen=True)
class _Roles:
    """The states, outputs and inputs the monitor reads, from the model's declared roles (its ``[flux]`` table)
    and its equations: ``stator`` (alpha, beta), ``speed``; synchronous: ``angle`` and the rotor-circuit currents
    ``rotor``; induction: ``rotor_flux`` and the stator ``voltages``; ``outputs``: state -> the output measuring
    it (``None`` if none does)."""

    kind: Kind
    stator: tuple[str, str]
    speed: str
    angle: str = ""
    rotor: tuple[str, ...] = ()
    rotor_flux: tuple[str, str] = ("", "")
    voltages: tuple[str, str] = ("", "")
    outputs: tuple[tuple[str, str | None], ...] = ()

    def output(self, state: str) -> str | None:
        return dict(self.outputs)[state]


@structure_cached()
def _roles(model: Model) -> _Roles:
    """The monitor's view of the model's roles (:class:`_Roles`), or a :class:`MonitorError` saying why not."""
    kind = machine_kind(model)
    roles = model.flux
    if isinstance(roles, SynchronousFlux):
        named = {*roles.rotor_currents, *(derivative_name(n) for n in roles.rotor_currents)}
        clash = sorted(named & set(_SM_SIGNALS))
        if clash:
            raise MonitorError(
                f"monitor: model {model.name!r}: the rotor current {clash[0]!r} has the name of one of the "
                "monitor's own signals; rename it"
            )
        states = (*roles.stator, *roles.rotor_currents)
        return _Roles(
            kind,
            roles.stator,
            roles.speed,
            angle=roles.angle,
            rotor=roles.rotor_currents,
            outputs=tuple((s, measuring_output(model, s)) for s in states),
        )
    assert isinstance(roles, InductionRoles)
    return _Roles(
        kind,
        roles.stator,
        roles.speed,
        rotor_flux=roles.rotor_flux,
        voltages=stator_voltages(model),
        outputs=tuple((s, measuring_output(model, s)) for s in roles.stator),
    )


def _current(ro: _Roles, state: str, x: Mapping[str, Any], y: Mapping[str, Any] | None) -> Any:
    """The current ``state``: its measurement (the output that measures it) when ``y`` has it, else ``x``'s."""
    o = ro.output(state)
    return y[o] if y is not None and o is not None and o in y else x[state]


def _units(names: Sequence[str], ro: _Roles | None) -> dict[str, str]:
    """The SI unit of every indicator (a rotor circuit's current and its derivative are named after it)."""
    extra: dict[str, str] = {}
    for n in ro.rotor if ro is not None else ():
        extra.update({n: "A", derivative_name(n): "A/s"})
    return {k: extra.get(k, INDICATOR_UNITS.get(k, "")) for k in names}


def _monitored_roles(model: Model) -> _Roles | None:
    """The roles of a model the monitor watches; ``None`` for a machine model without a ``[flux]`` table but
    with a declared rotor angle (``angle = true``): only its windowed measure can be evaluated, the machine
    indicators are skipped (:func:`_no_roles_skipped`). A model with neither is refused."""
    if model.flux is not None:
        return _roles(model)
    if not any(v.angle for v in model.states):
        raise MonitorError(
            f"monitor: model {model.name!r} is neither a synchronous nor an induction machine: it declares no "
            "[flux] table (the machine roles, see driveobs.flux) and no angle state"
        )
    return None


def _no_roles_skipped(model: Model) -> dict[str, str]:
    reason = _no_roles_reason(model)
    return {
        "psi_O, theta_O, omega_O, omega_minus_omega_O": reason,
        "delta": reason,
        "omega_s, omega_s_v, darctan, condition, omega_r, T_m, delta_y2": reason,
    }


# ---------------------------------------------------------------------------------------------- symbolic parts
@cache
def _angle_speed_expression() -> tuple[tuple[sp.Symbol, ...], sp.Expr]:
    """``d/dt atan2(b, a)`` in the symbols ``(a, b, da, db)``, derived by sympy (also for generated C)."""
    a, b, da, db = sp.symbols("a b da db", real=True)
    return (a, b, da, db), sp.simplify(sp.diff(sp.atan2(b, a), a) * da + sp.diff(sp.atan2(b, a), b) * db)


@cache
def _angle_speed() -> Callable[..., Any]:
    """``d/dt atan2(b, a)`` as a function of ``(a, b, da, db)``, derived by sympy."""
    syms, expr = _angle_speed_expression()
    return sp.lambdify(list(syms), expr, modules="numpy")  # type: ignore[no-any-return]


@dataclass(frozen=True, eq=False)
class _Synchronous:
    """The symbolic parts of a synchronous machine's indicators: ``rotor`` (the rotor-circuit currents, named
    as the model names them), the observability vector's evaluation and the determinant (``delta_args``: the
    signal names of its arguments, ``omega`` for the speed; ``delta_expr`` its expression) over the output rows
    ``rows``."""

    wound: bool
    vector: Callable[[Mapping[str, Any]], dict[str, Any]] | None
    delta: Callable[..., Any] | None
    delta_args: tuple[str, ...]
    skipped: dict[str, str]
    rotor: tuple[str, ...] = ()
    rows: str = ""
    delta_expr: sp.Expr | None = None


def _synchronous(model: Model, determinant: bool) -> _Synchronous:
    """The symbolic parts, cached on the model's structure (:mod:`driveobs.structure`); the vector's numbers
    follow ``model``'s own parameter values (the determinant's are given where it is called)."""
    sm = _synchronous_parts(model, determinant)
    return sm if sm.vector is None else dataclasses.replace(sm, vector=observability_vector(model).numeric())


def _delta_rows(model: Model, ro: _Roles) -> tuple[str, str | None]:
    """The rows of the rotor-frame determinant (the outputs measuring the stator and rotor currents, then the
    stator currents' first derivatives), or the reason why there are none."""
    states = (*ro.stator, *ro.rotor)
    missing = [s for s in states if ro.output(s) is None]
    if missing:
        return "", f"the rotor-frame determinant needs the current {missing[0]!r} measured as an output"
    outs = [str(ro.output(s)) for s in states]
    return " ".join([f"{o}:0" for o in outs] + [f"{o}:1" for o in outs[:2]]), None


@structure_cached()
def _synchronous_parts(model: Model, determinant: bool) -> _Synchronous:
    from .errors import AnalysisError
    from .observability.determinant import rotor_frame_determinant

    ro = _roles(model)
    try:
        vec = observability_vector(model)
    except AnalysisError as exc:  # no usable flux linkages: the windowed numeric measure stands in
        reason = f"the observability vector is not available: {exc}"
        return _Synchronous(
            bool(ro.rotor),
            None,
            None,
            (),
            {"psi_O, theta_O, omega_O, omega_minus_omega_O": reason, "delta": reason},
            ro.rotor,
        )
    delta = None
    det: sp.Expr | None = None
    args: tuple[str, ...] = ()
    skipped: dict[str, str] = {}
    rows, why = _delta_rows(model, ro)
    if not determinant:
        skipped["delta"] = "not asked for (determinant=False)"
    elif why is not None:
        skipped["delta"] = why
    elif len(rows.split()) != model.n:
        skipped["delta"] = (
            f"the rotor-frame determinant needs a square partial matrix ({rows}), the model has "
            f"{model.n} states; sigma_min and sigma_window stand in"
        )
    else:
        det = rotor_frame_determinant(_in_role_order(model, ro, rows))
        frame = [*vec.currents, *vec.current_derivatives]
        params = [p.symbol for p in model.parameters]
        delta = sp.lambdify([*frame, model.sym(ro.speed), *params], det, modules="numpy", cse=True)
        args = (*(str(s) for s in frame), "omega")
    return _Synchronous(vec.wound, vec.numeric(), delta, args, skipped, ro.rotor, rows, det)


@dataclass(frozen=True, eq=False)
class _Induction:
    """The IM conditions of :mod:`driveobs.observability.conditions`, lambdified once per model: name ->
    function of the states, the inputs and the parameters (derived quantities expanded, common
    subexpressions shared); ``condition`` is ``darctan + omega_s``, its definition (eq. ``cond_obsv_im``)."""

    fns: dict[str, Callable[..., Any]]
    names: tuple[str, ...]


#: the IM indicators taken from the model (``delta_y2`` only with ``determinant``)
IM_QUANTITIES = ("omega_s", "darctan", "condition", "omega_r", "T_m", "delta_y2")


@structure_cached()
def _induction(model: Model, determinant: bool = True) -> _Induction:
    machine_kind(model)  # a model without roles: the reason names the model and the missing [flux] table
    cond = induction_conditions(model)
    args = [*model.x, *model.u, *(p.symbol for p in model.parameters)]
    exprs = {"omega_s": cond.omega_s, "darctan": cond.darctan, "omega_r": cond.omega_r, "T_m": cond.T_m}
    if determinant:
        exprs["delta_y2"] = _delta_y2(model)
    fns = {k: sp.lambdify(args, model.expand(e), modules="numpy", cse=True) for k, e in exprs.items()}
    return _Induction(fns, tuple(str(a) for a in args))


def _delta_y2(model: Model) -> sp.Expr:
    """``Delta_y2`` (eq. ``delta_im``): the determinant of the rows of the outputs that measure the stator
    currents (found from the outputs' expressions) and their first two derivatives."""
    from .observability.determinant import determinant

    ro = _roles(model)
    outs = [ro.output(s) for s in ro.stator]
    if None in outs:
        missing = ro.stator[outs.index(None)]
        raise MonitorError(f"monitor: model {model.name!r}: Delta_y2 needs the stator current {missing!r} as an output")
    return sp.factor(determinant(_in_role_order(model, ro, " ".join(f"{o}:{j}" for j in range(3) for o in outs))))


def _in_role_order(model: Model, ro: _Roles, rows: str) -> Any:
    """The observability matrix of ``rows`` with its columns in the roles' order (stator currents, rotor
    fluxes or rotor currents, speed, angle, then the other states as listed): a determinant over them does not
    depend on the order in which the model lists its states (neither its sign nor the cost of the symbolic
    elimination, which depends on the pivot order: it is that of the library machine)."""
    from .observability.matrix import observability_matrix

    obs = observability_matrix(model, rows)
    named = [n for n in (*ro.stator, *ro.rotor_flux, *ro.rotor, ro.speed, ro.angle) if n]
    order = [*named, *(n for n in model.state_names if n not in named)]
    perm = [model.state_names.index(n) for n in order]
    return obs if perm == sorted(perm) else dataclasses.replace(obs, matrix=obs.matrix[:, perm])


@dataclass(frozen=True, eq=False)
class _DarctanGain:
    fn: Callable[..., Any]
    params: tuple[str, ...]
    #: the gain in ``omega_e`` and the parameters (derived quantities expanded), for generated C
    expr: sp.Expr


@structure_cached()
def _darctan_gain(model: Model) -> _DarctanGain:
    """``d/domega_e arctan(tau_r omega_e)`` (so that ``darctan = gain * domega_e/dt``), for the filter path."""
    cond = induction_conditions(model)
    speed = _roles(model).speed
    w = model.sym(speed)
    f_omega = dict(zip(model.state_names, model.f))[speed]
    gain = sp.cancel(cond.darctan / f_omega)
    if gain.free_symbols & (set(model.x) - {w}) or gain.free_symbols & set(model.u):
        raise MonitorError(f"monitor: cannot separate d/dt arctan(tau_r omega_e) of model {model.name!r}")
    gain = model.expand(gain)
    params = sorted((s for s in gain.free_symbols if s != w), key=str)
    return _DarctanGain(sp.lambdify([w, *params], gain, modules="numpy"), tuple(str(p) for p in params), gain)


# ---------------------------------------------------------------------------------------------- indicator engine
def model_derivatives(model: Model, x: Mapping[str, Any], u: Mapping[str, Any]) -> FloatArray:
    """``f(x_k, u_k)`` of the model's compiled kernels at every sample, ``(N, n)`` (``x``, ``u``: every
    state and input by name, arrays of ``N`` samples)."""
    k = compile_model(model)
    X = np.ascontiguousarray(np.stack([np.asarray(x[s], dtype=float) for s in model.state_names], axis=1))
    N = X.shape[0]
    U = (
        np.ascontiguousarray(np.stack([np.asarray(u[s], dtype=float) for s in model.input_names], axis=1))
        if model.input_names
        else np.zeros((N, 0))
    )
    F = np.empty_like(X)
    f, p = k.f, k.params
    for i in range(N):
        F[i] = f(X[i], U[i], p)
    return F


def model_signals(
    model: Model, x: Mapping[str, Any], u: Mapping[str, Any], y: Mapping[str, Any] | None = None
) -> dict[str, FloatArray]:
    """The rotor-frame signals of a synchronous machine with their derivatives from the model's own
    prediction ``f(x, u)`` (``derivatives = "model"``): ``i_sd, i_sq, di_sd, di_sq, omega`` and, for each
    rotor circuit the model declares (e.g. ``i_f``), its current and derivative (``i_f, di_f``).

    The states are those of the model's declared roles (:mod:`driveobs.flux`: stator currents, angle, speed,
    rotor currents). The currents are Park-rotated with the angle (:func:`~driveobs.frames.park`), their
    derivatives with the rotation term (:func:`~driveobs.frames.park_derivative`). ``y`` (optional) holds
    measured outputs by output name; an output that measures a current is used instead of the state.

    Raises
    ------
    MonitorError
        If the model declares no synchronous-machine roles.
    """
    ro = _roles(model)
    if ro.kind != "synchronous":
        raise MonitorError(f"monitor: model {model.name!r} declares induction-machine roles: no rotor-frame signals")
    F = model_derivatives(model, x, u)
    col = {n: j for j, n in enumerate(model.state_names)}
    theta, omega = np.asarray(x[ro.angle], dtype=float), np.asarray(x[ro.speed], dtype=float)
    a, b = ro.stator
    i_d, i_q = park(_current(ro, a, x, y), _current(ro, b, x, y), theta)
    di_d, di_q = park_derivative(F[:, col[a]], F[:, col[b]], i_d, i_q, theta, omega)
    sig = {"i_sd": i_d, "i_sq": i_q, "di_sd": di_d, "di_sq": di_q, "omega": omega}
    for n in ro.rotor:
        sig.update({n: np.asarray(_current(ro, n, x, y), dtype=float), derivative_name(n): F[:, col[n]]})
    return sig


def _shape(values: Mapping[str, Any]) -> tuple[int, ...]:
    return np.broadcast_shapes(*(np.shape(v) for v in values.values()))


def _full(value: Any, shape: tuple[int, ...]) -> FloatArray:
    """``value`` as a float array of ``shape`` (a new array; 0-d for one sample, without broadcasting)."""
    a = np.asarray(value, dtype=float)
    return a if a.shape == shape else np.broadcast_to(a, shape).copy()


def synchronous_indicators(
    model: Model, signals: Mapping[str, Any], *, determinant: bool = True
) -> dict[str, FloatArray]:
    """The observability-vector indicators of a synchronous machine (section 3.4) from rotor-frame signals.

    Parameters
    ----------
    model
        A synchronous machine that declares its flux linkages.
    signals
        ``i_sd, i_sq, di_sd, di_sq, omega[, i_f, di_f]`` (arrays broadcastable to one shape), e.g. from
        :func:`model_signals`, a derivative filter or a steady state.
    determinant
        Also evaluate ``delta``, the rotor-frame determinant (when the partial matrix is square).

    Returns
    -------
    dict
        ``psi_Od, psi_Oq, theta_O, omega_O, omega_minus_omega_O[, delta]``, arrays of the signals' shape, NaN
        where undefined (``omega_O`` where ``Psi_O = 0``).

    Raises
    ------
    MonitorError
        If the model has no observability vector (no declared flux linkages); the message says why.
    """
    return _sm_evaluate(_synchronous(model, determinant), model, signals)


def _sm_evaluate(sm: _Synchronous, model: Model, signals: Mapping[str, Any]) -> dict[str, FloatArray]:
    """:func:`synchronous_indicators` with the symbolic parts ``sm`` already resolved."""
    if sm.vector is None:
        raise MonitorError(f"monitor: model {model.name!r}: {next(iter(sm.skipped.values()))}")
    shape = _shape(signals)
    with np.errstate(all="ignore"):
        res = sm.vector(signals)
        out = {k: _full(v, shape) for k, v in res.items()}
        if sm.delta is not None:
            vals = model.parameter_values
            args = [signals[a] for a in sm.delta_args] + [vals[p.name] for p in model.parameters]
            out["delta"] = _full(sm.delta(*args), shape)
    return out


def induction_indicators(
    model: Model,
    signals: Mapping[str, Any],
    *,
    determinant: bool = True,
    quantities: Sequence[str] | None = None,
    chunk: int = 1 << 14,
) -> dict[str, FloatArray]:
    """The induction machine's indicators (section 4.4) from the model: ``omega_s``, ``darctan``
    (``d/dt arctan(tau_r omega_e)``), ``condition`` (their sum, eq. ``cond_obsv_im``), ``omega_r``, ``T_m`` and,
    with ``determinant``, ``delta_y2`` (eq. ``delta_im``).

    Parameters
    ----------
    model
        An induction machine of the form of eq. ``ss_im``.
    signals
        Every state and input of ``model`` by name (arrays broadcastable to one shape; a missing one takes
        the parameter of that name's value, none else).
    quantities
        The names to evaluate (default: all of :data:`IM_QUANTITIES`, ``delta_y2`` only with ``determinant``).
    chunk
        One-dimensional signals are evaluated in blocks of this many samples (bounded temporaries).

    Returns
    -------
    dict
        Name -> values, NaN where undefined (``omega_s`` where the rotor flux vanishes).
    """
    return _im_evaluate(_induction(model, determinant), model, signals, determinant, quantities, chunk)


def _im_evaluate(
    im: _Induction,
    model: Model,
    signals: Mapping[str, Any],
    determinant: bool,
    quantities: Sequence[str] | None,
    chunk: int = 1 << 14,
) -> dict[str, FloatArray]:
    """:func:`induction_indicators` with the lambdified conditions ``im`` already resolved."""
    wanted = (
        tuple(quantities)
        if quantities is not None
        else tuple(q for q in IM_QUANTITIES if q != "delta_y2" or determinant)
    )
    unknown = [q for q in wanted if q != "condition" and q not in im.fns]
    if unknown:
        raise MonitorError(
            f"monitor: no IM indicator {unknown[0]!r} (known: {', '.join(IM_QUANTITIES)}; delta_y2 "
            "only with determinant)"
        )
    needed = [q for q in im.fns if q in wanted or (q in ("omega_s", "darctan") and "condition" in wanted)]
    values = model.parameter_values
    shape = _shape({k: v for k, v in signals.items() if k in im.names})
    missing = [nm for nm in im.names if nm not in signals and nm not in values]
    if missing:
        raise MonitorError(f"monitor: the IM indicators of {model.name!r} need the signal {missing[0]!r}")
    args = [np.asarray(signals[nm], dtype=float) if nm in signals else values[nm] for nm in im.names]
    with np.errstate(all="ignore"):  # numpy values: a vanishing flux gives NaN, never 0
        if len(shape) != 1 or shape[0] <= chunk:
            out = {k: _full(im.fns[k](*args), shape) for k in needed}
        else:  # in blocks: bounded temporaries
            full = [np.broadcast_to(a, shape) if isinstance(a, np.ndarray) else a for a in args]
            out = {k: np.empty(shape, dtype=np.float64) for k in needed}
            for a in range(0, shape[0], chunk):
                sl = slice(a, min(a + chunk, shape[0]))
                part = [v[sl] if isinstance(v, np.ndarray) else v for v in full]
                for k in needed:
                    out[k][sl] = im.fns[k](*part)
        if "condition" in wanted:
            out["condition"] = out["darctan"] + out["omega_s"]
    return {k: out[k] for k in wanted}


def voltage_frequency(v_sa: Any, v_sb: Any, filt: DerivativeFilter) -> FloatArray:
    """``omega_s_v``: the angular velocity of the stator voltage vector, ``d/dt atan2(v_sb, v_sa)``, with the
    values and derivatives of the voltages from the derivative filter ``filt`` (NaN where the voltage is 0)."""
    v, d = filt.run(np.stack([np.asarray(v_sa, dtype=float), np.asarray(v_sb, dtype=float)], axis=1))
    with np.errstate(all="ignore"):
        return np.asarray(_angle_speed()(v[:, 0], v[:, 1], d[:, 0], d[:, 1]), dtype=float)


# ---------------------------------------------------------------------------------------------- windowed measure
@dataclass(frozen=True, eq=False)
class _Windowed:
    """The rows of the numeric observability matrix the windowed measure uses, and how to evaluate them."""

    rows: str
    order: int
    scale: FloatArray
    prepared: tuple[Any, ...]


def _windowed(model: Model) -> _Windowed | str:
    """The windowed measure's set-up for ``model``, or the reason why it cannot be evaluated: the program is
    cached on the model's structure, the scale (nominal values) and the parameter values are ``model``'s."""
    w = _windowed_parts(model)
    if isinstance(w, str):
        return w
    scale = np.array([v.nominal for v in model.states], dtype=float)
    return dataclasses.replace(w, scale=scale, prepared=(*w.prepared[:-1], model.parameter_array()))


@structure_cached()
def _windowed_parts(model: Model) -> _Windowed | str:
    from .observability.measures import _prepare

    n, ny = model.n, len(model.outputs)
    if ny == 0:
        return "the model has no outputs"
    K = -(-n // ny) - 1
    if K > 2:
        return (
            f"it needs the output derivatives up to order {K} and so the inputs' derivatives up to order "
            f"{K - 1}; the monitor takes at most the first from its derivative filter"
        )
    rows = " ".join(f"{o}:{j}" for j in range(K + 1) for o in model.output_names)
    x0 = np.array([[v.nominal for v in model.states]])
    ud0 = np.zeros((1, len(model.input_names), K + 1))
    try:
        prepared = _prepare(model, x0, ud0, None, rows, None)
    except DriveObsError as exc:  # e.g. a function the numeric engine does not evaluate
        return f"the numeric observability matrix of {model.name!r} cannot be evaluated: {exc}"
    scale = np.array([v.nominal for v in model.states], dtype=float)
    return _Windowed(rows, K, scale, prepared)


def _scaled_gram(O: FloatArray, scale: FloatArray) -> FloatArray:
    """``O^T O`` of each sample's matrix ``(N, r, n)`` with columns times ``scale`` and rows of unit norm."""
    A = O * scale[None, None, :]
    norm = np.sqrt(np.sum(A * A, axis=2, keepdims=True))
    A = np.divide(A, norm, out=np.zeros_like(A), where=norm > 0)
    return np.matmul(A.transpose(0, 2, 1), A)


def _sqrt_lambda_min(G: FloatArray) -> FloatArray:
    """``sqrt(max(lambda_min, 0))`` of symmetric matrices ``(N, n, n)``."""
    lam = np.linalg.eigvalsh(G)[:, 0]
    return np.sqrt(np.maximum(lam, 0.0))


def _window_matrices(w: _Windowed, model: Model, X: FloatArray, U: FloatArray, dU: FloatArray | None) -> FloatArray:
    from .errors import AnalysisError
    from .observability.measures import observability_matrices

    N = X.shape[0]
    UD = np.zeros((N, len(model.input_names), w.order + 1))
    if len(model.input_names):
        UD[:, :, 0] = U
        if w.order >= 2 and dU is not None:
            UD[:, :, 1] = dU
    try:
        return observability_matrices(model, X, UD, rows=w.rows)
    except AnalysisError as exc:
        raise MonitorError(f"monitor: the windowed measure of {model.name!r}: {exc}") from None


# ---------------------------------------------------------------------------------------------- flag
def flag_runs(flag: Any) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The runs of samples where a 0/1 flag is 1 (NaN counts as 0): index arrays ``(starts, stops)``, each
    run being ``flag[starts[j]:stops[j]]``."""
    f = np.concatenate([[0], (np.asarray(flag, dtype=float) > 0.5).astype(np.int8), [0]])
    edges = np.diff(f)
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def flag_spans(t: Any, flag: Any) -> list[tuple[float, float]]:
    """The spans ``(t_raise, t_lower)`` where a 0/1 flag is 1; a span still open at the end ends at ``t[-1]``.

    Samples where the flag is undefined (NaN) are not raised; ``flag_spans(t, np.isnan(flag))`` gives the
    spans where it is undefined."""
    tt = np.asarray(t, dtype=float)
    up, down = flag_runs(flag)
    return [(float(tt[a]), float(tt[b]) if b < tt.size else float(tt[-1])) for a, b in zip(up, down, strict=True)]


@njit(cache=True, error_model="numpy")
def _flag_step(
    state: FloatArray,
    q: float,
    s: float,
    a: float,
    threshold: float,
    release: float,
    w_threshold: float,
    w_release: float,
) -> tuple[float, float]:  # pragma: no cover - compiled
    """One sample of the flag: ``state = [m, raised]`` (``m`` NaN before the first defined ``q``; ``raised``
    -1 before the first defined sample, else 0 or 1) is updated in place; returns ``(level, flag)``.

    ``level = sqrt(m)``, ``m = a m + (1 - a) q^2`` (``m = q^2`` at the first defined ``q``; an undefined ``q``
    leaves ``m`` and gives a NaN level). The flag is raised when every defined indicator is low
    (``level < threshold``, ``s < w_threshold``), lowered when one is high (``level > release``,
    ``s > w_release``), kept in between; NaN (undefined, the state kept) when none is defined."""
    r = math.nan
    if math.isfinite(q):
        if math.isnan(state[0]):
            state[0] = q * q
        else:
            state[0] = a * state[0] + (1.0 - a) * (q * q)
        r = math.sqrt(state[0])
    have_q = math.isfinite(r)
    have_s = math.isfinite(s)
    if not (have_q or have_s):
        return r, math.nan
    low = (not have_q or r < threshold) and (not have_s or s < w_threshold)
    high = (have_q and r > release) or (have_s and s > w_release)
    if state[1] < 0.0:
        state[1] = 1.0 if low else 0.0
    elif state[1] > 0.5:
        if high:
            state[1] = 0.0
    elif low:
        state[1] = 1.0
    return r, state[1]


@njit(cache=True, error_model="numpy")
def _flag_run(
    q: FloatArray,
    s: FloatArray,
    a: float,
    threshold: float,
    release: float,
    w_threshold: float,
    w_release: float,
    out_rms: FloatArray,
    out_flag: FloatArray,
) -> None:  # pragma: no cover - compiled
    """:func:`_flag_step` over whole signals (``s`` NaN where there is no windowed measure)."""
    state = np.array([math.nan, -1.0])
    for k in range(q.shape[0]):
        r, f = _flag_step(state, q[k], s[k], a, threshold, release, w_threshold, w_release)
        out_rms[k] = r
        out_flag[k] = f


def flag_levels(q: Any, config: MonitorConfig, s: Any = None) -> tuple[FloatArray, FloatArray]:
    """The RMS level of ``q`` and the flag (1 raised, 0 lowered, NaN undefined) for ``config``, with the
    windowed measure ``s`` (optional)."""
    qq = np.ascontiguousarray(np.asarray(q, dtype=np.float64))
    ss = np.full_like(qq, math.nan) if s is None else np.ascontiguousarray(np.asarray(s, dtype=np.float64))
    r = np.empty_like(qq)
    flag = np.empty_like(qq)
    _flag_run(
        qq,
        ss,
        config.rms_pole,
        config.threshold,
        config.release_level,
        config.window_threshold,
        config.window_release_level,
        r,
        flag,
    )
    return r, flag


class _Spans:
    """Spans where a condition held, built sample by sample (``(t_start, t_first_sample_without)``)."""

    __slots__ = ("closed", "start", "t_last")

    def __init__(self) -> None:
        self.closed: list[tuple[float, float]] = []
        self.start: float | None = None
        self.t_last: float | None = None

    def update(self, t: float, on: bool) -> None:
        if on and self.start is None:
            self.start = t
        elif not on and self.start is not None:
            self.closed.append((self.start, t))
            self.start = None
        self.t_last = t

    def spans(self) -> list[tuple[float, float]]:
        out = list(self.closed)
        if self.start is not None and self.t_last is not None:
            out.append((self.start, self.t_last))
        return out


# ---------------------------------------------------------------------------------------------- units
#: SI unit of every indicator the monitor computes
INDICATOR_UNITS = {
    "i_sd": "A",
    "i_sq": "A",
    "i_f": "A",
    "di_sd": "A/s",
    "di_sq": "A/s",
    "di_f": "A/s",
    "psi_Od": "Wb",
    "psi_Oq": "Wb",
    "theta_O": "rad",
    "omega_O": "rad/s",
    "omega_minus_omega_O": "rad/s",
    "delta": "SI",
    "omega_s": "rad/s",
    "omega_s_v": "rad/s",
    "darctan": "rad/s",
    "condition": "rad/s",
    "delta_y2": "SI",
    "omega_r": "rad/s",
    "T_m": "N m",
    "indicator": "rad/s",
    "flag": "1",
    "sigma_min": "1",
    "sigma_window": "1",
}


# ---------------------------------------------------------------------------------------------- online
class ObservabilityMonitor:
    """Observability indicators updated one sample at a time (fixed memory, causal).

    Parameters
    ----------
    model
        The observer's model: a synchronous or an induction machine that declares its roles (its ``[flux]``
        table, :mod:`driveobs.flux`: the states are found through them and the stator voltages through the
        equations, never by their names). A model without a ``[flux]`` table has no machine indicators: the
        flag watches its windowed measure alone (refused, :class:`MonitorError`, when there is none).
    config
        Settings (sample time, derivative source, flag levels, injection, windowed measure).
    determinant
        Also evaluate the rotor-frame determinant ``Delta`` (synchronous machines with constant speed).

    Examples
    --------
    >>> mon = ObservabilityMonitor(get_machine("spmsm"), MonitorConfig(Ts=1e-4))  # doctest: +SKIP
    >>> out = mon.update(0.0, x={"i_sa": 1.0, ...}, u={"v_sa": 0.0, ...})           # doctest: +SKIP
    >>> out["omega_minus_omega_O"], out["flag"]                                       # doctest: +SKIP
    """

    def __init__(self, model: Model, config: MonitorConfig, *, determinant: bool = True) -> None:
        self.model = model
        self.config = config
        self.filter = config.filter
        self._determinant = determinant
        self._skipped: dict[str, str] = {}
        self._ro = _monitored_roles(model)
        #: the kind of the model's declared roles; ``None``: no roles, the windowed measure alone
        self.kind: Kind | None = None if self._ro is None else self._ro.kind
        if self._ro is None:
            self._skipped.update(_no_roles_skipped(model))
        elif self.kind == "synchronous":
            self._sm = _synchronous(model, determinant)
            self._skipped.update(self._sm.skipped)
        else:
            self._im = _induction(model, determinant)
            if config.derivatives == "filter":
                self._gain = _darctan_gain(model)
        w = _windowed(model) if config.windowed else "windowed = false in the configuration"
        self._win: _Windowed | None = w if isinstance(w, _Windowed) else None
        if isinstance(w, str):
            if self._ro is None:
                raise MonitorError(f"monitor: {_no_roles_reason(model)}; and no windowed measure: {w}")
            self._skipped["sigma_min, sigma_window"] = w
        if config.derivatives == "model":
            self._kernels = compile_model(model)
        self._params = model.parameter_values
        self.reset()

    @property
    def indicator_name(self) -> str:
        """The instantaneous indicator the flag watches: ``omega_minus_omega_O``, ``condition`` or (no
        observability vector) ``sigma_window`` alone."""
        if self.kind == "induction":
            return "condition"
        return "omega_minus_omega_O" if self.kind == "synchronous" and self._sm.vector is not None else "sigma_window"

    def reset(self) -> None:
        """Forget every sample (filters, RMS, window and flag)."""
        if self.kind == "synchronous":
            names = ["i_sd", "i_sq", *self._sm.rotor, "omega"]
        elif self.kind == "induction":
            names = ["psi_ra", "psi_rb", "omega_e", "v_sa", "v_sb"]  # the filter's channels (labels)
        else:
            names = []
        self._filt = _OnlineFilter(self.filter, names)
        self._ufilt = _OnlineFilter(self.filter, list(self.model.input_names))
        self._state = np.array([math.nan, -1.0])
        self._ring: list[FloatArray] = []
        self._raised = _Spans()
        self._undefined = _Spans()
        self._raised_now = False

    @property
    def flag(self) -> bool:
        """Whether "observability not guaranteed" is raised now."""
        return self._raised_now

    @property
    def spans(self) -> list[tuple[float, float]]:
        """Closed spans where the flag was raised, plus the open one (ending at the last sample)."""
        return self._raised.spans()

    @property
    def undefined_spans(self) -> list[tuple[float, float]]:
        """Spans where the flag was undefined (every indicator it watches undefined)."""
        return self._undefined.spans()

    def update(
        self, t: float, x: Mapping[str, float], u: Mapping[str, float], y: Mapping[str, float] | None = None
    ) -> dict[str, float]:
        """Process one sample.

        Parameters
        ----------
        t
            Time, s.
        x
            The observer's estimate (or the true state) of every state of the model, by name.
        u
            Every input of the model (voltages), by name.
        y
            Measured outputs by output name (default: taken from ``x``); the synchronous machines' rotor
            frame currents use the measured currents (the outputs that measure the current states).

        Returns
        -------
        dict
            The indicators at ``t`` (see the module docstring; NaN where undefined), ``indicator`` (the RMS
            level) and ``flag`` (1 raised, 0 lowered, NaN undefined).
        """
        try:
            xs = {s: float(x[s]) for s in self.model.state_names}
            us = {s: float(u[s]) for s in self.model.input_names}
        except KeyError as exc:
            raise MonitorError(f"monitor: the sample has no value for {exc.args[0]!r}") from None
        ys = {o: float(y[o]) for o in self.model.output_names if y is not None and o in y}
        q = math.nan
        out: dict[str, float] = {}
        if self.kind == "synchronous":
            out = self._update_sm(xs, us, ys)
            q = out.get("omega_minus_omega_O", math.nan)
        elif self.kind == "induction":
            out = self._update_im(xs, us)
            q = out.get("condition", math.nan)
        s = math.nan
        if self._win is not None:
            s = self._update_window(xs, us, out)
        r, f = _flag_step(
            self._state,
            q,
            s,
            self.config.rms_pole,
            self.config.threshold,
            self.config.release_level,
            self.config.window_threshold,
            self.config.window_release_level,
        )
        self._raised_now = f == 1.0
        self._raised.update(float(t), f == 1.0)
        self._undefined.update(float(t), math.isnan(f))
        out["indicator"] = r
        out["flag"] = f
        return out

    def _update_window(self, xs: dict[str, float], us: dict[str, float], out: dict[str, float]) -> float:
        from .observability.measures import _run

        w = self._win
        assert w is not None
        arr, _, _, K, rowsel, _, p = w.prepared
        X = np.array([[xs[n] for n in self.model.state_names]])
        UD = np.zeros((1, len(self.model.input_names), K + 1))
        if len(self.model.input_names):
            U = [us[n] for n in self.model.input_names]
            UD[0, :, 0] = U
            _, dU = self._ufilt.update(U)
            if K >= 2:
                UD[0, :, 1] = dU
        if not np.all(np.isfinite(X)) or not np.all(np.isfinite(UD)):
            raise MonitorError("monitor: the windowed measure needs finite states and inputs")
        O, _, _ = _run(arr, X, UD, K, rowsel, np.ones(self.model.n), p, 1, store=True, svd=False)
        C = _scaled_gram(O, w.scale)
        out["sigma_min"] = float(_sqrt_lambda_min(C)[0])
        self._ring.append(C[0])
        if len(self._ring) > self.config.window_samples:
            self._ring.pop(0)
        G = np.sum(np.stack(self._ring), axis=0)[None] / len(self._ring)
        s = float(_sqrt_lambda_min(G)[0])
        out["sigma_window"] = s
        return s

    def _update_sm(self, xs: dict[str, float], us: dict[str, float], ys: dict[str, float]) -> dict[str, float]:
        ro, rotor = self._ro, self._sm.rotor
        assert ro is not None
        theta, omega = xs[ro.angle], xs[ro.speed]
        a, b = ro.stator
        pd_, pq_ = park(_current(ro, a, xs, ys), _current(ro, b, xs, ys), theta)
        i_d, i_q = float(pd_), float(pq_)
        i_r = [float(_current(ro, n, xs, ys)) for n in rotor]
        if self.config.derivatives == "filter":
            v, d = self._filt.update([i_d, i_q, *i_r, omega])
            sig = {"i_sd": v[0], "i_sq": v[1], "di_sd": d[0], "di_sq": d[1], "omega": v[-1]}
            for j, n in enumerate(rotor):
                sig.update({n: v[2 + j], derivative_name(n): d[2 + j]})
        else:
            k = self._kernels
            X = np.array([xs[n] for n in self.model.state_names])
            U = np.array([us[n] for n in self.model.input_names])
            F = k.f(X, U, k.params)
            col = {n: j for j, n in enumerate(self.model.state_names)}
            ad_, aq_ = park_derivative(F[col[a]], F[col[b]], i_d, i_q, theta, omega)
            sig = {"i_sd": i_d, "i_sq": i_q, "di_sd": float(ad_), "di_sq": float(aq_), "omega": omega}
            for j, n in enumerate(rotor):
                sig.update({n: i_r[j], derivative_name(n): float(F[col[n]])})
        out = {k: float(v) for k, v in sig.items() if k != "omega"}
        if self._sm.vector is not None:
            # numpy scalars: a vanishing Psi_O gives NaN for omega_O (undefined), as in the batch path
            res = _sm_evaluate(self._sm, self.model, {k: np.float64(v) for k, v in sig.items()})
            out.update({k: float(v) for k, v in res.items()})
        return out

    def _update_im(self, xs: dict[str, float], us: dict[str, float]) -> dict[str, float]:
        ro = self._ro
        assert ro is not None
        res = _im_evaluate(self._im, self.model, {**xs, **us}, self._determinant, None)
        out = {k: float(v) for k, v in res.items()}
        (pa, pb), (va, vb) = ro.rotor_flux, ro.voltages
        v_, d_ = self._filt.update([xs[pa], xs[pb], xs[ro.speed], us[va], us[vb]])
        v, d = np.array(v_), np.array(d_)  # numpy scalars: a zero flux gives nan, as in the batch path
        speed = _angle_speed()
        with np.errstate(all="ignore"):
            out["omega_s_v"] = float(speed(v[3], v[4], d[3], d[4]))
            if self.config.derivatives == "filter":
                out["omega_s"] = float(speed(v[0], v[1], d[0], d[1]))
                gain = self._gain.fn(v[2], *[self._params[p] for p in self._gain.params])
                out["darctan"] = float(gain * d[2])
                out["condition"] = out["darctan"] + out["omega_s"]
        return out

    def summary(self) -> dict[str, Any]:
        """The flag's settings and spans, for ``summary.json``."""
        return _summary(
            self.config,
            self.filter,
            self.indicator_name,
            self.spans,
            self.undefined_spans,
            None,
            self._skipped,
            self._win,
        )


def _summary(
    config: MonitorConfig,
    filt: DerivativeFilter,
    indicator: str,
    spans: list[tuple[float, float]],
    undefined: list[tuple[float, float]],
    duration: float | None,
    skipped: Mapping[str, str],
    win: _Windowed | None,
    undefined_samples: int | None = None,
) -> dict[str, Any]:
    raised = sum(b - a for a, b in spans)
    out: dict[str, Any] = {
        "flag": "observability not guaranteed",
        "indicator": indicator,
        "level": f"RMS of {indicator} over tau" if indicator != "sigma_window" else "sigma_window",
        "rule": (
            "raised when every defined indicator is low (RMS of the instantaneous indicator < threshold, "
            "sigma_window < window_threshold), lowered when one is high (> release, > window_release); "
            "undefined where none is defined"
        ),
        "threshold": config.threshold,
        "release": config.release_level,
        "tau": config.tau,
        "unit": "rad/s",
        "derivatives": config.derivatives,
        "filter": filt.describe() if config.derivatives == "filter" else None,
        "injection_frequency": config.injection_frequency,
        "filter_bandwidth_choice": config.bandwidth_choice,
        "windowed_measure": None
        if win is None
        else {
            "rows": win.rows,
            "window_samples": config.window_samples,
            "window_s": config.window_samples * config.Ts,
            "threshold": config.window_threshold,
            "release": config.window_release_level,
            "meaning": "sqrt of the smallest eigenvalue of the mean of O^T O over the window (columns times the "
            "states' nominal values, rows of unit norm); necessary for the state to be seen",
        },
        "necessary_sufficient": {
            **({indicator: "sufficient (not necessary)"} if indicator != "sigma_window" else {}),
            "sigma_min": "sufficient (full-order rank condition)",
            "sigma_window": "necessary (a direction invisible to every row of the window is not corrected)",
        },
        "skipped": dict(skipped),
        "spans": [[a, b] for a, b in spans],
        "n_spans": len(spans),
        "raised_time": raised,
        "undefined": {
            "spans": [[a, b] for a, b in undefined],
            "n_spans": len(undefined),
            "time": sum(b - a for a, b in undefined),
        },
    }
    if undefined_samples is not None:
        out["undefined"]["samples"] = undefined_samples
    if duration:
        out["raised_fraction"] = raised / duration
    return out


def flag_summary(
    config: MonitorConfig,
    indicator: str,
    t: Any,
    flag: Any,
    skipped: Mapping[str, str] | None = None,
    win: _Windowed | None = None,
) -> dict[str, Any]:
    """The flag's settings, spans, undefined spans and raised fraction (for ``summary.json``) from its values
    over the sample times ``t`` (1 raised, 0 lowered, NaN undefined; :func:`flag_levels`)."""
    tt = np.asarray(t, dtype=float)
    f = np.asarray(flag, dtype=float)
    undefined = np.isnan(f)
    return _summary(
        config,
        config.filter,
        indicator,
        flag_spans(tt, f),
        flag_spans(tt, undefined),
        float(tt[-1] - tt[0]),
        dict(skipped or {}),
        win,
        int(np.count_nonzero(undefined)),
    )


# ---------------------------------------------------------------------------------------------- batch
@dataclass(frozen=True, eq=False)
class MonitorResult:
    """The indicators over a recording.

    Attributes
    ----------
    t
        Sample times, s.
    indicators
        Name -> values (see the module docstring; NaN where undefined), plus ``indicator`` (RMS level) and
        ``flag`` (1 raised, 0 lowered, NaN undefined).
    units
        Name -> SI unit.
    spans
        Where the flag is raised, ``[(t_raise, t_lower), ...]`` (s).
    summary
        The flag's settings and spans (for ``summary.json``).
    """

    t: FloatArray
    indicators: dict[str, FloatArray]
    units: dict[str, str]
    spans: list[tuple[float, float]]
    summary: dict[str, Any]
    prefix: str = "obs_"

    def channels(self) -> tuple[dict[str, FloatArray], dict[str, str], dict[str, int]]:
        """The indicators as recording channels ``<prefix><name>``, which hold finite numbers only: the flag
        is 1 (raised), 0 (lowered) or -1 (undefined, its third state); an indicator undefined (NaN) at some
        samples is not made a channel (never filled with 0): it is returned in the third dict, name ->
        number of undefined samples (:attr:`indicators` keeps it, with its NaN)."""
        ch: dict[str, FloatArray] = {}
        left: dict[str, int] = {}
        for k, v in self.indicators.items():
            a = np.asarray(v, dtype=float)
            if k == "flag":
                a = np.where(np.isnan(a), -1.0, a)
            bad = int(np.count_nonzero(~np.isfinite(a)))
            if bad:
                left[k] = bad
            else:
                ch[f"{self.prefix}{k}"] = a
        return ch, {name: self.units.get(name[len(self.prefix) :], "") for name in ch}, left

    def apply(self, recording: Recording) -> Recording:
        """``recording`` with the indicator channels and ``metadata["observability_flag"]`` added (the summary,
        with ``not_written``: the indicators left out because they are undefined somewhere, and where)."""
        ch, units, left = self.channels()
        meta = dict(self.summary)
        meta["flag_channel"] = "1 raised, 0 lowered, -1 undefined"
        meta["not_written"] = {
            k: {
                "undefined_samples": n,
                "spans": [list(s) for s in flag_spans(self.t, ~np.isfinite(self.indicators[k]))][:20],
            }
            for k, n in left.items()
        }
        return recording.with_channels(ch, units).with_metadata(observability_flag=meta)


def _signals(
    recording: Recording, model: Model, estimate: Estimate | None, measured: Mapping[str, str] | None
) -> tuple[dict[str, FloatArray], dict[str, FloatArray], dict[str, FloatArray]]:
    if estimate is not None:
        if tuple(estimate.state_names) != model.state_names:
            raise MonitorError(f"monitor: the estimate's states {estimate.state_names} are not those of {model.name!r}")
        if estimate.x_hat.shape[0] != len(recording):
            raise MonitorError("monitor: the estimate and the recording have different numbers of samples")
        x = {s: np.asarray(estimate.x_hat[:, j], dtype=float) for j, s in enumerate(model.state_names)}
    else:
        x = {s: np.asarray(recording.channel(s), dtype=float) for s in model.state_names}
    u = {s: np.asarray(recording.channel(s), dtype=float) for s in model.input_names}
    meas = dict(measured or {})
    if not meas:
        names = recording.metadata.get("measurements")
        outs = recording.metadata.get("outputs")
        if isinstance(names, list) and isinstance(outs, list) and len(names) == len(outs):
            meas = {o: c for o, c in zip(outs, names) if o in model.output_names and c in recording}
    # the outputs that are recorded (their measurement); the others are taken from the states where needed
    y = {
        o: np.asarray(recording.channel(meas.get(o, o)), dtype=float)
        for o in model.output_names
        if meas.get(o, o) in recording
    }
    return x, u, y


def _sliding_mean(C: FloatArray, n_w: int) -> FloatArray:
    """Mean of ``C[k - n_w + 1 .. k]`` (fewer at the start) for every ``k``: causal sliding window."""
    S = np.cumsum(C, axis=0)
    G = S.copy()
    G[n_w:] -= S[:-n_w]
    counts = np.minimum(np.arange(1, C.shape[0] + 1), n_w).astype(float)
    return G / counts[:, None, None]


def _windowed_batch(
    win: _Windowed, model: Model, X: FloatArray, U: FloatArray, dU: FloatArray | None, n_w: int, chunk: int = 1 << 15
) -> tuple[FloatArray, FloatArray]:
    """``sigma_min`` and ``sigma_window`` at every sample, in blocks of ``chunk`` samples (each block
    re-reads the ``n_w - 1`` samples before it: bounded memory, the same windows)."""
    N = X.shape[0]
    s_min = np.empty(N)
    s_win = np.empty(N)
    for a in range(0, N, chunk):
        b = min(a + chunk, N)
        a0 = max(0, a - n_w + 1)  # a full window before the block (or the recording's start, where they are short)
        C = _scaled_gram(_window_matrices(win, model, X[a0:b], U[a0:b], None if dU is None else dU[a0:b]), win.scale)
        s_min[a:b] = _sqrt_lambda_min(C[a - a0 :])
        s_win[a:b] = _sqrt_lambda_min(_sliding_mean(C, n_w)[a - a0 :])
    return s_min, s_win


def monitor_recording(
    recording: Recording,
    model: Model,
    config: MonitorConfig | None = None,
    *,
    estimate: Estimate | None = None,
    measured: Mapping[str, str] | None = None,
    determinant: bool = True,
) -> MonitorResult:
    """Run the monitor over a whole recording (same results as :class:`ObservabilityMonitor` fed sample by
    sample, up to rounding).

    Parameters
    ----------
    recording
        Uniformly sampled; holds the inputs, the measured outputs and (unless ``estimate``) the states.
    model
        The observer's model (see :class:`ObservabilityMonitor`).
    config
        Settings (default: ``MonitorConfig(Ts)`` with the recording's sample time).
    estimate
        The EKF's estimate of ``model``'s states; without it the recording's (true) states are used.
    measured
        Output name -> channel of its measurement (default: ``metadata["measurements"]`` of a simulated
        recording, else the output's own name).
    """
    t = recording.t
    if len(t) < 2:
        raise MonitorError("monitor: the recording needs at least two samples")
    Ts = float(t[1] - t[0])
    if np.max(np.abs(np.diff(t) - Ts)) > 1e-6 * Ts:
        raise MonitorError("monitor: the recording must be uniformly sampled")
    cfg = config if config is not None else MonitorConfig(Ts=Ts)
    if abs(cfg.Ts - Ts) > 1e-9 * Ts:
        raise MonitorError(f"monitor: config.Ts = {cfg.Ts!r} s but the recording is sampled every {Ts!r} s")
    ro = _monitored_roles(model)
    filt = cfg.filter
    x, u, y = _signals(recording, model, estimate, measured)
    ind: dict[str, FloatArray] = {}
    skipped: dict[str, str] = {}
    q, name = np.full(t.shape, math.nan), "sigma_window"
    with np.errstate(all="ignore"):
        if ro is None:
            skipped.update(_no_roles_skipped(model))
        elif ro.kind == "synchronous":
            q, name = _recording_sm(model, ro, cfg, x, u, y, determinant, ind, skipped)
        else:
            _recording_im(model, ro, cfg, x, u, determinant, ind)
            q, name = ind["condition"], "condition"
    w = _windowed(model) if cfg.windowed else "windowed = false in the configuration"
    win = w if isinstance(w, _Windowed) else None
    if isinstance(w, str):
        if ro is None:
            raise MonitorError(f"monitor: {_no_roles_reason(model)}; and no windowed measure: {w}")
        skipped["sigma_min, sigma_window"] = w
    s = None
    if win is not None:
        X = np.stack([x[n] for n in model.state_names], axis=1)
        U = np.stack([u[n] for n in model.input_names], axis=1) if model.input_names else np.zeros((t.size, 0))
        dU = filt.run(U)[1] if win.order >= 2 and model.input_names else None
        ind["sigma_min"], s = _windowed_batch(win, model, X, U, dU, cfg.window_samples)
        ind["sigma_window"] = s
    rms, flag = flag_levels(q, cfg, s)
    ind["indicator"] = rms
    ind["flag"] = flag
    spans = flag_spans(t, flag)
    summary = flag_summary(cfg, name, t, flag, skipped, win)
    summary["source"] = "estimate" if estimate is not None else "recording states"
    return MonitorResult(t.copy(), ind, _units(list(ind), ro), spans, summary, cfg.prefix)


def _recording_sm(
    model: Model,
    ro: _Roles,
    cfg: MonitorConfig,
    x: Mapping[str, FloatArray],
    u: Mapping[str, FloatArray],
    y: Mapping[str, FloatArray],
    determinant: bool,
    ind: dict[str, FloatArray],
    skipped: dict[str, str],
) -> tuple[FloatArray, str]:
    """The synchronous machine's indicators over a recording (into ``ind``); returns the watched ``q``."""
    sm = _synchronous(model, determinant)
    skipped.update(sm.skipped)
    if cfg.derivatives == "filter":
        a, b = ro.stator
        i_d, i_q = park(_current(ro, a, x, y), _current(ro, b, x, y), x[ro.angle])
        cols = [i_d, i_q, *(_current(ro, n, x, y) for n in sm.rotor), x[ro.speed]]
        v, d = cfg.filter.run(np.stack(cols, axis=1))
        sig = {"i_sd": v[:, 0], "i_sq": v[:, 1], "di_sd": d[:, 0], "di_sq": d[:, 1], "omega": v[:, -1]}
        for j, n in enumerate(sm.rotor):
            sig.update({n: v[:, 2 + j], derivative_name(n): d[:, 2 + j]})
    else:
        sig = model_signals(model, x, u, y)
    ind.update({k: np.asarray(v_, dtype=float) for k, v_ in sig.items() if k != "omega"})
    if sm.vector is None:
        return np.full(np.shape(sig["omega"]), math.nan), "sigma_window"
    ind.update(_sm_evaluate(sm, model, sig))
    return ind["omega_minus_omega_O"], "omega_minus_omega_O"


def _recording_im(
    model: Model,
    ro: _Roles,
    cfg: MonitorConfig,
    x: Mapping[str, FloatArray],
    u: Mapping[str, FloatArray],
    determinant: bool,
    ind: dict[str, FloatArray],
) -> None:
    """The induction machine's indicators over a recording (into ``ind``)."""
    filt = cfg.filter
    ind.update(induction_indicators(model, {**x, **u}, determinant=determinant))
    ind["omega_s_v"] = voltage_frequency(u[ro.voltages[0]], u[ro.voltages[1]], filt)
    if cfg.derivatives == "filter":
        (pa, pb), params = ro.rotor_flux, model.parameter_values
        v, d = filt.run(np.stack([x[pa], x[pb], x[ro.speed]], axis=1))
        ind["omega_s"] = np.asarray(_angle_speed()(v[:, 0], v[:, 1], d[:, 0], d[:, 1]), dtype=float)
        g = _darctan_gain(model)
        ind["darctan"] = np.asarray(g.fn(v[:, 2], *[params[p] for p in g.params]) * d[:, 2], dtype=float)
        ind["condition"] = ind["darctan"] + ind["omega_s"]
