"""Exceptions of driveobs, all in one place. Every error a user can cause derives from :class:`DriveObsError`,
and the CLI turns it into a one-line message (``driveobs: error: ...``) and exit code 2.

Each module that raises one of these re-exports it under its old name (``driveobs.recording.RecordingError``,
``driveobs.studies.maps.MapError``, ...), so ``except`` clauses and imports written against those modules still work.
"""

__all__ = [
    "AnalysisError",
    "BenchError",
    "DriveObsError",
    "EstimateError",
    "EstimationError",
    "GeneratedCodeError",
    "MapError",
    "MappingError",
    "MetricsError",
    "MissingChannelError",
    "ModelError",
    "MonitorError",
    "OutputError",
    "ParameterError",
    "PlotError",
    "RecordingError",
    "RecordingFileError",
    "ScenarioError",
    "SimulationError",
    "SweepError",
    "UnitError",
]


class DriveObsError(Exception):
    """Base class of all errors caused by user input."""


# ---------------------------------------------------------------------------------------------- library core
class ModelError(DriveObsError):
    """A model (library, code or file) is inconsistent or cannot be parsed."""


class ParameterError(DriveObsError):
    """A ``--param`` or ``--params`` value is malformed, unknown to the model or violates its constraint."""


class AnalysisError(DriveObsError):
    """An observability analysis was asked for something it cannot do (bad point, bad row selection)."""


class GeneratedCodeError(DriveObsError):
    """A generated module would contain something that is not the generator's own (refused, not run)."""


class SimulationError(DriveObsError):
    """A simulation was set up inconsistently (unknown state or input, bad sample time, undriven input, ...)
    or failed (non-finite state); the message names the field or the time."""


class EstimationError(DriveObsError):
    """An estimator got inconsistent inputs or diverged (NaN state, covariance not positive definite)."""


class MonitorError(DriveObsError):
    """The monitor was set up wrongly or given inconsistent signals; the message names the field."""


# ---------------------------------------------------------------------------------------------- recordings, files
class RecordingError(DriveObsError):
    """A recording is inconsistent (bad time vector, channel length, non-finite value) or cannot be read."""


class MissingChannelError(RecordingError, KeyError):
    """A channel asked for by name is not in the recording."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class RecordingFileError(RecordingError):
    """A recorded file cannot be read or is refused (missing or duplicated column, non-numeric cell, NaN,
    time not increasing, gap, truncated file, ...); the message names the file, the column and the row."""


class UnitError(DriveObsError):
    """A unit spelling cannot be read, or is not of a quantity a recording holds."""


class MappingError(DriveObsError):
    """A mapping file is not valid (TOML syntax, unknown key, unit or value); the message names the key."""


class OutputError(DriveObsError):
    """An output cannot be written (not a folder, not writable, an input in the way, disk full)."""


# ---------------------------------------------------------------------------------------------- applications
class ScenarioError(DriveObsError):
    """A scenario cannot be found or its file is wrong; the message names the file and the field."""


class MetricsError(DriveObsError):
    """A metric was asked for on inconsistent data (unknown signal, empty window, shape mismatch)."""


class PlotError(DriveObsError):
    """A figure names a signal that the run does not have."""


class EstimateError(DriveObsError):
    """``driveobs estimate`` was given inconsistent inputs (configuration, recording, model)."""


class MapError(DriveObsError):
    """A map was asked for with a bad option or an unsuitable model; the message names the option."""


class BenchError(DriveObsError):
    """A bench-like recording was asked for with inconsistent settings."""


class SweepError(DriveObsError):
    """A sweep file is wrong or a sweep cannot run or resume; the message names the file and the field."""


class ReportError(DriveObsError):
    """An output folder cannot be turned into an HTML report; the message names the folder or the file."""
