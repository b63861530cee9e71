"""Recordings in and out: CSV, Parquet, MATLAB (v5 and v7.3) and HDF5 files, and the mapping file that says
which column is which signal (the paper's section 6 runs the EKF on bench recordings; users bring theirs).

- :func:`read_recording` / :func:`read_recording_report`: a file (with a :class:`RecordingMapping`, or a
  file written by driveobs) -> :class:`~driveobs.recording.Recording`, read in blocks, checked, optionally
  repaired (:mod:`driveobs.io.read`);
- :func:`write_recording`: a recording -> any format, exactly and atomically (:mod:`driveobs.io.write`);
- :mod:`driveobs.io.mapping`: the TOML mapping file; :mod:`driveobs.io.units`: units (read by pint);
- :class:`ReadLimits`: what a file may claim (rows, bytes per byte of file, blank lines, chunk size).

Each name is imported from its module on first use (see :mod:`driveobs.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .base import DEFAULT_LIMITS as DEFAULT_LIMITS
    from .base import NativeInfo as NativeInfo
    from .base import ReadLimits as ReadLimits
    from .base import RecordingFileError as RecordingFileError
    from .base import TableSource as TableSource
    from .mapping import FORMATS as FORMATS
    from .mapping import FileOptions as FileOptions
    from .mapping import MappingError as MappingError
    from .mapping import RecordingMapping as RecordingMapping
    from .mapping import Repairs as Repairs
    from .mapping import SignalSpec as SignalSpec
    from .mapping import TimeSpec as TimeSpec
    from .read import ReadOptions as ReadOptions
    from .read import ReadReport as ReadReport
    from .read import detect_format as detect_format
    from .read import open_source as open_source
    from .read import read_recording as read_recording
    from .read import read_recording_report as read_recording_report
    from .units import QUANTITIES as QUANTITIES
    from .units import Unit as Unit
    from .units import UnitError as UnitError
    from .units import find_unit as find_unit
    from .units import parse_unit as parse_unit
    from .write import WRITE_FORMATS as WRITE_FORMATS
    from .write import write_recording as write_recording

#: public name -> the module that defines it (imported on first use: see :mod:`driveobs.lazy`)
_EXPORTS: dict[str, str] = {
    "DEFAULT_LIMITS": ".base",
    "NativeInfo": ".base",
    "ReadLimits": ".base",
    "RecordingFileError": ".base",
    "TableSource": ".base",
    "FORMATS": ".mapping",
    "FileOptions": ".mapping",
    "MappingError": ".mapping",
    "RecordingMapping": ".mapping",
    "Repairs": ".mapping",
    "SignalSpec": ".mapping",
    "TimeSpec": ".mapping",
    "ReadOptions": ".read",
    "ReadReport": ".read",
    "detect_format": ".read",
    "open_source": ".read",
    "read_recording": ".read",
    "read_recording_report": ".read",
    "QUANTITIES": ".units",
    "Unit": ".units",
    "UnitError": ".units",
    "find_unit": ".units",
    "parse_unit": ".units",
    "WRITE_FORMATS": ".write",
    "write_recording": ".write",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
