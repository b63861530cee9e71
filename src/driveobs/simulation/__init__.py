"""Simulation of a model with drivers, controllers, injection and measurement noise (compiled loop).

See :func:`simulate`; the building blocks are in :mod:`.profiles`, :mod:`.control`, :mod:`.noise` and
:mod:`.integrate`.
"""

from .control import (
    AntiWindup,
    Controller,
    CurrentPI,
    Driver,
    FieldPI,
    ImposedSpeed,
    ImposedState,
    Injection,
    InputProfile,
    VfAmplitude,
    VoltageSource,
    imc_gains,
    v_over_f,
)
from .integrate import rk4_integrate, rk4_step, simulate
from .noise import MeasurementNoise, quantise
from .profiles import Constant, PiecewiseLinear, Profile, ProfileLike, SimulationError, Sinusoid, Sum, as_profile

__all__ = [
    "AntiWindup",
    "Constant",
    "Controller",
    "CurrentPI",
    "Driver",
    "FieldPI",
    "ImposedSpeed",
    "ImposedState",
    "Injection",
    "InputProfile",
    "MeasurementNoise",
    "PiecewiseLinear",
    "Profile",
    "ProfileLike",
    "SimulationError",
    "Sinusoid",
    "Sum",
    "VfAmplitude",
    "VoltageSource",
    "as_profile",
    "imc_gains",
    "quantise",
    "rk4_integrate",
    "rk4_step",
    "simulate",
    "v_over_f",
]
