"""``driveobs sweep``: parameter, noise and operating-point sweeps of a base study on Dask (issue 13).

- :mod:`.spec`: the sweep file (base study, axes, metrics, analysis) read; :mod:`.load` checks it against the
  scenario's models;
- :mod:`.design`: the runs (grids, lists, seeded random draws, Latin hypercube) and their noise seeds;
- :mod:`.study`: what one run is (a section-5 scenario: simulation, batch EKF, metrics); :mod:`.estimate_study`:
  the EKFs of a ``driveobs estimate`` configuration instead; :mod:`.registry`: the studies by name;
- :mod:`.truth`: the observer's true states at the run's plant values;
- :mod:`.execute`: chunks of runs as Dask tasks, the partitioned Parquet dataset, ``--resume``;
- :mod:`.analysis`: sensitivity, probability of divergence over the operating plane, worst cases, figures;
- :mod:`.rerun`: one run alone with its signals;
- :mod:`.command`: the command line (``add_arguments``, ``run``).

Each name is imported from its module on first use (see :mod:`driveobs.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_exports

if TYPE_CHECKING:
    from .analysis import analyse as analyse
    from .analysis import write_analysis as write_analysis
    from .command import add_arguments as add_arguments
    from .command import run as run
    from .design import Design as Design
    from .execute import SweepRun as SweepRun
    from .execute import read_results as read_results
    from .execute import run_sweep as run_sweep
    from .load import load_sweep as load_sweep
    from .spec import SweepSpec as SweepSpec

#: public name -> the module that defines it (imported on first use: see :mod:`driveobs.lazy`)
_EXPORTS: dict[str, str] = {
    "analyse": ".analysis",
    "write_analysis": ".analysis",
    "add_arguments": ".command",
    "run": ".command",
    "Design": ".design",
    "SweepRun": ".execute",
    "read_results": ".execute",
    "run_sweep": ".execute",
    "SweepSpec": ".spec",
    "load_sweep": ".load",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
