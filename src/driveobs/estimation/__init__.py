"""State estimation over recorded or simulated signals: the discrete EKF of the paper's figure ``ekf``."""

from .consistency import NISSummary, nis_bounds, nis_windows, output_errors, output_fit, output_residuals
from .ekf import (
    EKF_VERSION,
    BatchEstimate,
    EKFConfig,
    Estimate,
    EstimationError,
    ekf_module,
    run_ekf,
    run_ekf_batch,
    wrap_angle,
)

__all__ = [
    "EKF_VERSION",
    "BatchEstimate",
    "EKFConfig",
    "Estimate",
    "EstimationError",
    "NISSummary",
    "ekf_module",
    "nis_bounds",
    "nis_windows",
    "output_errors",
    "output_fit",
    "output_residuals",
    "run_ekf",
    "run_ekf_batch",
    "wrap_angle",
]
