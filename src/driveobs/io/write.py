"""Writing a :class:`~driveobs.recording.Recording` to CSV, Parquet, MAT (v5 or v7.3) or HDF5, atomically.

Every format keeps the channel names and order, the values bit for bit, the units and the metadata, so
that :func:`driveobs.io.read_recording` without a mapping gives back an equal recording
(:meth:`Recording.equals`). Where a format restricts names (MATLAB variables, HDF5 datasets), the channel
is stored under a safe name and the real one is kept in the file's driveobs header.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..recording import Recording
from .base import NativeInfo, RecordingFileError, native_info_json
from .read import _EXTENSIONS, _check_printable

__all__ = ["WRITE_FORMATS", "write_recording"]

#: formats :func:`write_recording` writes (``mat`` is version 5, ``mat73`` version 7.3)
WRITE_FORMATS = ("csv", "parquet", "mat", "mat73", "hdf5")


def write_recording(rec: Recording, path: str | os.PathLike[str], *, format: str | None = None) -> Path:
    """Write ``rec`` to ``path`` (temporary file, then rename).

    Parameters
    ----------
    rec
        The recording.
    path
        The file. ``.csv`` (``.csv.gz`` compressed), ``.parquet``, ``.mat`` (v5), ``.h5``/``.hdf5``.
    format
        One of :data:`WRITE_FORMATS`; default from the file name (``mat73`` must be asked for).

    Returns
    -------
    Path
        The file written.
    """
    from .csvfile import write_csv
    from .hdf5file import _hdf5_names, matlab_names, write_hdf5, write_mat73
    from .matfile import write_mat5

    target = Path(path)
    fmt = format or _EXTENSIONS.get(target.suffix.lower())
    if fmt is None:
        raise RecordingFileError(
            f"{target}: cannot tell the format from the name; give format= one of {', '.join(WRITE_FORMATS)}"
        )
    if fmt not in WRITE_FORMATS:
        raise RecordingFileError(f"{target}: cannot write format {fmt!r} (one of {', '.join(WRITE_FORMATS)})")
    names = list(rec.channels)
    _check_printable(target, names, rec.units)  # what the readers refuse is not written
    if fmt == "parquet":
        return rec.save_parquet(target)
    if fmt == "csv":
        info = NativeInfo(tuple(names), tuple(names), dict(rec.units), dict(rec.metadata))
        cols = {"t": rec.t, **rec.channels}
        return write_csv(cols, target, comments=[f"driveobs: {native_info_json(info)}"])
    if fmt in ("mat", "mat73"):
        vars_ = matlab_names(names)
        info = NativeInfo(tuple(names), tuple(vars_), dict(rec.units), dict(rec.metadata))
        cols = {"t": rec.t, **{v: rec.channels[n] for n, v in zip(names, vars_, strict=True)}}
        if fmt == "mat":
            return write_mat5(cols, target, info=native_info_json(info))
        return write_mat73(cols, target, info=native_info_json(info))
    sets = _hdf5_names(names)
    info = NativeInfo(tuple(names), tuple(sets), dict(rec.units), dict(rec.metadata))
    cols = {"t": rec.t, **{v: rec.channels[n] for n, v in zip(names, sets, strict=True)}}
    units = {"t": "s", **{v: rec.units[n] for n, v in zip(names, sets, strict=True)}}
    return write_hdf5(cols, target, native=info, units=units)
