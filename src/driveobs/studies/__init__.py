"""The applications on top of the library: ``driveobs analyze`` of any model (:mod:`~driveobs.studies.analyze`),
the paper's analysis (:mod:`~driveobs.studies.paper`), the section-5 studies (scenario loading and
:mod:`~driveobs.studies.reproduce`), the section-6 analyses of recordings (:mod:`~driveobs.studies.estimate`),
observability maps (:mod:`~driveobs.studies.maps`) and bench-like recordings
(:mod:`~driveobs.studies.benchlike`).

Each name is imported from its module on first use (see :mod:`driveobs.lazy`). The functions named like
their modules (``analyze``, ``reproduce``, ``estimate``) are not exported here, since importing the module
would replace them: :func:`driveobs.analyze` is at the top; the others are
:func:`driveobs.studies.reproduce.reproduce` and :func:`driveobs.studies.estimate.estimate`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .analyze import Analysis as Analysis
    from .analyze import Stage as Stage
    from .benchlike import BenchRecording as BenchRecording
    from .benchlike import BenchSpec as BenchSpec
    from .benchlike import im_bench as im_bench
    from .benchlike import wrsm_bench as wrsm_bench
    from .maps import ObservabilityMap as ObservabilityMap
    from .maps import im_operating_map as im_operating_map
    from .maps import sm_dq_map as sm_dq_map
    from .maps import sm_injection_map as sm_injection_map
    from .reproduce import Run as Run
    from .reproduce import run_scenario as run_scenario
    from .scenario import Scenario as Scenario
    from .scenario import ScenarioError as ScenarioError
    from .scenario import list_scenarios as list_scenarios
    from .scenario import load_scenario as load_scenario

#: public name -> the module that defines it (imported on first use: see :mod:`driveobs.lazy`)
_EXPORTS: dict[str, str] = {
    "Analysis": ".analyze",
    "Stage": ".analyze",
    "BenchRecording": ".benchlike",
    "BenchSpec": ".benchlike",
    "im_bench": ".benchlike",
    "wrsm_bench": ".benchlike",
    "ObservabilityMap": ".maps",
    "im_operating_map": ".maps",
    "sm_dq_map": ".maps",
    "sm_injection_map": ".maps",
    "Run": ".reproduce",
    "run_scenario": ".reproduce",
    "Scenario": ".scenario",
    "ScenarioError": ".scenario",
    "list_scenarios": ".scenario",
    "load_scenario": ".scenario",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
