"""HDF5 files and MATLAB v7.3 MAT-files (which are HDF5 with a 512-byte MATLAB header), through h5py.

Columns are the one-dimensional datasets of a group (shape ``(N,)``, ``(N, 1)`` or ``(1, N)``; MATLAB
writes an ``N x 1`` vector as ``(1, N)``), or the fields of a compound (table) dataset when the mapping's
``group`` names one. Rows are read by slicing the datasets, so only one block is in memory at a time.

Files written by driveobs: HDF5 with the datasets ``t`` and one per channel (attribute ``unit``) and the
root attribute ``driveobs`` (channel names, units and metadata as JSON); MAT v7.3 with one MATLAB double
column vector per channel and the char variable ``driveobs_info`` holding the same JSON, readable in MATLAB
with ``load``.
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .base import (
    Chunks,
    FloatArray,
    NativeInfo,
    RecordingFileError,
    TableSource,
    atomic_target,
    native_info_json,
    parse_native_info,
    strings_to_float,
)

__all__ = ["Hdf5Source", "is_mat73", "matlab_names", "write_hdf5", "write_mat73"]

_MAT73_TAG = b"MATLAB 7.3 MAT-file"
_NATIVE_ATTR = "driveobs"
_INFO_VAR = "driveobs_info"
_MATLAB_CLASS = {
    np.dtype(np.float64): "double",
    np.dtype(np.float32): "single",
    np.dtype(np.int8): "int8",
    np.dtype(np.int16): "int16",
    np.dtype(np.int32): "int32",
    np.dtype(np.int64): "int64",
    np.dtype(np.uint8): "uint8",
    np.dtype(np.uint16): "uint16",
    np.dtype(np.uint32): "uint32",
    np.dtype(np.uint64): "uint64",
    np.dtype(np.bool_): "logical",
}


def is_mat73(path: Path) -> bool:
    """Whether ``path`` starts with the MATLAB 7.3 header."""
    with open(path, "rb") as fh:
        return fh.read(len(_MAT73_TAG)) == _MAT73_TAG


def _matlab_char(ds: Any) -> str:
    codes = np.asarray(ds[()]).ravel()
    return "".join(chr(int(c)) for c in codes)


class Hdf5Source(TableSource):
    """An HDF5 file (or a MATLAB v7.3 MAT-file) as a :class:`~driveobs.io.base.TableSource`.

    Parameters
    ----------
    path
        The file.
    group
        Group (or compound dataset) holding the columns; ``""`` for the root.
    mat
        Read as a MAT-file (reported format ``"mat"``; MATLAB's own groups are skipped).
    """

    def __init__(self, path: str | Path, *, group: str = "", mat: bool = False) -> None:
        import h5py

        self.path = Path(path)
        self.format = "mat" if mat else "hdf5"
        if not self.path.is_file():
            raise RecordingFileError(f"{self.path}: no such file")
        try:
            self._f = h5py.File(str(self.path), "r")
        except (OSError, ValueError) as exc:
            kind = "MAT v7.3" if mat else "HDF5"
            raise RecordingFileError(f"{self.path}: not a readable {kind} file, truncated or corrupt ({exc})") from None
        try:
            self._open_group(group, mat)
        except BaseException:
            self._f.close()
            raise

    def _open_group(self, group: str, mat: bool) -> None:
        import h5py

        f = self._f
        self.native = None
        if _NATIVE_ATTR in f.attrs:
            self.native = parse_native_info(str(f.attrs[_NATIVE_ATTR]), str(self.path))
        elif mat and _INFO_VAR in f:
            self.native = parse_native_info(_matlab_char(f[_INFO_VAR]), str(self.path))
        where = group.strip("/")
        node: Any = f
        if where:
            if where not in f:
                raise RecordingFileError(f"{self.path}: no group {group!r} (the root holds: {', '.join(f.keys())})")
            node = f[where]
        self._compound: Any = None
        self._datasets: dict[str, Any] = {}
        if isinstance(node, h5py.Dataset):
            if node.dtype.names is None:
                raise RecordingFileError(f"{self.path}: {group!r} is a dataset, not a group or a table")
            self._compound = node
            self.columns = tuple(node.dtype.names)
            self.n_rows = int(node.shape[0]) if node.ndim else 1
            return
        names: list[str] = []
        for key, item in node.items():
            if key.startswith("#") or (mat and key == _INFO_VAR):
                continue
            if isinstance(item, h5py.Dataset) and item.ndim in (1, 2) and (item.ndim == 1 or 1 in item.shape):
                names.append(key)
                self._datasets[key] = item
        self.columns = tuple(names)
        self._node = node
        self.n_rows = max((self._length(d) for d in self._datasets.values()), default=0)

    @staticmethod
    def _length(ds: Any) -> int:
        return int(ds.shape[0]) if ds.ndim == 1 else int(max(ds.shape))

    def _dataset(self, name: str) -> Any:
        import h5py

        if name in self._datasets:
            return self._datasets[name]
        item = self._node.get(name) if self._compound is None else None
        if not isinstance(item, h5py.Dataset):
            raise RecordingFileError(f"{self.path}: no dataset {name!r}")
        self._datasets[name] = item
        return item

    def count_rows(self, names: Sequence[str]) -> int:
        """The common number of rows of ``names``; datasets of different lengths are refused."""
        if self._compound is not None:
            return self.n_rows
        lengths = {n: self._length(self._dataset(n)) for n in names}
        if len(set(lengths.values())) > 1:
            items = sorted(lengths.items(), key=lambda kv: kv[1])
            (a, na), (b, nb) = items[0], items[-1]
            raise RecordingFileError(f"{self.path}: dataset {a!r} has {na} rows but {b!r} has {nb}")
        return next(iter(lengths.values()), 0)

    def _read(self, name: str, r0: int, r1: int) -> FloatArray:
        if self._compound is not None:
            values = self._compound[r0:r1][name]
        else:
            ds = self._dataset(name)
            if ds.ndim == 1:
                values = ds[r0:r1]
            elif ds.shape[0] == 1:
                values = ds[0, r0:r1]
            else:
                values = ds[r0:r1, 0]
        values = np.asarray(values)
        if self.format == "mat" and self._compound is None:
            cls = self._dataset(name).attrs.get("MATLAB_class")
            if isinstance(cls, bytes):
                cls = cls.decode()
            if cls == "char":
                raise RecordingFileError(f"{self.path}: variable {name!r} is text (MATLAB char), not numbers")
        kind = values.dtype.kind
        if kind in "fiub":
            return np.ascontiguousarray(values, dtype=np.float64)
        if kind in "SUO":
            return strings_to_float(list(values), str(self.path), name, r0)
        raise RecordingFileError(f"{self.path}: dataset {name!r} has type {values.dtype}, which is not numeric")

    def chunks(self, names: Sequence[str], chunk_rows: int, skip_rows: int = 0) -> Chunks:
        n = self.count_rows(names)
        for r0 in range(skip_rows, n, chunk_rows):
            r1 = min(r0 + chunk_rows, n)
            try:
                out = {name: self._read(name, r0, r1) for name in names}
            except (OSError, ValueError, KeyError) as exc:
                raise RecordingFileError(
                    f"{self.path}: cannot read rows {r0 + 1}-{r1} (corrupt file?): {exc}"
                ) from None
            yield r0, out

    def close(self) -> None:
        self._f.close()


# ---------------------------------------------------------------------------------------------- writing
_MATLAB_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,62}\Z")


def matlab_names(names: Sequence[str], reserved: Sequence[str] = ("t", _INFO_VAR)) -> list[str]:
    """A MATLAB variable name per channel: the name itself when it is a valid MATLAB identifier (and not
    reserved or taken), else ``ch<k>``."""
    taken = set(reserved)
    out: list[str] = []
    for k, name in enumerate(names):
        var = name if _MATLAB_NAME.match(name) and name not in taken else f"ch{k}"
        while var in taken:
            var = f"{var}_"
        taken.add(var)
        out.append(var)
    return out


def _hdf5_names(names: Sequence[str]) -> list[str]:
    taken = {"t"}
    out: list[str] = []
    for k, name in enumerate(names):
        ok = name and "/" not in name and "\x00" not in name and name not in (".", "..") and not name.startswith("#")
        var = name if ok and name not in taken else f"ch{k}"
        while var in taken:
            var = f"{var}_"
        taken.add(var)
        out.append(var)
    return out


def write_hdf5(
    columns: Mapping[str, np.ndarray],
    path: str | Path,
    *,
    native: NativeInfo | None = None,
    units: Mapping[str, str] | None = None,
    attrs: Mapping[str, str] | None = None,
    compression: bool = True,
) -> Path:
    """Write columns as datasets of an HDF5 file, atomically.

    Parameters
    ----------
    columns
        Dataset name -> 1-D numeric array (dtypes kept). Names must be valid dataset names.
    native
        For a recording: stored as the root attribute ``driveobs``.
    units
        Dataset -> unit (attribute ``unit``).
    attrs
        More root attributes.
    compression
        gzip (with the shuffle filter) in chunks of 64 k rows.
    """
    import h5py

    target = Path(path)
    with atomic_target(target) as tmp, h5py.File(str(tmp), "w") as f:
        if native is not None:
            f.attrs[_NATIVE_ATTR] = native_info_json(native)
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
        for name, values in columns.items():
            arr = np.asarray(values)
            opts: dict[str, Any] = {}
            if compression and arr.size > 0:
                opts = {"compression": "gzip", "compression_opts": 4, "shuffle": True,
                        "chunks": (min(arr.size, 1 << 16),)}  # fmt: skip
            ds = f.create_dataset(name, data=arr, **opts)
            if units and name in units and "\x00" not in units[name]:  # HDF5 strings end at NUL (the JSON has it)
                ds.attrs["unit"] = units[name]
    return target


def _mat73_header() -> bytes:
    text = (f"MATLAB 7.3 MAT-file, Platform: driveobs, Created on: {time.strftime('%a %b %d %H:%M:%S %Y')} "
            "HDF5 schema 1.00 .")  # fmt: skip
    head = text.encode("ascii")[:116].ljust(116, b" ")
    return head + b"\x00" * 8 + b"\x00\x02" + b"IM"


def write_mat73(
    columns: Mapping[str, np.ndarray], path: str | Path, *, info: str | None = None, compression: bool = True
) -> Path:
    """Write columns as MATLAB column vectors of a v7.3 MAT-file (HDF5), atomically.

    Parameters
    ----------
    columns
        Variable name (a MATLAB identifier) -> 1-D numeric array; ``N x 1`` in MATLAB.
    info
        Text stored in the char variable ``driveobs_info``.
    compression
        gzip in chunks of 64 k rows (MATLAB reads it).
    """
    import h5py

    target = Path(path)
    with atomic_target(target) as tmp:
        with h5py.File(str(tmp), "w", userblock_size=512) as f:
            for name, values in columns.items():
                if not _MATLAB_NAME.match(name):
                    raise RecordingFileError(f"{target}: {name!r} is not a MATLAB variable name")
                arr = np.asarray(values)
                cls = _MATLAB_CLASS.get(arr.dtype)
                if cls is None:
                    raise RecordingFileError(f"{target}: variable {name!r} has type {arr.dtype}, not a MATLAB class")
                data = arr.astype(np.uint8) if cls == "logical" else arr
                opts: dict[str, Any] = {}
                if compression and arr.size > 0:
                    opts = {"compression": "gzip", "compression_opts": 4, "shuffle": True,
                            "chunks": (1, min(arr.size, 1 << 16))}  # fmt: skip
                ds = f.create_dataset(name, data=data.reshape(1, -1), **opts)
                ds.attrs["MATLAB_class"] = np.bytes_(cls)
            if info is not None:
                codes = np.frombuffer(info.encode("ascii"), dtype=np.uint8).astype(np.uint16).reshape(-1, 1)
                ds = f.create_dataset(_INFO_VAR, data=codes)
                ds.attrs["MATLAB_class"] = np.bytes_("char")
                ds.attrs["MATLAB_int_decode"] = np.int32(2)
        with open(tmp, "r+b") as fh:
            fh.write(_mat73_header())
    return target
