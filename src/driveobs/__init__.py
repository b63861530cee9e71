"""driveobs: where and why a sensorless electric drive loses observability."""

from .errors import AnalysisError, DriveObsError, ModelError
from .model import Derived, Model, Output, Parameter, Variable, make_symbol, symbols

__version__ = "0.1.0"

__all__ = [
    "AnalysisError",
    "Derived",
    "DriveObsError",
    "Model",
    "ModelError",
    "Output",
    "Parameter",
    "Variable",
    "__version__",
    "make_symbol",
    "symbols",
]
