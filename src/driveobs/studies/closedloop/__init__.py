"""Closed-loop studies (issue "Sensorless in the loop"): sensorless speed control with every observer of a
registry, the scenarios ``im-sensorless-regeneration`` (the IM through its unobservability line),
``pmsm-sensorless-standstill`` (the IPMSM through standstill under load) and ``wrsm-sensorless-start`` (the
WRSM's start with field-current injection) (:mod:`.spec` reads the file, :mod:`.run` runs it,
:mod:`.registry` holds the observer kinds).

Each name is imported from its module on first use (see :mod:`driveobs.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_exports

if TYPE_CHECKING:
    from .registry import OBSERVER_KINDS as OBSERVER_KINDS
    from .registry import ObserverSpec as ObserverSpec
    from .registry import register as register
    from .run import ClosedLoopRun as ClosedLoopRun
    from .run import ClosedLoopSummary as ClosedLoopSummary
    from .run import held_rotor as held_rotor
    from .run import lost_control_spans as lost_control_spans
    from .run import reproduce_closed_loop as reproduce_closed_loop
    from .run import run_closed_loop as run_closed_loop
    from .run import write_closed_loop as write_closed_loop
    from .spec import ClosedLoopScenario as ClosedLoopScenario
    from .spec import FieldSpec as FieldSpec
    from .spec import InjectionSpec as InjectionSpec
    from .spec import LoadSpec as LoadSpec
    from .spec import LostControlRule as LostControlRule
    from .spec import NoiseSpec as NoiseSpec
    from .spec import is_closed_loop as is_closed_loop
    from .spec import load_closed_loop as load_closed_loop

#: public name -> the module that defines it (imported on first use: see :mod:`driveobs.lazy`)
_EXPORTS: dict[str, str] = {
    "OBSERVER_KINDS": ".registry",
    "ObserverSpec": ".registry",
    "register": ".registry",
    "ClosedLoopRun": ".run",
    "ClosedLoopSummary": ".run",
    "held_rotor": ".run",
    "lost_control_spans": ".run",
    "reproduce_closed_loop": ".run",
    "run_closed_loop": ".run",
    "write_closed_loop": ".run",
    "ClosedLoopScenario": ".spec",
    "FieldSpec": ".spec",
    "InjectionSpec": ".spec",
    "LoadSpec": ".spec",
    "NoiseSpec": ".spec",
    "LostControlRule": ".spec",
    "is_closed_loop": ".spec",
    "load_closed_loop": ".spec",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
