"""What drives a simulated machine: imposed speed, input profiles, open-loop voltage sources, PI controllers,
and high-frequency injection on set-points.

Drivers (open loop, evaluated vectorised on the control grid before the compiled loop runs):

- :class:`ImposedSpeed` -- the shaft is driven by an external machine: the speed state is overwritten from a
  profile at every integrator stage and the angle integrates it (the paper's WRSM study, section 5.1);
  :class:`ImposedState` does the same for any state (e.g. the load-torque state ``T_l`` of a ``*_mech``
  model, so that its mechanics are driven by a load-torque profile).
- :class:`InputProfile` -- an input follows a profile (e.g. the load torque ``T_l`` of ``im_plant``, or a
  constant field voltage).
- :class:`VoltageSource` -- a rotating stator-voltage vector ``V(t) [cos phi, sin phi]`` with
  ``dphi/dt = 2 pi f(t)``; :func:`v_over_f` builds the V/f law with resistance boost (the paper's IM study,
  section 5.2).

Controllers (run inside the compiled loop at the control sample time ``Ts``, output held until the next
sample):

- :class:`CurrentPI` -- dq current PI controllers fed back with the true rotor position (Park with the true
  ``theta``), circular voltage limit, anti-windup by clamping or back-calculation, optional decoupling
  (feed-forward of the speed cross terms from the controller's own ``L_d``, ``L_q``, ``M_f``, ``psi_r``).
- :class:`FieldPI` -- a PI on one current (by default the WRSM field current ``i_f`` with voltage ``v_f``),
  with a voltage range and the same anti-windup.

:class:`Injection` adds a signal (e.g. ``Sinusoid(0.5, 1000, windows=((1, 1.5), (4.5, 5)))``) to any
set-point (``i_d_ref``, ``i_q_ref``, ``i_f_ref``) or to an open-loop input.

Controller gains and parameters are the scenario's, never read from the model's equations.

Every class here follows the piece protocol of :mod:`.assembly` (``role``, ``bind``, ``describe``); the
controllers' compiled laws :func:`current_pi_step` and :func:`field_pi_step` have the fixed step signature
of :class:`~.assembly.LoopStep`, so another controller (e.g. one fed by an observer's estimate) is another
class with its own step, not a branch of the loop.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from ..frames import park
from .assembly import Assembly, Channel, LoopStep, Piece, Role
from .profiles import Profile, ProfileLike, SimulationError, Sinusoid, _finite, as_profile

__all__ = [
    "AntiWindup",
    "Controller",
    "CurrentPI",
    "Driver",
    "FieldPI",
    "ImposedSpeed",
    "ImposedState",
    "Injection",
    "InputProfile",
    "VfAmplitude",
    "VoltageSource",
    "current_pi_step",
    "field_pi_step",
    "imc_gains",
    "v_over_f",
]

FloatArray = NDArray[np.float64]
#: how a PI controller stops its integrator from winding up at the voltage limit
AntiWindup = Literal["clamping", "back_calculation"]
_AW_CODES = {"clamping": 0.0, "back_calculation": 1.0}


def _gain(where: str, value: Any, *, positive: bool = False) -> float:
    v = _finite(where, value)
    if v < 0 or (positive and v == 0):
        raise SimulationError(f"{where}: must be {'positive' if positive else 'non-negative'}, got {v!r}")
    return v


def _limit(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise SimulationError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if math.isnan(v) or v <= 0:
        raise SimulationError(f"{where}: must be positive (inf for no limit), got {v!r}")
    return v


def _aw(where: str, value: str) -> str:
    if value not in _AW_CODES:
        raise SimulationError(f"{where}: unknown anti-windup {value!r} (one of {', '.join(_AW_CODES)})")
    return value


def imc_gains(L: float, R: float, bandwidth: float) -> tuple[float, float]:
    """PI gains of an ``R-L`` current loop by internal-model control: ``k_p = L w_c``, ``k_i = R w_c``.

    Parameters
    ----------
    L, R
        The controller's inductance (H) and resistance (ohm) of the loop.
    bandwidth
        Closed-loop bandwidth ``w_c``, rad/s (keep ``w_c Ts`` well below 1).

    Returns
    -------
    k_p, k_i
        In V/A and V/(A s).
    """
    L = _gain("imc_gains: L", L, positive=True)
    R = _gain("imc_gains: R", R)
    w = _gain("imc_gains: bandwidth", bandwidth, positive=True)
    return L * w, R * w


# ---------------------------------------------------------------------------------------------- drivers
class _ProfileDriver:
    """A driver that makes one variable follow a profile.

    The frozen dataclass below declares the variable's field (named by ``_target``) and ``profile``; the
    profile is checked and replaced by the :class:`Profile` it stands for in ``__post_init__``. The type in
    :meth:`describe` is the class name in snake case.
    """

    role: ClassVar[Role] = "driver"
    #: the field naming the driven variable
    _target: ClassVar[str]
    profile: ProfileLike

    def __post_init__(self) -> None:
        where = f"{type(self).__name__}({getattr(self, self._target)!r}).profile"
        object.__setattr__(self, "profile", as_profile(self.profile, where))

    @property
    def _profile(self) -> Profile:
        assert isinstance(self.profile, Profile)
        return self.profile

    def describe(self) -> dict[str, Any]:
        kind = re.sub(r"(?<!^)(?=[A-Z])", "_", type(self).__name__).lower()  # ImposedSpeed -> imposed_speed
        return {"type": kind, self._target: getattr(self, self._target), "profile": self._profile.describe()}


@dataclass(frozen=True)
class ImposedState(_ProfileDriver):
    """A state follows a profile instead of its own dynamics.

    The state is overwritten at every Runge-Kutta stage (at ``t``, ``t + dt/2``, ``t + dt``, the last with
    the profile's left limit), so a state integrating it (``dtheta/dt = omega``) is integrated with
    Simpson's rule: exactly for a piecewise-linear profile, steps included, whose breakpoints fall on the
    integration grid. Its initial value in ``x0`` is replaced by the
    profile's value at ``t = 0``.

    Attributes
    ----------
    state
        Name of the state, e.g. ``"T_l"`` for the constant load-torque state of the ``*_mech`` machines.
    profile
        Values in the state's unit.
    """

    _target: ClassVar[str] = "state"
    state: str
    profile: ProfileLike

    def bind(self, asm: Assembly, who: str) -> None:
        """Impose the state on ``asm`` (see :meth:`.Assembly.impose`)."""
        asm.impose(asm.state(self.state, f"{who}.state"), self._profile, who)


class ImposedSpeed(ImposedState):
    """The speed state follows a profile: the shaft is driven by an external machine (the paper's WRSM study).

    ``ImposedSpeed(profile, state="omega")``; see :class:`ImposedState`. With the library's synchronous
    machines (``domega/dt = 0``) the angle ``theta`` then integrates the imposed speed; with a ``*_mech``
    model the imposed speed overrides its torque balance (an infinitely stiff dynamometer).
    """

    def __init__(self, profile: ProfileLike, state: str = "omega") -> None:
        super().__init__(state, profile)


@dataclass(frozen=True)
class InputProfile(_ProfileDriver):
    """An input follows a profile (load torque, constant voltage, ...).

    Attributes
    ----------
    input
        Input name, e.g. ``"T_l"``.
    profile
        Values in the input's unit.
    """

    _target: ClassVar[str] = "input"
    input: str
    profile: ProfileLike

    def bind(self, asm: Assembly, who: str) -> None:
        """Drive the input with the profile on the control grid."""
        i = asm.claim(self.input, who)
        asm.U_open[:, i] = self._profile(asm.t)


@dataclass(frozen=True)
class VfAmplitude(Profile):
    """The V/f amplitude law ``V = min(v_boost + v_per_hz |f(t)|, v_max)``.

    Attributes
    ----------
    frequency
        Stator frequency profile, Hz.
    v_per_hz
        V/Hz slope.
    v_boost
        Resistance boost at zero frequency, V (e.g. ``R_s`` times the magnetising current wanted at
        standstill).
    v_max
        Amplitude ceiling, V.
    """

    frequency: Profile
    v_per_hz: float
    v_boost: float = 0.0
    v_max: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, "frequency", as_profile(self.frequency, "VfAmplitude.frequency"))
        object.__setattr__(self, "v_per_hz", _gain("VfAmplitude.v_per_hz", self.v_per_hz))
        object.__setattr__(self, "v_boost", _gain("VfAmplitude.v_boost", self.v_boost))
        object.__setattr__(self, "v_max", _limit("VfAmplitude.v_max", self.v_max))

    def __call__(self, t: ArrayLike) -> FloatArray:
        v = self.v_boost + self.v_per_hz * np.abs(self.frequency(t))
        return np.asarray(np.minimum(v, self.v_max), dtype=np.float64)

    def left(self, t: ArrayLike) -> FloatArray:
        v = self.v_boost + self.v_per_hz * np.abs(self.frequency.left(t))
        return np.asarray(np.minimum(v, self.v_max), dtype=np.float64)

    def describe(self) -> dict[str, Any]:
        return {
            "type": "v_over_f",
            "frequency": self.frequency.describe(),
            "v_per_hz": self.v_per_hz,
            "v_boost": self.v_boost,
            "v_max": self.v_max if math.isfinite(self.v_max) else None,
        }


@dataclass(frozen=True)
class VoltageSource:
    """An open-loop rotating voltage vector ``[v_a, v_b] = V(t) [cos phi(t), sin phi(t)]``.

    ``phi(t) = phase + 2 pi int_0^t f dt`` is integrated with the trapezoidal rule on the control grid
    (exact for a piecewise-linear frequency with breakpoints on the grid). At zero frequency the vector
    stands still: a DC voltage.

    Attributes
    ----------
    amplitude
        Peak phase voltage ``V(t)``, V (alpha-beta amplitude, amplitude-invariant Clarke).
    frequency
        Electrical frequency ``f(t)``, Hz (signed: negative turns the vector backwards).
    phase
        ``phi(0)``, rad.
    inputs
        Names of the alpha and beta voltage inputs.
    """

    role: ClassVar[Role] = "driver"
    amplitude: ProfileLike
    frequency: ProfileLike
    phase: float = 0.0
    inputs: tuple[str, str] = ("v_sa", "v_sb")

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", as_profile(self.amplitude, "VoltageSource.amplitude"))
        object.__setattr__(self, "frequency", as_profile(self.frequency, "VoltageSource.frequency"))
        object.__setattr__(self, "phase", _finite("VoltageSource.phase", self.phase))
        if len(self.inputs) != 2 or self.inputs[0] == self.inputs[1]:
            raise SimulationError(f"VoltageSource.inputs: expected two distinct input names, got {self.inputs!r}")

    def evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``v_a, v_b, omega_s, phi`` on the time grid ``t`` (``omega_s = 2 pi f`` in rad/s)."""
        assert isinstance(self.amplitude, Profile) and isinstance(self.frequency, Profile)
        omega_s = 2.0 * math.pi * self.frequency(t)
        amp = self.amplitude(t)
        phi = np.empty_like(omega_s)
        phi[0] = self.phase
        if t.size > 1:
            phi[1:] = self.phase + np.cumsum(0.5 * (omega_s[1:] + omega_s[:-1]) * np.diff(t))
        return amp * np.cos(phi), amp * np.sin(phi), omega_s, phi

    def bind(self, asm: Assembly, who: str) -> None:
        """Drive both voltage inputs; record ``omega_s`` (rad/s) and ``phi_s`` (rad)."""
        ia, ib = asm.claim(self.inputs[0], who), asm.claim(self.inputs[1], who)
        v_a, v_b, omega_s, phi = self.evaluate(asm.t)
        asm.U_open[:, ia], asm.U_open[:, ib] = v_a, v_b
        asm.add_source_channel("omega_s", omega_s, "rad/s", who)
        asm.add_source_channel("phi_s", phi, "rad", who)

    def describe(self) -> dict[str, Any]:
        assert isinstance(self.amplitude, Profile) and isinstance(self.frequency, Profile)
        return {
            "type": "voltage_source",
            "amplitude": self.amplitude.describe(),
            "frequency": self.frequency.describe(),
            "phase": self.phase,
            "inputs": list(self.inputs),
        }


def v_over_f(
    frequency: ProfileLike,
    *,
    v_per_hz: float,
    v_boost: float = 0.0,
    v_max: float = math.inf,
    phase: float = 0.0,
    inputs: tuple[str, str] = ("v_sa", "v_sb"),
) -> VoltageSource:
    """A V/f voltage source with resistance boost: ``V = min(v_boost + v_per_hz |f|, v_max)``.

    Parameters
    ----------
    frequency
        Stator frequency profile, Hz.
    v_per_hz
        V/Hz slope (about the rated flux linkage times 2 pi).
    v_boost
        Voltage at zero frequency, V: ``R_s`` times the current that magnetises the machine at standstill.
    v_max
        Amplitude ceiling, V.
    phase
        Initial angle of the voltage vector, rad.
    inputs
        Names of the alpha and beta voltage inputs.
    """
    f = as_profile(frequency, "v_over_f: frequency")
    return VoltageSource(VfAmplitude(f, v_per_hz, v_boost, v_max), f, phase, inputs)


#: a driver, controller or injection: anything that follows the :class:`~.assembly.Piece` protocol
Driver = Piece
Controller = Piece


# ---------------------------------------------------------------------------------------------- controllers
@dataclass(frozen=True)
class CurrentPI:
    """dq current PI controllers in the rotor frame, fed back with the true position.

    At each control sample: ``[i_d, i_q] = R(theta)^T [i_a, i_b]``; ``v_d = k_pd e_d + I_d``,
    ``v_q = k_pq e_q + I_q`` (plus, with decoupling, ``-omega L_q i_q`` and
    ``+omega (L_d i_d + M_f i_f + psi_r)``); the vector is limited to ``|v_dq| <= v_max``;
    ``[v_a, v_b] = R(theta) [v_d, v_q]`` is held until the next sample. The integrators advance by forward
    Euler, ``I += Ts (k_i e)``, with anti-windup:

    - ``"clamping"``: an axis stops integrating while the limit is active and its error would push the
      output further into the limit;
    - ``"back_calculation"``: ``I += Ts (k_i e + k_aw (v_limited - v_unlimited))``.

    Attributes
    ----------
    i_d_ref, i_q_ref
        Set-points, A (recorded as ``i_d_ref``, ``i_q_ref``).
    kp_d, ki_d, kp_q, ki_q
        Gains, V/A and V/(A s) (see :func:`imc_gains` and :meth:`from_bandwidth`).
    v_max
        Limit of the dq voltage vector length, V (``inf``: none).
    anti_windup
        ``"clamping"`` or ``"back_calculation"``.
    k_aw
        Back-calculation gain, 1/s; ``None`` uses ``k_i/k_p`` of each axis.
    decoupling
        Feed forward the speed cross terms; needs ``L_d`` and ``L_q``.
    L_d, L_q, M_f, psi_r
        The controller's machine parameters for decoupling (H, H, H, Wb).
    currents, voltages
        Names of the alpha-beta current states and voltage inputs.
    angle, speed
        Names of the electrical position and speed states.
    field
        Name of the field-current state used in the ``M_f`` decoupling term (when ``M_f != 0``).
    v_init
        Initial integrator values (v_d, v_q), V.
    """

    role: ClassVar[Role] = "controller"
    i_d_ref: ProfileLike
    i_q_ref: ProfileLike
    kp_d: float
    ki_d: float
    kp_q: float
    ki_q: float
    v_max: float = math.inf
    anti_windup: AntiWindup = "clamping"
    k_aw: float | None = None
    decoupling: bool = False
    L_d: float | None = None
    L_q: float | None = None
    M_f: float = 0.0
    psi_r: float = 0.0
    currents: tuple[str, str] = ("i_sa", "i_sb")
    voltages: tuple[str, str] = ("v_sa", "v_sb")
    angle: str = "theta"
    speed: str = "omega"
    field: str = "i_f"
    v_init: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "i_d_ref", as_profile(self.i_d_ref, "CurrentPI.i_d_ref"))
        object.__setattr__(self, "i_q_ref", as_profile(self.i_q_ref, "CurrentPI.i_q_ref"))
        for name in ("kp_d", "ki_d", "kp_q", "ki_q"):
            object.__setattr__(self, name, _gain(f"CurrentPI.{name}", getattr(self, name)))
        object.__setattr__(self, "v_max", _limit("CurrentPI.v_max", self.v_max))
        _aw("CurrentPI.anti_windup", self.anti_windup)
        if self.k_aw is not None:
            object.__setattr__(self, "k_aw", _gain("CurrentPI.k_aw", self.k_aw))
        if self.decoupling:
            for name in ("L_d", "L_q"):
                if getattr(self, name) is None:
                    raise SimulationError(f"CurrentPI.{name}: decoupling needs the controller's {name}")
                object.__setattr__(self, name, _gain(f"CurrentPI.{name}", getattr(self, name), positive=True))
        object.__setattr__(self, "M_f", _finite("CurrentPI.M_f", self.M_f))
        object.__setattr__(self, "psi_r", _finite("CurrentPI.psi_r", self.psi_r))
        for label in ("currents", "voltages"):
            pair = getattr(self, label)
            if len(pair) != 2 or pair[0] == pair[1]:
                raise SimulationError(f"CurrentPI.{label}: expected two distinct names, got {pair!r}")
        if len(self.v_init) != 2:
            raise SimulationError(f"CurrentPI.v_init: expected (v_d, v_q), got {self.v_init!r}")
        object.__setattr__(
            self, "v_init", tuple(_finite(f"CurrentPI.v_init[{i}]", v) for i, v in enumerate(self.v_init))
        )

    @classmethod
    def from_bandwidth(
        cls,
        bandwidth: float,
        *,
        R_s: float,
        L_d: float,
        L_q: float,
        i_d_ref: ProfileLike,
        i_q_ref: ProfileLike,
        **options: Any,
    ) -> CurrentPI:
        """Gains by internal-model control (:func:`imc_gains`) for a closed-loop bandwidth in rad/s.

        ``R_s``, ``L_d``, ``L_q`` are the controller's values (from the scenario); ``L_d`` and ``L_q`` are
        also used for decoupling when ``decoupling=True`` is among ``options``.
        """
        kp_d, ki_d = imc_gains(L_d, R_s, bandwidth)
        kp_q, ki_q = imc_gains(L_q, R_s, bandwidth)
        options.setdefault("L_d", L_d)
        options.setdefault("L_q", L_q)
        return cls(i_d_ref, i_q_ref, kp_d, ki_d, kp_q, ki_q, **options)

    @property
    def setpoints(self) -> dict[str, Profile]:
        """Set-point channel name -> profile."""
        assert isinstance(self.i_d_ref, Profile) and isinstance(self.i_q_ref, Profile)
        return {"i_d_ref": self.i_d_ref, "i_q_ref": self.i_q_ref}

    def bind(self, asm: Assembly, who: str) -> None:
        """Take the voltage inputs, register the set-points, the compiled :func:`current_pi_step` and the
        recorded ``i_d``, ``i_q``, ``v_d``, ``v_q``."""
        idx = np.full(7, -1, dtype=np.int64)
        idx[PI_IA] = asm.state(self.currents[0], f"{who}.currents")
        idx[PI_IB] = asm.state(self.currents[1], f"{who}.currents")
        idx[PI_TH] = asm.state(self.angle, f"{who}.angle")
        if self.decoupling:
            idx[PI_W] = asm.state(self.speed, f"{who}.speed")
            if self.M_f != 0.0:
                idx[PI_IF] = asm.state(self.field, f"{who}.field")
        idx[PI_VA] = asm.claim(self.voltages[0], who)
        idx[PI_VB] = asm.claim(self.voltages[1], who)
        for name, prof in self.setpoints.items():
            asm.add_setpoint(name, prof(asm.t), who)
        mem = np.array(self.v_init, dtype=np.float64)
        asm.add_step(LoopStep(current_pi_step, idx, dq_pi_parameters(self), tuple(self.setpoints), mem))

        def dq_channels(X: FloatArray, U: FloatArray, Y: FloatArray) -> list[Channel]:
            th = X[:, idx[PI_TH]]
            i_d, i_q = park(X[:, idx[PI_IA]], X[:, idx[PI_IB]], th)
            v_d, v_q = park(U[:, idx[PI_VA]], U[:, idx[PI_VB]], th)
            return [
                ("i_d", i_d, "A", "dq current"),
                ("i_q", i_q, "A", "dq current"),
                ("v_d", v_d, "V", "dq voltage"),
                ("v_q", v_q, "V", "dq voltage"),
            ]

        asm.add_recorder("controller", dq_channels)

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": "current_pi"}
        for name in (
            "kp_d",
            "ki_d",
            "kp_q",
            "ki_q",
            "anti_windup",
            "k_aw",
            "decoupling",
            "L_d",
            "L_q",
            "M_f",
            "psi_r",
        ):
            out[name] = getattr(self, name)
        out["v_max"] = self.v_max if math.isfinite(self.v_max) else None
        out.update({k: p.describe() for k, p in self.setpoints.items()})
        out.update(currents=list(self.currents), voltages=list(self.voltages), angle=self.angle, speed=self.speed)
        return out


@dataclass(frozen=True)
class FieldPI:
    """A PI on one current, by default the WRSM field current: ``v_f = k_p e + I``, limited to
    ``[v_min, v_max]``, with the anti-windup of :class:`CurrentPI`.

    Attributes
    ----------
    i_ref
        Set-point, A (recorded as ``<current>_ref``, e.g. ``i_f_ref``).
    kp, ki
        Gains, V/A and V/(A s).
    v_max
        Upper voltage limit, V (``inf``: none).
    v_min
        Lower voltage limit, V; ``None`` means ``-v_max``.
    anti_windup, k_aw
        As for :class:`CurrentPI`.
    current, voltage
        Names of the controlled current state and of the voltage input.
    v_init
        Initial integrator value, V (e.g. ``R_f i_f0`` to start in steady state).
    """

    role: ClassVar[Role] = "controller"
    i_ref: ProfileLike
    kp: float
    ki: float
    v_max: float = math.inf
    v_min: float | None = None
    anti_windup: AntiWindup = "clamping"
    k_aw: float | None = None
    current: str = "i_f"
    voltage: str = "v_f"
    v_init: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "i_ref", as_profile(self.i_ref, "FieldPI.i_ref"))
        object.__setattr__(self, "kp", _gain("FieldPI.kp", self.kp))
        object.__setattr__(self, "ki", _gain("FieldPI.ki", self.ki))
        object.__setattr__(self, "v_max", _limit("FieldPI.v_max", self.v_max))
        if self.v_min is not None:
            v_min = float(self.v_min)
            if math.isnan(v_min) or v_min >= self.v_max:
                raise SimulationError(f"FieldPI.v_min: must be below v_max = {self.v_max!r}, got {self.v_min!r}")
            object.__setattr__(self, "v_min", v_min)
        _aw("FieldPI.anti_windup", self.anti_windup)
        if self.k_aw is not None:
            object.__setattr__(self, "k_aw", _gain("FieldPI.k_aw", self.k_aw))
        object.__setattr__(self, "v_init", _finite("FieldPI.v_init", self.v_init))

    @property
    def lower(self) -> float:
        """The lower voltage limit, V."""
        return -self.v_max if self.v_min is None else float(self.v_min)

    @property
    def setpoints(self) -> dict[str, Profile]:
        assert isinstance(self.i_ref, Profile)
        return {f"{self.current}_ref": self.i_ref}

    def bind(self, asm: Assembly, who: str) -> None:
        """Take the voltage input, register the set-point and the compiled :func:`field_pi_step`."""
        j = asm.state(self.current, f"{who}.current")
        i = asm.claim(self.voltage, who)
        for name, prof in self.setpoints.items():
            asm.add_setpoint(name, prof(asm.t), who)
        idx = np.array([j, i], dtype=np.int64)
        mem = np.array([self.v_init], dtype=np.float64)
        asm.add_step(LoopStep(field_pi_step, idx, field_pi_parameters(self), tuple(self.setpoints), mem))

    def describe(self) -> dict[str, Any]:
        assert isinstance(self.i_ref, Profile)
        return {
            "type": "field_pi",
            "kp": self.kp,
            "ki": self.ki,
            "v_max": self.v_max if math.isfinite(self.v_max) else None,
            "v_min": self.lower if math.isfinite(self.lower) else None,
            "anti_windup": self.anti_windup,
            "k_aw": self.k_aw,
            "current": self.current,
            "voltage": self.voltage,
            "i_ref": self.i_ref.describe(),
        }


