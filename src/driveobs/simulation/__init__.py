"""Simulation of a model with drivers, controllers, injection and measurement noise (compiled loop).

See :func:`simulate`. Every driver, controller, injection and noise is a piece that follows one protocol
(:class:`Piece`: ``role``, ``bind(assembly, who)``, ``describe()``, in :mod:`.assembly`); a controller adds a
compiled :class:`LoopStep` that the loop of :mod:`.loop` calls directly. The library's pieces are in
:mod:`.profiles`, :mod:`.control` and :mod:`.noise`; :mod:`.integrate` binds them and runs the loop.
"""

from .assembly import Assembly, LoopStep, Piece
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
    "Assembly",
    "Constant",
    "Controller",
    "CurrentPI",
    "Driver",
    "FieldPI",
    "ImposedSpeed",
    "ImposedState",
    "Injection",
    "InputProfile",
    "LoopStep",
    "MeasurementNoise",
    "Piece",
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
