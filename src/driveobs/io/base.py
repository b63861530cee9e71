"""What every file format provides: a table of named columns read in chunks of rows.

A :class:`TableSource` opens one file and knows its column names, its number of data rows (exact, or an
upper bound for CSV) and, for files written by driveobs, the recording's channel names, units and metadata
(:class:`NativeInfo`). :meth:`TableSource.chunks` yields consecutive blocks of rows of the columns asked
for, as float64 arrays (missing cells as NaN), so that a reader never holds more than one block beyond its
output arrays. Rows are counted from 0 in the code and from 1 in messages, which name the file, the column
and the row (and, for CSV, the line).

A file can claim more than it holds (a 4.6 kB HDF5 file whose datasets say 1e11 rows; a gzip-compressed CSV
of billions of blank lines). :class:`ReadLimits` bounds what a file may make the reader allocate, and
:func:`check_claim` refuses a claim beyond them *before* any array of that size exists:

- at most ``max_rows`` data rows (default 1e9);
- the output arrays (8 bytes per row and array) at most ``max_expansion`` times the file's size plus
  :data:`SLACK_BYTES` (default 1024: more than any recording compresses; deflate cannot exceed 1032);
- at most ``max_blank_lines`` blank lines in a CSV file (default 10 000);
- an HDF5 chunk at most ``max_chunk_bytes`` decompressed (default 256 MiB: a chunk is decompressed whole).
"""

from __future__ import annotations

import json
import os
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import RecordingError, RecordingFileError

__all__ = [
    "DEFAULT_LIMITS",
    "FORMAT_TAG",
    "SLACK_BYTES",
    "Chunks",
    "NativeInfo",
    "ReadLimits",
    "RecordingFileError",
    "TableSource",
    "atomic_target",
    "check_claim",
    "native_info_json",
    "parse_native_info",
    "strings_to_float",
]

FloatArray = NDArray[np.float64]
#: what :meth:`TableSource.chunks` yields: ``(first row, {column: float64 values})``
Chunks = Iterator[tuple[int, dict[str, FloatArray]]]

#: format tag of the files driveobs writes (as in :mod:`driveobs.recording`)
FORMAT_TAG = "driveobs.recording/1"


#: bytes any file may claim beyond ``max_expansion`` times its size (headers of a small file)
SLACK_BYTES = 1 << 16


