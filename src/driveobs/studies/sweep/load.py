"""Loading a sweep file: read it (:mod:`.spec`) and check it against its study's models (:mod:`.study`)."""

from __future__ import annotations

from pathlib import Path

from .design import count_runs
from .registry import get_study
from .spec import SweepSpec, read_sweep

__all__ = ["load_sweep"]


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and check a sweep file: its keys, then every axis against the scenario's models and every metric
    name against the scenario (:meth:`~driveobs.studies.sweep.study.ScenarioStudy.check`).

    Raises
    ------
    SweepError
        One line naming the file, the table and the field.
    """
    spec = read_sweep(path)
    count_runs(spec)
    get_study(spec).check()
    return spec
