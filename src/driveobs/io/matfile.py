"""MATLAB MAT-files: version 5 through :mod:`scipy.io`, version 7.3 (HDF5) through :mod:`.hdf5file`.

Columns are the vector variables of the file (``N x 1`` or ``1 x N``), or the vector fields of the struct
named by the mapping's ``group``. A v5 file has no partial reads: the variables used are loaded whole
(``loadmat(variable_names=...)``) and then handed out in blocks; for files of tens of millions of samples
save with ``-v7.3``, which is read block by block.

Files written by driveobs hold ``t`` and one double column vector per channel (named after the channel
when it is a valid MATLAB name, else ``ch<k>``) and the char variable ``driveobs_info`` (channel names,
units and metadata as JSON).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .base import (
    Chunks,
    FloatArray,
    RecordingFileError,
    TableSource,
    atomic_target,
    parse_native_info,
    strings_to_float,
)

__all__ = ["MatSource", "write_mat5"]

_INFO_VAR = "driveobs_info"


class MatSource(TableSource):
    """A MATLAB v5 MAT-file as a :class:`~driveobs.io.base.TableSource` (v7.3: use ``Hdf5Source(mat=True)``)."""

    def __init__(self, path: str | Path, *, group: str = "") -> None:
        import scipy.io

        self.path = Path(path)
        self.format = "mat"
        self.group = group.strip("/")
        if not self.path.is_file():
            raise RecordingFileError(f"{self.path}: no such file")
        try:
            info = scipy.io.whosmat(str(self.path))
        except Exception as exc:  # scipy raises several types for a bad file
            raise RecordingFileError(f"{self.path}: not a readable MAT file, truncated or corrupt ({exc})") from None
        shapes: dict[str, tuple[int, ...]] = {}
        classes: dict[str, str] = {}
        for name, shape, cls in info:
            shapes[name] = tuple(int(s) for s in shape)
            classes[name] = cls
        self.native = None
        if _INFO_VAR in classes:
            text = self._load([_INFO_VAR])[_INFO_VAR]
            self.native = parse_native_info(str(np.asarray(text).ravel()[0]) if np.asarray(text).size else "",
                                            str(self.path))  # fmt: skip
        self._vars: dict[str, Any] | None = None
        if self.group:
            if self.group not in classes:
                raise RecordingFileError(f"{self.path}: no variable {self.group!r} (the file holds: "
                                         f"{', '.join(classes) or 'nothing'})")  # fmt: skip
            if classes[self.group] != "struct":
                raise RecordingFileError(f"{self.path}: {self.group!r} is a {classes[self.group]}, not a struct")
            struct = self._load([self.group])[self.group]
            if not isinstance(struct, dict):
                raise RecordingFileError(f"{self.path}: {self.group!r} is a struct array, not one struct")
            self._vars = struct
            shapes = {k: np.shape(v) for k, v in struct.items()}
            classes = {k: "struct field" for k in struct}
        self._shapes = shapes
        self._classes = classes
        self.columns = tuple(
            n for n, s in shapes.items() if n != _INFO_VAR and len(s) <= 2 and (len(s) < 2 or 1 in s)
        )
        self.n_rows = max((int(np.prod(shapes[n])) for n in self.columns), default=0)

    def _load(self, names: Sequence[str]) -> dict[str, Any]:
        import scipy.io

        try:
            data = scipy.io.loadmat(str(self.path), variable_names=list(names), simplify_cells=True, mat_dtype=False)
        except Exception as exc:  # scipy raises several types for a bad file
            raise RecordingFileError(f"{self.path}: not a readable MAT file, truncated or corrupt ({exc})") from None
        missing = [n for n in names if n not in data]
        if missing:
            raise RecordingFileError(f"{self.path}: variable {missing[0]!r} could not be read (truncated file?)")
        return data

    def count_rows(self, names: Sequence[str]) -> int:
        """The common length of ``names``; vectors of different lengths are refused."""
        lengths = {n: int(np.prod(self._shapes[n])) for n in names}
        if len(set(lengths.values())) > 1:
            items = sorted(lengths.items(), key=lambda kv: kv[1])
            (a, na), (b, nb) = items[0], items[-1]
            raise RecordingFileError(f"{self.path}: variable {a!r} has {na} elements but {b!r} has {nb}")
        return next(iter(lengths.values()), 0)

    def _values(self, names: Sequence[str]) -> dict[str, np.ndarray]:
        data = self._vars if self._vars is not None else self._load(names)
        out: dict[str, np.ndarray] = {}
        for name in names:
            v = data[name]
            arr = np.atleast_1d(np.asarray(v))
            if arr.dtype.kind not in "fiubSUO":
                raise RecordingFileError(f"{self.path}: variable {name!r} is a {arr.dtype}, not numbers")
            if self._classes.get(name) == "char" or (arr.dtype.kind == "U" and arr.size == 1):
                raise RecordingFileError(f"{self.path}: variable {name!r} is text (MATLAB char), not numbers")
            out[name] = arr.ravel()
        return out

    def chunks(self, names: Sequence[str], chunk_rows: int, skip_rows: int = 0) -> Chunks:
        n = self.count_rows(names)
        values = self._values(names)
        for r0 in range(skip_rows, n, chunk_rows):
            r1 = min(r0 + chunk_rows, n)
            out: dict[str, FloatArray] = {}
            for name, arr in values.items():
                part = arr[r0:r1]
                if part.dtype.kind in "fiub":
                    out[name] = np.ascontiguousarray(part, dtype=np.float64)
                else:
                    out[name] = strings_to_float(list(part), str(self.path), name, r0)
            yield r0, out


def write_mat5(columns: Mapping[str, np.ndarray], path: str | Path, *, info: str | None = None) -> Path:
    """Write columns as column vectors of a MATLAB v5 MAT-file (zlib-compressed), atomically.

    Parameters
    ----------
    columns
        Variable name (a MATLAB identifier) -> 1-D numeric array (dtypes kept).
    info
        Text stored in the char variable ``driveobs_info``.
    """
    import scipy.io

    target = Path(path)
    data: dict[str, Any] = {name: np.asarray(v).reshape(-1, 1) for name, v in columns.items()}
    if info is not None:
        data[_INFO_VAR] = info
    with atomic_target(target) as tmp:
        scipy.io.savemat(str(tmp), data, appendmat=False, format="5", do_compression=True, oned_as="column")
    return target