@dataclass(frozen=True)
class Injection:
    """A signal added to a set-point (``i_d_ref``, ``i_q_ref``, ``i_f_ref``, ...) or to an open-loop input.

    Attributes
    ----------
    target
        Set-point channel or input name.
    signal
        The added profile, in the target's unit.

    Examples
    --------
    The paper's field-current injection (section 5.1)::

        Injection.sine("i_f_ref", 0.5, 1000.0, windows=((1.0, 1.5), (4.5, 5.0)))
    """

    role: ClassVar[Role] = "injection"
    target: str
    signal: Profile

    def __post_init__(self) -> None:
        if not isinstance(self.target, str) or not self.target:
            raise SimulationError(f"Injection.target: expected a set-point or input name, got {self.target!r}")
        object.__setattr__(self, "signal", as_profile(self.signal, f"Injection({self.target!r}).signal"))

    @classmethod
    def sine(
        cls,
        target: str,
        amplitude: float,
        frequency: float,
        *,
        windows: tuple[tuple[float, float], ...] = (),
        phase: float = 0.0,
    ) -> Injection:
        """``amplitude sin(2 pi frequency t + phase)`` on ``windows`` added to ``target``."""
        return cls(target, Sinusoid(amplitude, frequency, phase, windows))

    def bind(self, asm: Assembly, who: str) -> None:
        """Add the signal to the set-point or the open-loop input called ``target``."""
        if self.target in asm.setpoints:
            asm.setpoints[self.target] = asm.setpoints[self.target] + self.signal(asm.t)
        elif asm.is_open_loop(self.target):
            asm.U_open[:, asm.inputs.index(self.target)] += self.signal(asm.t)
        else:
            open_inputs = [nm for nm in asm.inputs if asm.is_open_loop(nm)]
            raise SimulationError(
                f"{who}.target: {self.target!r} is neither a set-point ({', '.join(asm.setpoints) or 'none'}) nor "
                f"an open-loop input ({', '.join(open_inputs) or 'none'})"
            )

    def describe(self) -> dict[str, Any]:
        return {"type": "injection", "target": self.target, "signal": self.signal.describe()}


