"""Observers for sensorless drives in closed loop (issue "Sensorless in the loop").

- :mod:`.base`: the contract between an observer and the closed loop (:class:`ObserverStep`).
- :mod:`.replay`: an observer run over a recording (open loop), to test it before it closes a loop.
- :mod:`.kalman`: the EKF and the unscented Kalman filter of any model with declared roles.
- :mod:`.induction`: the induction machine's current, voltage and blended flux models (Jansen and Lorenz),
  MRAS (Schauder) and the speed-adaptive full-order observer (Kubota; Hinkkanen's regeneration gain).
- :mod:`.synchronous`: the active-flux / back-EMF observer with a PLL for synchronous machines (Boldea).
- :mod:`.injection`: high-frequency injection with demodulation for salient synchronous machines at
  standstill (pulsating and square wave).
"""

from .base import ObserverError, ObserverStep
from .induction import (
    build_adaptive_observer,
    build_current_model,
    build_flux_blend,
    build_mras,
    build_voltage_model,
    induction_coefficients,
    voltage_model_coefficient,
)
from .injection import InjectionConfig, build_injection, hf_inductances
from .kalman import UKFConfig, build_ekf, build_ukf, ukf_weights
from .replay import replay
from .synchronous import ActiveFluxConfig, build_active_flux

__all__ = [
    "ActiveFluxConfig",
    "InjectionConfig",
    "ObserverError",
    "ObserverStep",
    "UKFConfig",
    "build_active_flux",
    "build_adaptive_observer",
    "build_current_model",
    "build_ekf",
    "build_flux_blend",
    "build_injection",
    "build_mras",
    "build_ukf",
    "build_voltage_model",
    "hf_inductances",
    "induction_coefficients",
    "replay",
    "ukf_weights",
    "voltage_model_coefficient",
]
