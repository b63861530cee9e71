"""Simulation of a model with drivers, controllers, injection and measurement noise (compiled loop).

See :func:`simulate`. Every driver, controller, injection and noise is a piece that follows one protocol
(:class:`Piece`: ``role``, ``bind(assembly, who)``, ``describe()``, in :mod:`.assembly`); a controller adds a
compiled :class:`LoopStep` that the loop of :mod:`.loop` calls directly. The library's pieces are in
:mod:`.profiles`, :mod:`.control` and :mod:`.noise`; :mod:`.integrate` binds them and runs the loop.

Each name is imported from its module on first use (see :mod:`driveobs.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .assembly import Assembly as Assembly
    from .assembly import LoopStep as LoopStep
    from .assembly import Piece as Piece
    from .control import AntiWindup as AntiWindup
    from .control import Controller as Controller
    from .control import CurrentPI as CurrentPI
    from .control import Driver as Driver
    from .control import FieldPI as FieldPI
    from .control import ImposedSpeed as ImposedSpeed
    from .control import ImposedState as ImposedState
    from .control import Injection as Injection
    from .control import InputProfile as InputProfile
    from .control import VfAmplitude as VfAmplitude
    from .control import VoltageSource as VoltageSource
    from .control import imc_gains as imc_gains
    from .control import v_over_f as v_over_f
    from .integrate import rk4_integrate as rk4_integrate
    from .integrate import rk4_step as rk4_step
    from .integrate import simulate as simulate
    from .noise import MeasurementNoise as MeasurementNoise
    from .noise import quantise as quantise
    from .profiles import Constant as Constant
    from .profiles import PiecewiseLinear as PiecewiseLinear
    from .profiles import Profile as Profile
    from .profiles import ProfileLike as ProfileLike
    from .profiles import Scaled as Scaled
    from .profiles import SimulationError as SimulationError
    from .profiles import Sinusoid as Sinusoid
    from .profiles import Sum as Sum
    from .profiles import as_profile as as_profile

#: public name -> the module that defines it (imported on first use: see :mod:`driveobs.lazy`)
_EXPORTS: dict[str, str] = {
    "Assembly": ".assembly",
    "LoopStep": ".assembly",
    "Piece": ".assembly",
    "AntiWindup": ".control",
    "Controller": ".control",
    "CurrentPI": ".control",
    "Driver": ".control",
    "FieldPI": ".control",
    "ImposedSpeed": ".control",
    "ImposedState": ".control",
    "Injection": ".control",
    "InputProfile": ".control",
    "VfAmplitude": ".control",
    "VoltageSource": ".control",
    "imc_gains": ".control",
    "v_over_f": ".control",
    "rk4_integrate": ".integrate",
    "rk4_step": ".integrate",
    "simulate": ".integrate",
    "MeasurementNoise": ".noise",
    "quantise": ".noise",
    "Constant": ".profiles",
    "PiecewiseLinear": ".profiles",
    "Profile": ".profiles",
    "ProfileLike": ".profiles",
    "SimulationError": ".profiles",
    "Sinusoid": ".profiles",
    "Scaled": ".profiles",
    "Sum": ".profiles",
    "as_profile": ".profiles",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
