"""driveobs: where and why a sensorless electric drive loses observability.

The public API, by job (each name is imported from its module on first use, so ``import driveobs`` is cheap):

- errors: :class:`DriveObsError` and its subclasses (:mod:`driveobs.errors`);
- models: :class:`Model` and its parts, :func:`load_model` / :func:`model_from_toml` / :func:`model_to_toml`
  (the TOML model file), :func:`get_machine` (the library of the paper's machines);
- analysis: :func:`generic_rank`, :func:`rank_at`, :func:`observability_matrix`, :func:`lie_derivatives`,
  :func:`observability_vector`, :func:`induction_conditions`, :func:`unobservability_line`, and the report
  :func:`analyze` and its report :class:`Analysis` (``driveobs analyze``, :mod:`driveobs.studies.analyze`);
- simulation and estimation: :func:`simulate`, :func:`run_ekf`, :class:`EKFConfig`, :class:`Estimate`;
- monitoring: :class:`ObservabilityMonitor`, :class:`MonitorConfig`, :func:`monitor_recording`;
- recordings: :class:`Recording`, :func:`read_recording`, :func:`write_recording`, :class:`RecordingMapping`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .lazy import lazy_exports
from .version import __version__ as __version__

if TYPE_CHECKING:
    from .errors import AnalysisError as AnalysisError
    from .errors import DriveObsError as DriveObsError
    from .errors import EstimationError as EstimationError
    from .errors import ModelError as ModelError
    from .errors import MonitorError as MonitorError
    from .errors import ParameterError as ParameterError
    from .errors import RecordingError as RecordingError
    from .errors import SimulationError as SimulationError
    from .estimation import EKFConfig as EKFConfig
    from .estimation import Estimate as Estimate
    from .estimation import run_ekf as run_ekf
    from .io import RecordingMapping as RecordingMapping
    from .io import read_recording as read_recording
    from .io import write_recording as write_recording
    from .machines import MACHINES as MACHINES
    from .machines import get_machine as get_machine
    from .model import Derived as Derived
    from .model import Model as Model
    from .model import Output as Output
    from .model import Parameter as Parameter
    from .model import Variable as Variable
    from .model import make_symbol as make_symbol
    from .model import symbols as symbols
    from .modelfile import load_model as load_model
    from .modelfile import model_from_toml as model_from_toml
    from .modelfile import model_to_toml as model_to_toml
    from .monitor import MonitorConfig as MonitorConfig
    from .monitor import MonitorResult as MonitorResult
    from .monitor import ObservabilityMonitor as ObservabilityMonitor
    from .monitor import monitor_recording as monitor_recording
    from .observability.conditions import induction_conditions as induction_conditions
    from .observability.conditions import observability_vector as observability_vector
    from .observability.conditions import unobservability_line as unobservability_line
    from .observability.lie import lie_derivatives as lie_derivatives
    from .observability.matrix import observability_matrix as observability_matrix
    from .observability.rank import generic_rank as generic_rank
    from .observability.rank import rank_at as rank_at
    from .recording import Recording as Recording
    from .simulation import simulate as simulate
    from .studies.analyze import Analysis as Analysis
    from .studies.analyze import analyze as analyze

#: public name -> the module that defines it (imported on first use: see :mod:`driveobs.lazy`)
_EXPORTS: dict[str, str] = {
    "AnalysisError": ".errors",
    "DriveObsError": ".errors",
    "EstimationError": ".errors",
    "ModelError": ".errors",
    "MonitorError": ".errors",
    "ParameterError": ".errors",
    "RecordingError": ".errors",
    "SimulationError": ".errors",
    "Derived": ".model",
    "Model": ".model",
    "Output": ".model",
    "Parameter": ".model",
    "Variable": ".model",
    "make_symbol": ".model",
    "symbols": ".model",
    "load_model": ".modelfile",
    "model_from_toml": ".modelfile",
    "model_to_toml": ".modelfile",
    "MACHINES": ".machines",
    "get_machine": ".machines",
    "Analysis": ".studies.analyze",
    "analyze": ".studies.analyze",
    "generic_rank": ".observability.rank",
    "rank_at": ".observability.rank",
    "observability_matrix": ".observability.matrix",
    "lie_derivatives": ".observability.lie",
    "induction_conditions": ".observability.conditions",
    "observability_vector": ".observability.conditions",
    "unobservability_line": ".observability.conditions",
    "simulate": ".simulation",
    "EKFConfig": ".estimation",
    "Estimate": ".estimation",
    "run_ekf": ".estimation",
    "MonitorConfig": ".monitor",
    "MonitorResult": ".monitor",
    "ObservabilityMonitor": ".monitor",
    "monitor_recording": ".monitor",
    "Recording": ".recording",
    "RecordingMapping": ".io",
    "read_recording": ".io",
    "write_recording": ".io",
}

__all__ = sorted([*_EXPORTS, "__version__"])
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
