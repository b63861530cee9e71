"""What every file format provides: a table of named columns read in chunks of rows.

A :class:`TableSource` opens one file and knows its column names, its number of data rows (exact, or an
upper bound for CSV) and, for files written by driveobs, the recording's channel names, units and metadata
(:class:`NativeInfo`). :meth:`TableSource.chunks` yields consecutive blocks of rows of the columns asked
for, as float64 arrays (missing cells as NaN), so that a reader never holds more than one block beyond its
output arrays. Rows are counted from 0 in the code and from 1 in messages, which name the file, the column
and the row (and, for CSV, the line).
"""

from __future__ import annotations

import json
import os
import tempfile
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..recording import RecordingError

__all__ = [
    "FORMAT_TAG",
    "Chunks",
    "NativeInfo",
    "RecordingFileError",
    "TableSource",
    "atomic_target",
    "native_info_json",
    "parse_native_info",
    "strings_to_float",
]

FloatArray = NDArray[np.float64]
#: what :meth:`TableSource.chunks` yields: ``(first row, {column: float64 values})``
Chunks = Iterator[tuple[int, dict[str, FloatArray]]]

#: format tag of the files driveobs writes (as in :mod:`driveobs.recording`)
FORMAT_TAG = "driveobs.recording/1"


class RecordingFileError(RecordingError):
    """A recorded file cannot be read or is refused (missing or duplicated column, non-numeric cell, NaN,
    time not increasing, gap, truncated file, ...); the message names the file, the column and the row."""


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


class atomic_target:  # noqa: N801 - used as a context manager like open()
    """``with atomic_target(path) as tmp:`` write ``tmp``; on success it replaces ``path`` (``os.replace``), on
    error it is removed, so a reader never sees a half-written file."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        os.close(fd)
        self.tmp = Path(tmp)
        return self.tmp

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        assert self.tmp is not None
        if exc_type is None:
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
