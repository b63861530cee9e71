"""Parquet files: read batch by batch (``ParquetFile.iter_batches``), written by pyarrow.

Numeric and boolean columns are read as float64; text columns are parsed cell by cell (a cell that is not
a number is refused with its row); timestamp and duration columns become seconds from the first row.
Files written by driveobs carry the channel units and the metadata in the schema metadata (keys
``driveobs.units`` and ``driveobs.metadata``, as :meth:`driveobs.recording.Recording.save_parquet`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .base import (
    DEFAULT_LIMITS,
    SLACK_BYTES,
    NativeInfo,
    RecordingFileError,
    TableSource,
    atomic_target,
    strings_to_float,
)

if TYPE_CHECKING:
    from .base import Chunks, FloatArray, ReadLimits

__all__ = ["ParquetSource", "write_parquet"]

UNITS_KEY = b"driveobs.units"
METADATA_KEY = b"driveobs.metadata"
FORMAT_KEY = b"driveobs.format"


class ParquetSource(TableSource):
    """A Parquet file as a :class:`~driveobs.io.base.TableSource`.

    Before a column is read, its column chunks in the footer are checked: none may be stored in another file
    (``file_path``), the row groups must add up to the file's row count, and no column chunk may decompress to more than
    :attr:`~driveobs.io.base.ReadLimits.max_expansion` times its stored size (plus
    :data:`~driveobs.io.base.SLACK_BYTES`), so that a small file cannot make pyarrow allocate gigabytes.
    """

    def __init__(self, path: str | Path, *, limits: ReadLimits = DEFAULT_LIMITS) -> None:
        self.path = Path(path)
        self.format = "parquet"
        self.limits = limits
        if not self.path.is_file():
            raise RecordingFileError(f"{self.path}: no such file")
        try:
            self._pf = pq.ParquetFile(str(self.path), page_checksum_verification=True)  # where the writer gave them
            schema = self._pf.schema_arrow
        except (OSError, pa.ArrowException) as exc:
            raise RecordingFileError(
                f"{self.path}: not a readable Parquet file, truncated or corrupt ({exc})"
            ) from None
        self.columns = tuple(schema.names)
        self.n_rows = int(self._pf.metadata.num_rows)
        self._types = {f.name: f.type for f in schema}
        self._t_first: dict[str, int] = {}
        meta = schema.metadata or {}
        self.native = None
        if UNITS_KEY in meta or FORMAT_KEY in meta:
            try:
                units = json.loads(meta.get(UNITS_KEY, b"{}"))
                metadata = json.loads(meta.get(METADATA_KEY, b"{}"))
                if not (isinstance(units, dict) and isinstance(metadata, dict)):
                    raise ValueError("the units and the metadata must be JSON objects")
                units = {str(k): str(v) for k, v in units.items() if k != "t"}
            except ValueError as exc:  # json.JSONDecodeError and UnicodeDecodeError are ValueErrors
                raise RecordingFileError(f"{self.path}: corrupt driveobs metadata ({exc})") from None
            except RecursionError:
                raise RecordingFileError(f"{self.path}: corrupt driveobs metadata (nested too deeply)") from None
            channels = tuple(c for c in self.columns if c != "t")
            self.native = NativeInfo(channels, channels, units, metadata)

    def _convert(self, name: str, arr: pa.Array, row0: int) -> FloatArray:
        typ = arr.type
        if pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_boolean(typ):
            if pa.types.is_boolean(typ):
                arr = arr.cast(pa.int8())
            return np.ascontiguousarray(arr.to_numpy(zero_copy_only=False), dtype=np.float64)
        if pa.types.is_decimal(typ):
            return np.ascontiguousarray(arr.cast(pa.float64()).to_numpy(zero_copy_only=False), dtype=np.float64)
        if pa.types.is_string(typ) or pa.types.is_large_string(typ):
            return strings_to_float(arr.to_pylist(), str(self.path), name, row0)
        if pa.types.is_timestamp(typ) or pa.types.is_duration(typ):
            scale = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}[typ.unit]
            raw = arr.cast(pa.int64()).to_numpy(zero_copy_only=False)
            if pa.types.is_timestamp(typ):  # seconds from the first row, exact in int64 first
                first = self._t_first.setdefault(name, int(raw[0]) if len(raw) and np.isfinite(raw[0]) else 0)
                raw = raw - first
            return np.asarray(raw, dtype=np.float64) * scale
        raise RecordingFileError(f"{self.path}: column {name!r} has type {typ}, which is not numeric")

    def _check_footer(self, names: Sequence[str]) -> None:
        """Refuse the columns ``names`` if the footer's sizes do not add up or claim too much (no data read)."""
        md = self._pf.metadata
        index = {name: k for k, name in enumerate(self._pf.schema_arrow.names)}
        rows = 0
        for g in range(md.num_row_groups):
            group = md.row_group(g)
            rows += group.num_rows
            for name in names:
                k = index.get(name)
                if k is None or k >= group.num_columns:
                    continue
                col = group.column(k)
                if col.file_path:
                    raise RecordingFileError(
                        f"{self.path}: column {name!r}, row group {g + 1}: stored in another "
                        f"file ({col.file_path!r}): refused, driveobs reads only data stored "
                        "in the file itself"
                    )
                packed, unpacked = int(col.total_compressed_size), int(col.total_uncompressed_size)
                if unpacked > self.limits.max_expansion * (packed + SLACK_BYTES):
                    raise RecordingFileError(
                        f"{self.path}: column {name!r}, row group {g + 1}: {packed} bytes stored claim {unpacked} "
                        f"bytes decompressed, more than {self.limits.max_expansion:g} times (ReadLimits.max_expansion)"
                    )
        if rows != self.n_rows:
            raise RecordingFileError(
                f"{self.path}: corrupt Parquet footer: the row groups hold {rows} rows, the file says {self.n_rows}"
            )

    def chunks(self, names: Sequence[str], chunk_rows: int, skip_rows: int = 0) -> Chunks:
        row = 0
        self._check_footer(names)
        try:
            for batch in self._pf.iter_batches(batch_size=chunk_rows, columns=list(names), use_threads=True):
                n = batch.num_rows
                if row + n <= skip_rows:
                    row += n
                    continue
                start = max(skip_rows - row, 0)
                out = {}
                for k, name in enumerate(names):
                    col = batch.column(k)
                    if start:
                        col = col.slice(start)
                    out[name] = self._convert(name, col, row + start)
                yield row + start, out
                row += n
        except (OSError, pa.ArrowException) as exc:
            raise RecordingFileError(
                f"{self.path}: cannot read the rows after row {row} (truncated or corrupt file?): {exc}"
            ) from None

    def close(self) -> None:
        self._pf.close()


