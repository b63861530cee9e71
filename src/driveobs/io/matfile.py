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

import struct
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .base import (
    DEFAULT_LIMITS,
    RecordingFileError,
    TableSource,
    atomic_target,
    check_claim,
    parse_native_info,
    strings_to_float,
)

if TYPE_CHECKING:
    from .base import Chunks, FloatArray, ReadLimits

__all__ = ["MatSource", "write_mat5"]

_INFO_VAR = "driveobs_info"
#: longest driveobs header accepted in ``driveobs_info``
_MAX_INFO_CHARS = 1 << 20
_MI_MATRIX, _MI_COMPRESSED = 14, 15


def _scipy_errors() -> tuple[type[BaseException], ...]:
    """What scipy.io raises for a truncated or corrupt MAT-file (each is reported with the file's name)."""
    import scipy.io.matlab

    return (
        scipy.io.matlab.MatReadError,
        ValueError,
        TypeError,
        KeyError,
        IndexError,
        AttributeError,
        NotImplementedError,
        RecursionError,
        OSError,
        EOFError,
        struct.error,
        zlib.error,
    )


def _variable_extents(path: Path) -> tuple[int, list[tuple[int, int]]]:
    """The file size and the ``(start, end)`` byte range of every top-level variable of a v5 MAT-file, from
    the tags alone (no data read). A range that ends past the file size means a truncated file."""
    size = path.stat().st_size
    out: list[tuple[int, int]] = []
    with open(path, "rb") as fh:
        head = fh.read(128)
        if len(head) < 128:
            raise RecordingFileError(f"{path}: not a readable MAT file: {size} bytes, shorter than its 128-byte header")
        order = {b"IM": "<", b"MI": ">"}.get(head[126:128])
        if order is None:
            raise RecordingFileError(f"{path}: not a MATLAB v5 MAT-file (no endian indicator in its header)")
        pos = 128
        while pos < size:
            fh.seek(pos)
            tag = fh.read(8)
            if len(tag) < 8:
                end = pos + 8
            else:
                kind, nbytes = struct.unpack(order + "II", tag)
                if kind >> 16:  # small data element: 4 bytes of data in the tag
                    end = pos + 8
                else:
                    end = pos + 8 + nbytes
                    if kind == _MI_MATRIX:
                        end += -nbytes % 8
                    elif kind != _MI_COMPRESSED:
                        raise RecordingFileError(
                            f"{path}: corrupt MAT file: unexpected data element of type {kind} at byte {pos}"
                        )
            out.append((pos, end))
            pos = end
    return size, out


class MatSource(TableSource):
    """A MATLAB v5 MAT-file as a :class:`~driveobs.io.base.TableSource` (v7.3: use ``Hdf5Source(mat=True)``).

    Before anything is loaded, the variables' tags are walked (a file that ends inside a variable is
    refused as truncated, naming the variables before it) and their claimed sizes are checked against
    :class:`~driveobs.io.base.ReadLimits` (a header that claims 1e11 rows in a few kB is refused).
    """

    def __init__(self, path: str | Path, *, group: str = "", limits: ReadLimits = DEFAULT_LIMITS) -> None:
        import scipy.io

        self.path = Path(path)
        self.format = "mat"
        self.group = group.strip("/")
        self.limits = limits
        if not self.path.is_file():
            raise RecordingFileError(f"{self.path}: no such file")
        try:
            with open(self.path, "rb") as fh:
                major, _ = scipy.io.matlab.matfile_version(fh)
            info = scipy.io.whosmat(str(self.path))
        except _scipy_errors() as exc:
            raise RecordingFileError(f"{self.path}: not a readable MAT file, truncated or corrupt ({exc})") from None
        size, extents = _variable_extents(self.path) if major == 1 else (0, [])
        truncated = [k for k, (_, end) in enumerate(extents) if end > size]
        if truncated:
            k = truncated[0]
            before = ", ".join(repr(name) for name, _, _ in info[:k]) or "none"
            raise RecordingFileError(
                f"{self.path}: truncated MAT file: it ends inside its variable number {k + 1} "
                f"(bytes {extents[k][0]}-{extents[k][1]} of a {size}-byte file; the variables "
                f"before it: {before})"
            )
        if major == 1 and len(info) != len(extents):
            raise RecordingFileError(
                f"{self.path}: corrupt MAT file: {len(extents)} variables, of which only {len(info)} can be read"
            )
        shapes: dict[str, tuple[int, ...]] = {}
        classes: dict[str, str] = {}
        for name, shape, cls in info:
            shapes[name] = tuple(int(s) for s in shape)
            classes[name] = cls
        self.native = None
        if _INFO_VAR in classes:
            if int(np.prod(shapes[_INFO_VAR])) > _MAX_INFO_CHARS:
                raise RecordingFileError(
                    f"{self.path}: {_INFO_VAR!r} claims more than {_MAX_INFO_CHARS} characters: not a driveobs header"
                )
            text = self._load([_INFO_VAR])[_INFO_VAR]
            self.native = parse_native_info(
                str(np.asarray(text).ravel()[0]) if np.asarray(text).size else "", str(self.path)
            )
        self._vars: dict[str, Any] | None = None
        if self.group:
            if self.group not in classes:
                raise RecordingFileError(
                    f"{self.path}: no variable {self.group!r} (the file holds: {', '.join(classes) or 'nothing'})"
                )
            if classes[self.group] != "struct":
                raise RecordingFileError(f"{self.path}: {self.group!r} is a {classes[self.group]}, not a struct")
            fields = self._load([self.group])[self.group]
            if not isinstance(fields, dict):
                raise RecordingFileError(f"{self.path}: {self.group!r} is a struct array, not one struct")
            self._vars = fields
            shapes = {k: np.shape(v) for k, v in fields.items()}
            classes = {k: "struct field" for k in fields}
        self._shapes = shapes
        self._classes = classes
        self.columns = tuple(n for n, s in shapes.items() if n != _INFO_VAR and len(s) <= 2 and (len(s) < 2 or 1 in s))
        self.n_rows = max((int(np.prod(shapes[n])) for n in self.columns), default=0)

    def _load(self, names: Sequence[str]) -> dict[str, Any]:
        import scipy.io

        try:
            data = scipy.io.loadmat(str(self.path), variable_names=list(names), simplify_cells=True, mat_dtype=False)
        except _scipy_errors() as exc:
            raise RecordingFileError(f"{self.path}: not a readable MAT file, truncated or corrupt ({exc})") from None
        except MemoryError:
            raise RecordingFileError(
                f"{self.path}: the variables {', '.join(map(repr, names))} do not fit in this "
                "machine's memory (a v7.3 MAT-file is read block by block)"
            ) from None
        missing = [n for n in names if n not in data]
        if missing:
            raise RecordingFileError(f"{self.path}: variable {missing[0]!r} could not be read (truncated file?)")
        return data

    def count_rows(self, names: Sequence[str]) -> int:
        """The common length of ``names``; vectors of different lengths, or longer than the limits allow
        (checked before anything is loaded), are refused."""
        lengths = {n: int(np.prod(self._shapes[n])) for n in names}
        for n, rows in lengths.items():
            check_claim(self.path, rows, len(lengths), self.limits, f"variable {n!r}")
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
        for name, arr in values.items():
            if arr.size != n:
                raise RecordingFileError(
                    f"{self.path}: variable {name!r} holds {arr.size} values but its header says {n}: corrupt file"
                )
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