# ---------------------------------------------------------------------------------------------- compiled laws
#: layout of the float parameter vector of the dq controller (see :func:`dq_pi_parameters`)
DQ_KP_D, DQ_KI_D, DQ_KP_Q, DQ_KI_Q, DQ_VMAX, DQ_KAW_D, DQ_KAW_Q, DQ_AW, DQ_DEC, DQ_LD, DQ_LQ, DQ_MF, DQ_PSI = range(13)
#: layout of the float parameter vector of the field controller (see :func:`field_pi_parameters`)
SC_KP, SC_KI, SC_VMIN, SC_VMAX, SC_KAW, SC_AW = range(6)
#: layout of the index vector of :func:`current_pi_step` (-1: unused)
PI_IA, PI_IB, PI_TH, PI_W, PI_VA, PI_VB, PI_IF = range(7)


def _kaw(k_aw: float | None, kp: float, ki: float) -> float:
    if k_aw is not None:
        return k_aw
    return ki / kp if kp > 0 else 0.0


def dq_pi_parameters(c: CurrentPI) -> NDArray[np.float64]:
    """The float parameter vector of :func:`dq_pi_step` for ``c``."""
    par = np.zeros(13)
    par[DQ_KP_D], par[DQ_KI_D], par[DQ_KP_Q], par[DQ_KI_Q] = c.kp_d, c.ki_d, c.kp_q, c.ki_q
    par[DQ_VMAX] = c.v_max
    par[DQ_KAW_D] = _kaw(c.k_aw, c.kp_d, c.ki_d)
    par[DQ_KAW_Q] = _kaw(c.k_aw, c.kp_q, c.ki_q)
    par[DQ_AW] = _AW_CODES[c.anti_windup]
    par[DQ_DEC] = 1.0 if c.decoupling else 0.0
    par[DQ_LD] = c.L_d or 0.0
    par[DQ_LQ] = c.L_q or 0.0
    par[DQ_MF] = c.M_f
    par[DQ_PSI] = c.psi_r
    return par