def write_parquet(
    columns: Mapping[str, np.ndarray],
    path: str | Path,
    *,
    schema_metadata: Mapping[bytes, bytes] | None = None,
    compression: str = "zstd",
    delta_integers: bool = True,
) -> Path:
    """Write columns as a Parquet file, atomically.

    Parameters
    ----------
    columns
        Name -> 1-D numeric array (dtypes kept).
    schema_metadata
        Key-value metadata of the schema.
    compression
        Parquet codec.
    delta_integers
        Encode integer columns with ``DELTA_BINARY_PACKED`` (small files for ADC counts and encoder
        positions, which change little from one sample to the next).
    """
    target = Path(path)
    arrays = {name: pa.array(np.asarray(v)) for name, v in columns.items()}
    table = pa.table(arrays)
    if schema_metadata:
        table = table.replace_schema_metadata(dict(schema_metadata))
    kwargs: dict[str, Any] = {"compression": compression}
    ints = [n for n, a in arrays.items() if pa.types.is_integer(a.type)]
    if delta_integers and ints:
        kwargs["use_dictionary"] = [n for n in arrays if n not in ints]
        kwargs["column_encoding"] = {n: "DELTA_BINARY_PACKED" for n in ints}
    with atomic_target(target) as tmp:
        pq.write_table(table, str(tmp), **kwargs)
    return target
