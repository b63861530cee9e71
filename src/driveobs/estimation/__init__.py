"""State estimation over recorded or simulated signals: the discrete EKF of the paper's figure ``ekf``.

Each name is imported from its module on first use (see :mod:`driveobs.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .consistency import NISSummary as NISSummary
    from .consistency import nis_bounds as nis_bounds
    from .consistency import nis_windows as nis_windows
    from .consistency import output_errors as output_errors
    from .consistency import output_fit as output_fit
    from .consistency import output_residuals as output_residuals
    from .ekf import EKF_VERSION as EKF_VERSION
    from .ekf import BatchEstimate as BatchEstimate
    from .ekf import EKFConfig as EKFConfig
    from .ekf import Estimate as Estimate
    from .ekf import EstimationError as EstimationError
    from .ekf import ekf_module as ekf_module
    from .ekf import run_ekf as run_ekf
    from .ekf import run_ekf_batch as run_ekf_batch
    from .ekf import wrap_angle as wrap_angle

#: public name -> the module that defines it (imported on first use: see :mod:`driveobs.lazy`)
_EXPORTS: dict[str, str] = {
    "NISSummary": ".consistency",
    "nis_bounds": ".consistency",
    "nis_windows": ".consistency",
    "output_errors": ".consistency",
    "output_fit": ".consistency",
    "output_residuals": ".consistency",
    "EKF_VERSION": ".ekf",
    "BatchEstimate": ".ekf",
    "EKFConfig": ".ekf",
    "Estimate": ".ekf",
    "EstimationError": ".ekf",
    "ekf_module": ".ekf",
    "run_ekf": ".ekf",
    "run_ekf_batch": ".ekf",
    "wrap_angle": ".ekf",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
