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
from typing import TYPE_CHECKING, Any

import numpy as np

from .base import (
    DEFAULT_LIMITS,
    RecordingFileError,
    TableSource,
    atomic_target,
    native_info_json,
    parse_native_info,
    strings_to_float,
)

if TYPE_CHECKING:
    from .base import Chunks, FloatArray, NativeInfo, ReadLimits

__all__ = ["Hdf5Source", "is_mat73", "matlab_names", "write_hdf5", "write_mat73"]

_MAT73_TAG = b"MATLAB 7.3 MAT-file"
_NATIVE_ATTR = "driveobs"
_INFO_VAR = "driveobs_info"
#: longest driveobs header accepted in a MAT-file's ``driveobs_info``
_MAX_INFO_CHARS = 1 << 20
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

    Only data stored in the file itself are read. Before any value of a dataset is read it is checked
    (:meth:`_check_dataset`) and refused, naming the file and the dataset, if it is stored in another file
    (external storage, a virtual dataset, an external link, a soft link that leads out of the file), or if
    it claims more than the file holds: a contiguous dataset with fewer bytes stored than its shape says,
    a chunked one with chunks missing (they would read as the fill value), or chunks larger than
    :attr:`ReadLimits.max_chunk_bytes`.

    Parameters
    ----------
    path
        The file.
    group
        Group (or compound dataset) holding the columns; ``""`` for the root.
    mat
        Read as a MAT-file (reported format ``"mat"``; MATLAB's own groups are skipped).
    limits
        What the file may claim.
    """

    def __init__(
        self, path: str | Path, *, group: str = "", mat: bool = False, limits: ReadLimits = DEFAULT_LIMITS
    ) -> None:
        import h5py

        self.path = Path(path)
        self.format = "mat" if mat else "hdf5"
        self.limits = limits
        self._kind = "MAT v7.3" if mat else "HDF5"
        if not self.path.is_file():
            raise RecordingFileError(f"{self.path}: no such file")
        try:
            self._f = h5py.File(str(self.path), "r")
        except (OSError, ValueError) as exc:
            raise RecordingFileError(
                f"{self.path}: not a readable {self._kind} file, truncated or corrupt ({exc})"
            ) from None
        self._checked: set[str] = set()
        self._refused: dict[str, str] = {}
        try:
            self._open_group(group, mat)
        except (OSError, KeyError, RuntimeError, ValueError, TypeError) as exc:
            self._f.close()
            raise RecordingFileError(f"{self.path}: corrupt {self._kind} file ({exc})") from None
        except BaseException:
            self._f.close()
            raise

    # ------------------------------------------------------------------ what is in the file
    def _resolve(self, path: str, depth: int = 0) -> Any:
        """The object at ``path`` (absolute), following hard and soft links inside the file only.

        Raises
        ------
        RecordingFileError
            If a link on the way leads to another file, or the path does not exist (``KeyError``).
        """
        import h5py

        if depth > 16:
            raise RecordingFileError(f"{self.path}: {path!r}: more than 16 soft links in a row (a loop?)")
        node: Any = self._f
        done = ""
        for part in [p for p in path.split("/") if p]:
            if not isinstance(node, h5py.Group):
                raise KeyError(path)
            link = node.get(part, getlink=True)
            if link is None:
                raise KeyError(path)
            here = f"{done}/{part}"
            if isinstance(link, h5py.ExternalLink):
                raise RecordingFileError(
                    f"{self.path}: {here!r} is an external link to {link.filename!r}:{link.path!r}: refused, "
                    "driveobs reads only data stored in the file itself"
                )
            if isinstance(link, h5py.SoftLink):
                target = link.path if link.path.startswith("/") else f"{done}/{link.path}"
                node = self._resolve(target, depth + 1)
            elif isinstance(link, h5py.HardLink):
                node = node[part]
            else:
                raise RecordingFileError(f"{self.path}: {here!r} is a user-defined link: refused")
            done = here
        return node

    def _open_group(self, group: str, mat: bool) -> None:
        import h5py

        f = self._f
        self.native = None
        if _NATIVE_ATTR in f.attrs:
            self.native = parse_native_info(str(f.attrs[_NATIVE_ATTR]), str(self.path))
        elif mat and f.get(_INFO_VAR, getlink=True) is not None:  # `in` would follow an external link
            info = self._resolve(_INFO_VAR)
            if not isinstance(info, h5py.Dataset):
                raise RecordingFileError(f"{self.path}: {_INFO_VAR!r} is not a dataset")
            self._check_dataset(info, _INFO_VAR)
            if info.size > _MAX_INFO_CHARS:
                raise RecordingFileError(
                    f"{self.path}: {_INFO_VAR!r} holds {info.size} characters, more than "
                    f"{_MAX_INFO_CHARS}: not a driveobs header"
                )
            self.native = parse_native_info(_matlab_char(info), str(self.path))
        where = group.strip("/")
        node: Any = f
        if where:
            try:
                node = self._resolve(where)
            except KeyError:
                raise RecordingFileError(
                    f"{self.path}: no group {group!r} (the root holds: {', '.join(f.keys())})"
                ) from None
        self._compound: Any = None
        self._datasets: dict[str, Any] = {}
        if isinstance(node, h5py.Dataset):
            if node.dtype.names is None:
                raise RecordingFileError(f"{self.path}: {group!r} is a dataset, not a group or a table")
            self._check_dataset(node, where)
            self._compound = node
            self.columns = tuple(node.dtype.names)
            self.n_rows = int(node.shape[0]) if node.ndim else 1
            return
        names: list[str] = []
        prefix = f"/{where}" if where else ""
        for key in node:
            if key.startswith("#") or (mat and key == _INFO_VAR):
                continue
            try:
                item = self._resolve(f"{prefix}/{key}")
            except RecordingFileError as exc:  # listed, refused when used
                names.append(key)
                self._refused[key] = str(exc)
                continue
            except KeyError:  # a soft link to nothing
                names.append(key)
                self._refused[key] = f"{self.path}: {prefix}/{key!s} is a soft link to an object that does not exist"
                continue
            if isinstance(item, h5py.Dataset) and item.ndim in (1, 2) and (item.ndim == 1 or 1 in item.shape):
                names.append(key)
                self._datasets[key] = item
        self.columns = tuple(names)
        self._node = node
        self.n_rows = max((self._length(d) for d in self._datasets.values()), default=0)

    def _check_dataset(self, ds: Any, name: str) -> None:
        """Refuse ``ds`` before any of its values is read if it is not wholly stored in this file."""
        try:
            self._check_storage(ds, name)
        except (OSError, RuntimeError, ValueError, KeyError, TypeError) as exc:
            raise RecordingFileError(f"{self.path}: dataset {name!r}: corrupt {self._kind} file ({exc})") from None

    def _check_storage(self, ds: Any, name: str) -> None:
        import h5py

        where = f"{self.path}: dataset {name!r}"
        plist = ds.id.get_create_plist()
        layout = plist.get_layout()
        if layout == h5py.h5d.VIRTUAL:
            raise RecordingFileError(
                f"{where} is a virtual dataset (its values are read from other files): refused, "
                "driveobs reads only data stored in the file itself"
            )
        if plist.get_external_count() > 0:
            target = plist.get_external(0)[0]
            shown = target.decode("utf-8", "replace") if isinstance(target, bytes) else str(target)
            raise RecordingFileError(
                f"{where} is stored externally (in {shown!r}): refused, driveobs reads only "
                "data stored in the file itself"
            )
        item = int(ds.dtype.itemsize)
        claimed = int(ds.size) * item
        stored = int(ds.id.get_storage_size())
        rows = self._length(ds) if ds.ndim in (1, 2) else int(ds.size)
        if layout == h5py.h5d.CONTIGUOUS and stored < claimed:
            raise RecordingFileError(
                f"{where} claims {rows} rows ({claimed} bytes) but {stored} bytes are stored: "
                "the file is truncated or the data were never written"
            )
        if layout == h5py.h5d.CHUNKED and ds.size:
            chunks = tuple(int(c) for c in ds.chunks)
            chunk_bytes = int(np.prod(chunks)) * item
            if chunk_bytes > self.limits.max_chunk_bytes:
                raise RecordingFileError(
                    f"{where} has chunks of {chunk_bytes} bytes, more than the limit of "
                    f"{self.limits.max_chunk_bytes} (ReadLimits.max_chunk_bytes)"
                )
            needed = 1
            for size, c in zip(ds.shape, chunks, strict=True):
                needed *= -(-int(size) // c)
            have = int(ds.id.get_num_chunks())
            if have < needed:
                raise RecordingFileError(
                    f"{where} claims {rows} rows in {needed} chunks but only {have} are stored "
                    "(the others would read as the fill value): the file is truncated or the "
                    "data were never written"
                )
            if plist.get_nfilters() == 0 and stored < claimed:
                raise RecordingFileError(
                    f"{where} claims {rows} rows ({claimed} bytes) but {stored} bytes are stored: the file is truncated"
                )

    @staticmethod
    def _length(ds: Any) -> int:
        return int(ds.shape[0]) if ds.ndim == 1 else int(max(ds.shape))

    def _dataset(self, name: str) -> Any:
        if name in self._refused:
            raise RecordingFileError(self._refused[name])
        item = self._datasets.get(name)
        if item is None:
            raise RecordingFileError(f"{self.path}: no dataset {name!r}")
        if name not in self._checked:
            self._check_dataset(item, name)
            self._checked.add(name)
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
            except (OSError, ValueError, KeyError, RuntimeError, TypeError) as exc:
                raise RecordingFileError(
                    f"{self.path}: cannot read rows {r0 + 1}-{r1} of {', '.join(map(repr, names))} (truncated or "
                    f"corrupt file?): {exc}"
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


def _gzip_options(size: int, compression: bool, *, matlab: bool) -> dict[str, Any]:
    """h5py dataset options: gzip level 4 with shuffle in chunks of 64 k rows (``1 x n`` for MATLAB's row layout),
    or none for an empty column or ``compression=False``."""
    if not (compression and size > 0):
        return {}
    rows = min(size, 1 << 16)
    return {"compression": "gzip", "compression_opts": 4, "shuffle": True, "chunks": (1, rows) if matlab else (rows,)}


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
            ds = f.create_dataset(name, data=arr, **_gzip_options(arr.size, compression, matlab=False))
            if units and name in units and "\x00" not in units[name]:  # HDF5 strings end at NUL (the JSON has it)
                ds.attrs["unit"] = units[name]
    return target


def _mat73_header() -> bytes:
    text = (
        f"MATLAB 7.3 MAT-file, Platform: driveobs, Created on: {time.strftime('%a %b %d %H:%M:%S %Y')} "
        "HDF5 schema 1.00 ."
    )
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
                ds = f.create_dataset(
                    name, data=data.reshape(1, -1), **_gzip_options(arr.size, compression, matlab=True)
                )
                ds.attrs["MATLAB_class"] = np.bytes_(cls)
            if info is not None:
                codes = np.frombuffer(info.encode("ascii"), dtype=np.uint8).astype(np.uint16).reshape(-1, 1)
                ds = f.create_dataset(_INFO_VAR, data=codes)
                ds.attrs["MATLAB_class"] = np.bytes_("char")
                ds.attrs["MATLAB_int_decode"] = np.int32(2)
        with open(tmp, "r+b") as fh:
            fh.write(_mat73_header())
    return target