def field_pi_parameters(c: FieldPI) -> NDArray[np.float64]:
    """The float parameter vector of :func:`field_pi_step` for ``c``."""
    return np.array([c.kp, c.ki, c.lower, c.v_max, _kaw(c.k_aw, c.kp, c.ki), _AW_CODES[c.anti_windup]])


@njit(cache=True, error_model="numpy")
def _integrate_axis(
    integ: float, e: float, v_unlim: float, v_lim: float, ki: float, kaw: float, aw: float, Ts: float
) -> float:  # pragma: no cover - compiled
    if aw == 0.0:  # clamping: stop when limited and the error pushes further into the limit
        if v_lim != v_unlim and e * v_unlim > 0.0:
            return integ
        return integ + Ts * ki * e
    return integ + Ts * (ki * e + kaw * (v_lim - v_unlim))


@njit(cache=True, error_model="numpy", inline="always")
def dq_pi_step(
    i_a: float,
    i_b: float,
    theta: float,
    omega: float,
    i_f: float,
    ref_d: float,
    ref_q: float,
    integ: NDArray[np.float64],
    par: NDArray[np.float64],
    Ts: float,
) -> tuple[float, float]:
    """One sample of the dq current controller; updates ``integ`` (length 2) and returns ``(v_a, v_b)``."""
    c = math.cos(theta)
    s = math.sin(theta)
    i_d = c * i_a + s * i_b
    i_q = -s * i_a + c * i_b
    e_d = ref_d - i_d
    e_q = ref_q - i_q
    v_d = par[DQ_KP_D] * e_d + integ[0]
    v_q = par[DQ_KP_Q] * e_q + integ[1]
    if par[DQ_DEC] != 0.0:
        v_d -= omega * par[DQ_LQ] * i_q
        v_q += omega * (par[DQ_LD] * i_d + par[DQ_MF] * i_f + par[DQ_PSI])
    v_max = par[DQ_VMAX]
    mag = math.sqrt(v_d * v_d + v_q * v_q)
    vl_d = v_d
    vl_q = v_q
    if mag > v_max:
        scale = v_max / mag
        vl_d = v_d * scale
        vl_q = v_q * scale
    integ[0] = _integrate_axis(integ[0], e_d, v_d, vl_d, par[DQ_KI_D], par[DQ_KAW_D], par[DQ_AW], Ts)
    integ[1] = _integrate_axis(integ[1], e_q, v_q, vl_q, par[DQ_KI_Q], par[DQ_KAW_Q], par[DQ_AW], Ts)
    return c * vl_d - s * vl_q, s * vl_d + c * vl_q


