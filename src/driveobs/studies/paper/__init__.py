"""The paper's analytic results, derived and compared (``driveobs paper``).

:data:`RESULTS` is the declarative table of the paper's results; :func:`evaluate` derives one,
:func:`all_results` all of them, :func:`paper_report` gives the typed :class:`PaperReport`, :func:`write_report`
writes it. Each name is imported from
:mod:`.analysis` on first use (see :mod:`driveobs.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_exports

if TYPE_CHECKING:
    from .analysis import RESULTS as RESULTS
    from .analysis import Counts as Counts
    from .analysis import PaperReport as PaperReport
    from .analysis import PaperResult as PaperResult
    from .analysis import RankRow as RankRow
    from .analysis import Result as Result
    from .analysis import all_results as all_results
    from .analysis import evaluate as evaluate
    from .analysis import generic_ranks as generic_ranks
    from .analysis import paper_report as paper_report
    from .analysis import write_report as write_report

#: public name -> the module that defines it (imported on first use: see :mod:`driveobs.lazy`)
_EXPORTS: dict[str, str] = {
    "Counts": ".analysis",
    "PaperReport": ".analysis",
    "PaperResult": ".analysis",
    "RankRow": ".analysis",
    "RESULTS": ".analysis",
    "Result": ".analysis",
    "all_results": ".analysis",
    "evaluate": ".analysis",
    "generic_ranks": ".analysis",
    "paper_report": ".analysis",
    "write_report": ".analysis",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