@dataclass(frozen=True)
class ReadLimits:
    """What a recorded file may make the reader allocate (see the module docstring).

    Attributes
    ----------
    max_rows
        Largest number of data rows (samples) of a file.
    max_expansion
        Largest ratio of the bytes allocated for the output arrays (8 per row and array) to the size of the
        file (plus :data:`SLACK_BYTES`): a file cannot claim data it does not hold.
    max_blank_lines
        Largest number of blank lines in a CSV file (each data row is one line).
    max_chunk_bytes
        Largest decompressed size of one HDF5 chunk (a chunk is decompressed whole to read any row of it).
    """

    max_rows: int = 1_000_000_000
    max_expansion: float = 1024.0
    max_blank_lines: int = 10_000
    max_chunk_bytes: int = 1 << 28

    def __post_init__(self) -> None:
        for name in ("max_rows", "max_blank_lines", "max_chunk_bytes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise RecordingError(f"ReadLimits.{name} must be a non-negative integer, got {value!r}")
        if not (isinstance(self.max_expansion, (int, float)) and self.max_expansion > 0):
            raise RecordingError(f"ReadLimits.max_expansion must be positive, got {self.max_expansion!r}")


#: the limits used unless a reader is given others
DEFAULT_LIMITS = ReadLimits()


def check_claim(path: Path, rows: int, arrays: int, limits: ReadLimits, what: str) -> None:
    """Refuse ``rows`` rows of ``arrays`` float64 arrays from ``path`` if they exceed ``limits``.

    Parameters
    ----------
    path
        The file (its size on disk bounds what it may claim).
    rows, arrays
        The rows the file claims and the number of arrays of that length the reader would allocate.
    what
        What claims them, for the message (e.g. ``"dataset 'x'"``).

    Raises
    ------
    RecordingFileError
        Naming the file, ``what`` and the limit.
    """
    if rows > limits.max_rows:
        raise RecordingFileError(
            f"{path}: {what}: {rows} rows claimed, more than the limit of {limits.max_rows} rows (ReadLimits.max_rows)"
        )
    size = path.stat().st_size
    need = 8 * rows * max(arrays, 1)
    allowed = limits.max_expansion * (size + SLACK_BYTES)
    if need > allowed:
        raise RecordingFileError(
            f"{path}: {what}: {rows} rows claimed, which would need {need / 2**20:.1f} MiB for {max(arrays, 1)} "
            f"array(s) from a file of {size} bytes, more than {limits.max_expansion:g} times its size "
            "(ReadLimits.max_expansion): the file is corrupt or does not hold the data it claims"
        )


@dataclass(frozen=True)
class NativeInfo:
    """What a file written by driveobs says about the recording it holds.

    Attributes
    ----------
    channels
        Channel names in order.
    columns
        The file's column (variable, dataset) holding each channel; the time is in ``time_column``.
    units
        Channel -> unit.
    metadata
        The recording's metadata.
    time_column
        Column of the time vector.
    """

    channels: tuple[str, ...]
    columns: tuple[str, ...]
    units: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    time_column: str = "t"


def native_info_json(info: NativeInfo) -> str:
    """The info as one line of ASCII JSON (safe in CSV comments, MAT char arrays and HDF5 attributes)."""
    return json.dumps(
        {
            "format": FORMAT_TAG,
            "time": info.time_column,
            "channels": [[c, col] for c, col in zip(info.channels, info.columns, strict=True)],
            "units": info.units,
            "metadata": info.metadata,
        },
        ensure_ascii=True,
        allow_nan=False,
        separators=(",", ":"),
    )


def parse_native_info(text: str, where: str) -> NativeInfo:
    """Inverse of :func:`native_info_json`.

    Raises
    ------
    RecordingFileError
        If the text is not the info of a driveobs recording.
    """
    try:
        data = json.loads(text)
        if data.get("format") != FORMAT_TAG:
            raise ValueError(f"format {data.get('format')!r}")
        pairs = data["channels"]
        channels = tuple(str(c) for c, _ in pairs)
        columns = tuple(str(col) for _, col in pairs)
        units = {str(k): str(v) for k, v in dict(data.get("units", {})).items()}
        metadata = dict(data.get("metadata", {}))
        time_column = str(data.get("time", "t"))
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise RecordingFileError(f"{where}: corrupt driveobs header ({exc})") from None
    except RecursionError:
        raise RecordingFileError(f"{where}: corrupt driveobs header (nested too deeply)") from None
    return NativeInfo(channels, columns, units, metadata, time_column)


def strings_to_float(values: Sequence[Any] | NDArray[Any], where: str, column: str, row0: int) -> FloatArray:
    """Parse text cells as numbers; empty, ``NaN`` and ``NA`` cells become NaN.

    Raises
    ------
    RecordingFileError
        At the first cell that is not a number, naming ``where`` (the file), the column and the row.
    """
    out = np.empty(len(values), dtype=np.float64)
    for k, v in enumerate(values):
        if v is None:
            out[k] = np.nan
            continue
        if isinstance(v, bytes):
            v = v.decode("utf-8", "replace")
        text = str(v).strip()
        if text in ("", "NA", "N/A", "NaN", "nan", "null", "NULL"):
            out[k] = np.nan
            continue
        try:
            out[k] = float(text)
        except ValueError:
            raise RecordingFileError(
                f"{where}: column {column!r}, row {row0 + k + 1}: {text[:40]!r} is not a number"
            ) from None
    return out


class TableSource(ABC):
    """An open file seen as a table of columns.

    Attributes
    ----------
    path
        The file.
    format
        ``"csv"``, ``"parquet"``, ``"mat"`` or ``"hdf5"``.
    columns
        Column names in file order (a name may appear twice; readers refuse to use it then).
    n_rows
        Number of data rows (for CSV an upper bound: blank lines are not rows).
    native
        For files written by driveobs, what they say about the recording; else ``None``.
    """

    path: Path
    format: str
    columns: tuple[str, ...]
    n_rows: int
    native: NativeInfo | None = None

    @abstractmethod
    def chunks(self, names: Sequence[str], chunk_rows: int, skip_rows: int = 0) -> Chunks:
        """Blocks of consecutive rows of ``names``: ``(first row, {name: float64 values})``.

        Rows before ``skip_rows`` are not read (for CSV they are not even parsed).
        """

    def where(self, row: int) -> str:
        """How a message names data row ``row`` (0-based): ``"row 12"`` (1-based)."""
        return f"row {row + 1}"

    def close(self) -> None:  # noqa: B027 - optional for a source
        """Release the file (nothing to do by default)."""

    def __enter__(self) -> TableSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def atomic_target(path: str | os.PathLike[str]) -> AbstractContextManager[Path]:
    """``with atomic_target(path) as tmp:`` write ``tmp``; on success it replaces ``path``, on any error
    (Ctrl-C included) it is removed, so a reader never sees a half-written file: the one atomic writer of
    driveobs, :func:`driveobs.atomic.atomic_path` (fsync, then a rename; ``OSError`` -> a one-line
    :class:`~driveobs.atomic.OutputError` naming the file)."""
    from ..atomic import atomic_path

    return atomic_path(path)