@njit(cache=True, error_model="numpy", inline="always")
def current_pi_step(
    k: int,
    x: FloatArray,
    xm: FloatArray,
    u: FloatArray,
    Ts: float,
    idx: NDArray[np.int64],
    par: FloatArray,
    ref: FloatArray,
    mem: FloatArray,
) -> None:  # pragma: no cover - compiled
    """The loop step of :class:`CurrentPI` (signature of :class:`~.assembly.LoopStep`): measured currents,
    true angle and speed, the measured field current in the decoupling; writes ``u[idx[PI_VA]]``,
    ``u[idx[PI_VB]]``; ``mem`` holds the two integrators."""
    i_f = xm[idx[PI_IF]] if idx[PI_IF] >= 0 else 0.0
    omega = x[idx[PI_W]] if idx[PI_W] >= 0 else 0.0
    v_a, v_b = dq_pi_step(xm[idx[PI_IA]], xm[idx[PI_IB]], x[idx[PI_TH]], omega, i_f, ref[0, k], ref[1, k], mem, par, Ts)
    u[idx[PI_VA]] = v_a
    u[idx[PI_VB]] = v_b


@njit(cache=True, error_model="numpy")
def field_pi_step(
    k: int,
    x: FloatArray,
    xm: FloatArray,
    u: FloatArray,
    Ts: float,
    idx: NDArray[np.int64],
    par: FloatArray,
    ref: FloatArray,
    mem: FloatArray,
) -> None:  # pragma: no cover - compiled
    """The loop step of :class:`FieldPI`: PI on the measured current ``xm[idx[0]]``, writes ``u[idx[1]]``;
    ``mem[0]`` is the integrator."""
    e = ref[0, k] - xm[idx[0]]
    v = par[SC_KP] * e + mem[0]
    vl = min(max(v, par[SC_VMIN]), par[SC_VMAX])
    mem[0] = _integrate_axis(mem[0], e, v, vl, par[SC_KI], par[SC_KAW], par[SC_AW], Ts)
    u[idx[1]] = vl
