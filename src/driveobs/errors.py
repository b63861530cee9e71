"""Exceptions of driveobs. Every error a user can cause derives from :class:`DriveObsError`, and the CLI
turns it into a one-line message and a non-zero exit code."""


class DriveObsError(Exception):
    """Base class of all errors caused by user input."""


class ModelError(DriveObsError):
    """A model (library, code or file) is inconsistent or cannot be parsed."""


class AnalysisError(DriveObsError):
    """An observability analysis was asked for something it cannot do (bad point, bad row selection)."""
