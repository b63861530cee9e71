"""The contract between an observer and the closed loop (issue "Sensorless in the loop").

An observer estimates what a sensorless drive's controller needs in place of a position sensor: the angle
of field orientation (the rotor angle of a synchronous machine, the rotor-flux angle of an induction
machine) and the electrical rotor speed. It runs inside the compiled simulation loop, once per control
sample, as a numba function with the fixed signature::

    step(mem, par, Ts, y, u_prev) -> None

- ``mem`` (float64, updated in place): the observer's memory. By convention ``mem[0]`` is the estimated
  angle of field orientation (rad, electrical, wrapped to [-pi, pi)), ``mem[1]`` the estimated electrical
  rotor speed (rad/s), ``mem[2 : 2 + len(outputs) - 2]`` the further exposed estimates named in
  :attr:`ObserverStep.outputs`; the rest is internal (integrators, covariance, PLL state);
- ``par`` (float64): the observer's parameters, from the *observer's* model (which may differ from the
  plant's: parameter mismatch) and its tuning;
- ``Ts``: the control sample time, s;
- ``y``: the measurements of the sample, in the order of the observer model's outputs (the alpha-beta
  stator currents, and the field current of a wound-rotor machine);
- ``u_prev``: the inputs applied over the previous sample (zero-order hold), in the order of the
  observer model's inputs (the alpha-beta voltage references; the field voltage).

An observer that injects a signal (high-frequency injection, :mod:`.injection`) says where in ``mem`` the
controller finds what it needs: ``mem[injection_at : injection_at + 2]`` the alpha-beta voltage to add to
the controller's output over the coming sample, and ``mem[currents_at : currents_at + 2]`` the alpha-beta
currents with the injection's response removed, which the current loop uses instead of the raw measurement
(:attr:`ObserverStep.injection_at`, :attr:`ObserverStep.currents_at`; ``-1``: none).

A builder ``build_<observer>(model, config, Ts) -> ObserverStep`` checks the configuration and the model
(refusing, with a reason, a model that lacks what the observer needs - found from the model's declared
roles and flux linkages, never from a symbol's name) and returns the step with its data. Each observer's
docstring cites its source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..errors import DriveObsError

__all__ = ["ObserverError", "ObserverStep", "sample_time", "wrap_pi"]

FloatArray = NDArray[np.float64]


class ObserverError(DriveObsError):
    """An observer's configuration or model is not usable (the message names the field or the symbol)."""


@dataclass(frozen=True)
class ObserverStep:
    """A compiled observer and its data (see the module docstring for the step's signature).

    Attributes
    ----------
    name
        The observer's label (a checked identifier: it names the output sub-folder).
    step
        The numba-compiled ``step(mem, par, Ts, y, u_prev)``.
    par
        Parameter vector (float64).
    mem0
        Initial memory (float64); ``mem0[0]`` and ``mem0[1]`` are the initial angle and speed estimates.
    outputs
        Names of the exposed estimates, ``mem[0 : len(outputs)]``; the first two are always
        ``("theta_hat", "omega_hat")``.
    citation
        Where the observer comes from (author, title, year).
    measurements
        Names of the plant's states that make ``y``, in order (the observer model's outputs, e.g.
        ``("i_sa", "i_sb")``); empty: the plant's declared stator currents, then its rotor-circuit currents.
        The closed loop refuses a name that is not a state of the plant.
    inputs
        Names of the plant's inputs that make ``u_prev``, in order (the observer model's voltage inputs);
        empty: the two stator voltages the speed controller drives.
    injection_at
        Index in ``mem`` of the alpha-beta injection voltage the controller adds to its output (V); ``-1``:
        the observer injects nothing.
    currents_at
        Index in ``mem`` of the alpha-beta currents the current loop uses in place of the measurement (A);
        ``-1``: the measured currents.
    """

    name: str
    step: Any
    par: FloatArray
    mem0: FloatArray
    outputs: tuple[str, ...]
    citation: str
    measurements: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()
    injection_at: int = -1
    currents_at: int = -1

    def __post_init__(self) -> None:
        if self.outputs[:2] != ("theta_hat", "omega_hat"):
            raise ObserverError(f"observer {self.name!r}: outputs must start with theta_hat, omega_hat")
        par = np.ascontiguousarray(self.par, dtype=np.float64)
        mem0 = np.ascontiguousarray(self.mem0, dtype=np.float64)
        if par.ndim != 1 or mem0.ndim != 1 or mem0.size < len(self.outputs):
            raise ObserverError(f"observer {self.name!r}: par and mem0 must be vectors, mem0 >= outputs")
        if not (np.all(np.isfinite(par)) and np.all(np.isfinite(mem0))):
            raise ObserverError(f"observer {self.name!r}: par and mem0 must be finite")
        for label in ("measurements", "inputs"):
            names = tuple(getattr(self, label))
            if len(set(names)) != len(names) or not all(isinstance(n, str) and n for n in names):
                raise ObserverError(f"observer {self.name!r}: {label} must be distinct names, got {names!r}")
            object.__setattr__(self, label, names)
        for label in ("injection_at", "currents_at"):
            at = getattr(self, label)
            if not isinstance(at, int) or isinstance(at, bool) or not (at == -1 or 2 <= at <= mem0.size - 2):
                raise ObserverError(
                    f"observer {self.name!r}: {label} must be -1 or an index of two entries of mem, got {at!r}"
                )
        object.__setattr__(self, "par", par)
        object.__setattr__(self, "mem0", mem0)


def sample_time(Ts: object, who: str) -> float:
    """``Ts`` as a positive finite number of seconds; :class:`ObserverError` naming ``who`` otherwise."""
    try:
        ts = float(Ts)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        ts = math.nan
    if isinstance(Ts, bool) or not (math.isfinite(ts) and ts > 0):
        raise ObserverError(f"{who}: the sample time Ts must be a positive number of seconds, got {Ts!r}")
    return ts


@njit(cache=True, error_model="numpy")
def wrap_pi(a: float) -> float:  # pragma: no cover - compiled
    """The angle ``a`` wrapped to ``[-pi, pi)`` (compiled: the observers' steps call it)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
