"""Recordings in and out: CSV, Parquet, MATLAB (v5 and v7.3) and HDF5 files, and the mapping file that says
which column is which signal (the paper's section 6 runs the EKF on bench recordings; users bring theirs).

- :func:`read_recording` / :func:`read_recording_report`: a file (with a :class:`RecordingMapping`, or a
  file written by driveobs) -> :class:`~driveobs.recording.Recording`, read in blocks, checked, optionally
  repaired (:mod:`driveobs.io.read`);
- :func:`write_recording`: a recording -> any format, exactly and atomically (:mod:`driveobs.io.write`);
- :mod:`driveobs.io.mapping`: the TOML mapping file; :mod:`driveobs.io.units`: units (read by pint);
- :class:`ReadLimits`: what a file may claim (rows, bytes per byte of file, blank lines, chunk size).
"""

from .base import DEFAULT_LIMITS, NativeInfo, ReadLimits, RecordingFileError, TableSource
from .mapping import FORMATS, FileOptions, MappingError, RecordingMapping, Repairs, SignalSpec, TimeSpec
from .read import ReadReport, detect_format, open_source, read_recording, read_recording_report
from .units import QUANTITIES, Unit, UnitError, find_unit, parse_unit
from .write import WRITE_FORMATS, write_recording

__all__ = [
    "DEFAULT_LIMITS",
    "FORMATS",
    "QUANTITIES",
    "WRITE_FORMATS",
    "FileOptions",
    "MappingError",
    "NativeInfo",
    "ReadLimits",
    "ReadReport",
    "RecordingFileError",
    "RecordingMapping",
    "Repairs",
    "SignalSpec",
    "TableSource",
    "TimeSpec",
    "Unit",
    "UnitError",
    "detect_format",
    "find_unit",
    "open_source",
    "parse_unit",
    "read_recording",
    "read_recording_report",
    "write_recording",
]
