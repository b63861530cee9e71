"""The base studies of a sweep by the ``study`` name of the sweep file, and the one study of each process.

:data:`STUDY_CLASSES` is the extension point: each entry is a :class:`~driveobs.studies.sweep.study.Study`:
:class:`~driveobs.studies.sweep.study.ScenarioStudy` (``scenario``),
:class:`~driveobs.studies.sweep.estimate_study.EstimateStudy` (``estimate``) and
:class:`~driveobs.studies.sweep.closedloop_study.ClosedLoopStudy` (``closed_loop``: the closed-loop scenarios of
issue 12, the observer's estimate in the control loop, with "loss of control" as a metric).
"""

from __future__ import annotations

from collections.abc import Callable

from .closedloop_study import ClosedLoopStudy
from .estimate_study import EstimateStudy
from .spec import SweepSpec
from .study import ScenarioStudy, Study

__all__ = ["BUILT", "STUDY_CLASSES", "get_study"]

#: the base studies by the ``study`` name of a sweep file (:data:`driveobs.studies.sweep.spec.STUDIES`)
STUDY_CLASSES: dict[str, Callable[[SweepSpec], Study]] = {
    "scenario": ScenarioStudy,
    "estimate": EstimateStudy,
    "closed_loop": ClosedLoopStudy,
}

_STUDIES: dict[str, Study] = {}
#: how many studies this process has built (a worker builds each sweep's study once: tested)
BUILT: list[str] = []


def get_study(spec: SweepSpec) -> Study:
    """The study of ``spec``, built once per process (kernels compiled or loaded once per worker)."""
    study = _STUDIES.get(spec.digest)
    if study is None:
        study = STUDY_CLASSES[spec.study](spec)
        _STUDIES.clear()
        _STUDIES[spec.digest] = study
        BUILT.append(spec.digest)
    return study
