"""State estimation over recorded or simulated signals: the discrete EKF of the paper's figure ``ekf``."""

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
    "ekf_module",
    "run_ekf",
    "run_ekf_batch",
    "wrap_angle",
]
