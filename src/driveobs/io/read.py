"""Reading a recorded file into a :class:`~driveobs.recording.Recording`, with or without a mapping file.

Without a mapping, a file written by driveobs (:func:`driveobs.io.write_recording`) is read back exactly:
the same channels in the same order, bit for bit, with their units and the metadata. Another file is read
only if it has a column ``t`` (time, s); its other columns become channels without units.

With a mapping (:mod:`driveobs.io.mapping`) the columns are converted as it says (units, scale, offset,
mechanical to electrical, Clarke), block by block into preallocated output arrays, and checked; every
refusal names the file, the column and the row:

- a mapped column is missing or appears twice in the file;
- a cell is not a number, or is infinite;
- a cell is missing (empty or NaN), unless ``interpolate_single_missing`` repairs an isolated one;
- the time is not strictly increasing, a step differs from the sample time by more than the tolerance,
  or samples are missing (a gap), unless the repair fills a single missing step.

The result has the time ``t`` (s), the mapped channels in SI units, and in its metadata the nominal sample
time ``Ts`` and the :class:`ReadReport` (format, rows, time source, largest step deviation, repairs done)
under ``"read"``. Memory: the output arrays, plus one block of raw columns (``chunk_rows`` rows), plus
a few temporary arrays of the length of the time vector for the checks.

Before the output arrays are allocated, the number of rows the file claims is checked against
:class:`~driveobs.io.base.ReadLimits` (at most 1e9 rows, and at most 1024 bytes of output arrays per
byte of file): a file that claims more than it can hold is refused, not answered with a ``MemoryError``.
Each format checks its own claims before reading data (HDF5: storage, chunks, external data; MAT v5:
the variables' tags; Parquet: the footer's sizes; CSV: blank lines and rows counted while streaming).
"""

from __future__ import annotations

import difflib
import hashlib
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypedDict, Unpack

import numpy as np

from ..errors import DriveObsError
from ..frames import wrap_angle
from ..names import MAX_NAME_LENGTH, check_text
from ..recording import Recording, RecordingError
from .base import DEFAULT_LIMITS, FloatArray, ReadLimits, RecordingFileError, TableSource, check_claim
from .mapping import FORMATS, FileOptions, RecordingMapping, SignalSpec
from .units import quantity_of

__all__ = [
    "ReadLimits",
    "ReadOptions",
    "ReadReport",
    "detect_format",
    "open_source",
    "read_recording",
    "read_recording_report",
]

#: default block size, rows
CHUNK_ROWS = 1 << 20

_EXTENSIONS = {
    ".csv": "csv",
    ".txt": "csv",
    ".tsv": "csv",
    ".gz": "csv",
    ".parquet": "parquet",
    ".pq": "parquet",
    ".mat": "mat",
    ".h5": "hdf5",
    ".hdf5": "hdf5",
    ".hdf": "hdf5",
}


def detect_format(path: Path) -> str:
    """The format of ``path`` from its extension, else from its first bytes.

    Raises
    ------
    RecordingFileError
        If it cannot be told.
    """
    suffix = path.suffix.lower()
    if suffix in _EXTENSIONS:
        return _EXTENSIONS[suffix]
    try:
        with open(path, "rb") as fh:
            head = fh.read(520)
    except OSError as exc:
        raise RecordingFileError(f"{path}: cannot read ({exc})") from None
    if head.startswith(b"PAR1"):
        return "parquet"
    if head.startswith(b"MATLAB"):
        return "mat"
    if head.startswith(b"\x89HDF") or head[512:516] == b"\x89HDF":
        return "hdf5"
    if head.startswith(b"\x1f\x8b"):
        return "csv"
    raise RecordingFileError(
        f"{path}: cannot tell the file format from the name; say it in the mapping "
        f"([file] format = one of {', '.join(FORMATS)})"
    )


def open_source(
    path: str | os.PathLike[str],
    *,
    format: str | None = None,
    options: FileOptions | None = None,
    limits: ReadLimits = DEFAULT_LIMITS,
) -> TableSource:
    """Open ``path`` as a table of columns (:class:`~driveobs.io.base.TableSource`), within ``limits``."""
    from .csvfile import CsvSource
    from .hdf5file import Hdf5Source, is_mat73
    from .matfile import MatSource
    from .parquetfile import ParquetSource

    p = Path(path)
    if not p.is_file():
        raise RecordingFileError(f"{p}: no such file")
    opts = options or FileOptions()
    fmt = format or opts.format or detect_format(p)
    if fmt == "csv":
        return CsvSource(p, delimiter=opts.delimiter, decimal=opts.decimal, comment=opts.comment, limits=limits)
    if fmt == "parquet":
        return ParquetSource(p, limits=limits)
    if fmt == "mat":
        if is_mat73(p):
            return Hdf5Source(p, group=opts.group, mat=True, limits=limits)
        return MatSource(p, group=opts.group, limits=limits)
    if fmt == "hdf5":
        return Hdf5Source(p, group=opts.group, limits=limits)
    raise RecordingFileError(f"{p}: unknown format {fmt!r} (one of {', '.join(FORMATS)})")


@dataclass(frozen=True)
class ReadReport:
    """What reading a file did (written into ``summary.json`` by ``driveobs estimate``).

    Attributes
    ----------
    path, format
        The file and its format.
    mapping
        The mapping file, or ``None``.
    rows_in_file
        Data rows of the file.
    samples
        Samples of the recording (after dropped rows and inserted ones).
    Ts
        Nominal sample time, s.
    time_source
        Where the time comes from.
    max_step_deviation
        Largest ``|t[k+1] - t[k] - Ts| / Ts`` over the recording (0 for a sample-time mapping).
    repairs
        One entry per repair done: ``{"repair", "column"/"channel", "rows", "count"}`` (rows 1-based,
        at most 20 listed).
    signals
        Channel -> how it was made (columns, unit, scale, conversions).
    sha256
        SHA-256 of the file read (the recording's checksum for the provenance).
    """

    path: str
    format: str
    mapping: str | None
    rows_in_file: int
    samples: int
    Ts: float
    time_source: str
    max_step_deviation: float
    repairs: tuple[dict[str, Any], ...] = ()
    signals: dict[str, Any] = field(default_factory=dict)
    sha256: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "sha256": self.sha256,
            "format": self.format,
            "mapping": self.mapping,
            "rows_in_file": self.rows_in_file,
            "samples": self.samples,
            "Ts": self.Ts,
            "time_source": self.time_source,
            "max_step_deviation": self.max_step_deviation,
            "repairs": [dict(r) for r in self.repairs],
            "signals": self.signals,
        }


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file, read in blocks of 1 MiB."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class ReadOptions(TypedDict, total=False):
    """The keyword options of :func:`read_recording` and :func:`read_recording_report` (defaults there)."""

    format: str | None
    chunk_rows: int
    limits: ReadLimits
    expected_units: Mapping[str, str] | None


def read_recording(
    path: str | os.PathLike[str],
    mapping: RecordingMapping | str | os.PathLike[str] | None = None,
    **options: Unpack[ReadOptions],
) -> Recording:
    """Read a recorded file (see the module docstring).

    Parameters
    ----------
    path
        CSV (plain or gzip), Parquet, MAT (v5 or v7.3) or HDF5 file.
    mapping
        A :class:`RecordingMapping` or the path of a mapping file; ``None`` for files written by driveobs
        (or with a ``t`` column).
    format
        Overrides the format told by the mapping or the file name (default: ``None``, told by them).
    chunk_rows
        Rows per block (default :data:`CHUNK_ROWS`).
    limits
        What the file may claim (rows, bytes per byte of file, blank lines, chunk size): a file beyond them
        is refused before any array of its size is allocated (default :data:`~driveobs.io.base.DEFAULT_LIMITS`).
    expected_units
        Channel -> the unit a model has for it: with a mapping, a signal whose unit is of another quantity
        is refused before the file is opened (:meth:`RecordingMapping.check_units`), and a channel whose
        unit matches is labelled with the model's spelling of it.

    Raises
    ------
    RecordingFileError, MappingError
        With the file, the column and the row.
    """
    return read_recording_report(path, mapping, **options)[0]


def read_recording_report(
    path: str | os.PathLike[str],
    mapping: RecordingMapping | str | os.PathLike[str] | None = None,
    *,
    format: str | None = None,
    chunk_rows: int = CHUNK_ROWS,
    limits: ReadLimits = DEFAULT_LIMITS,
    expected_units: Mapping[str, str] | None = None,
) -> tuple[Recording, ReadReport]:
    """As :func:`read_recording`, also returning the :class:`ReadReport`."""
    if not (isinstance(chunk_rows, int) and chunk_rows > 0):
        raise RecordingFileError(f"chunk_rows must be a positive integer, got {chunk_rows!r}")
    m = mapping if isinstance(mapping, RecordingMapping) or mapping is None else RecordingMapping.load(mapping)
    names: dict[str, str] = {}
    if m is not None and expected_units:
        m.check_units(expected_units)
        for target in m.targets:  # the model's spelling, where it names a quantity (not free text)
            want = expected_units.get(target, "")
            if want.strip() not in ("", "-", "1") and quantity_of(want) is not None:
                names[target] = want
    p = Path(path)
    with open_source(p, format=format, options=m.file if m else None, limits=limits) as src:
        if m is None:
            return _read_native(src, chunk_rows, limits)
        return _Assembler(src, m, chunk_rows, limits, names).run()


# ---------------------------------------------------------------------------------------------- no mapping
def _read_native(src: TableSource, chunk_rows: int, limits: ReadLimits) -> tuple[Recording, ReadReport]:
    if src.native is not None:
        info = src.native
        channels, columns, time_col = list(info.channels), list(info.columns), info.time_column
        units, metadata = dict(info.units), dict(info.metadata)
    else:
        if "t" not in src.columns:
            raise RecordingFileError(
                f"{src.path}: not written by driveobs and no column 't' (time, s): give a mapping file "
                f"(--mapping) that names the time and the signals; the file has: {_listing(src.columns)}"
            )
        time_col = "t"
        channels = [c for c in src.columns if c != "t"]
        columns = list(channels)
        units, metadata = {}, {}
    _check_printable(src.path, channels, units)
    wanted = [time_col, *columns]
    _check_columns(src, wanted, None)
    n = _rows(src, wanted)
    out = _allocate(src, n, wanted, "columns " + ", ".join(map(repr, wanted)), limits)
    total = 0
    for row0, chunk in src.chunks(wanted, chunk_rows):
        k = len(next(iter(chunk.values())))
        for c in wanted:
            values = chunk[c]
            if not np.isfinite(values).all():
                bad = int(np.flatnonzero(~np.isfinite(values))[0])
                what = "a missing value" if math.isnan(values[bad]) else "an infinite value"
                raise RecordingFileError(f"{src.path}: column {c!r}, {src.where(row0 + bad)}: {what}")
            out[c][row0 : row0 + k] = values
        total = row0 + k
    if total == 0:
        raise RecordingFileError(f"{src.path}: no data rows")
    t = out[time_col][:total]
    chans = {ch: out[col][:total] for ch, col in zip(channels, columns, strict=True)}
    try:
        rec = Recording.adopt(t, chans, {k: v for k, v in units.items() if k in chans}, metadata)
    except RecordingError as exc:
        raise RecordingFileError(f"{src.path}: {exc}") from None
    with np.errstate(all="ignore"):  # any increasing time vector is valid here, even one near overflow
        steps = np.diff(t)
        Ts = float(np.median(steps)) if steps.size else math.nan
        dev = float(np.max(np.abs(steps - Ts)) / Ts) if steps.size else 0.0
    report = ReadReport(
        str(src.path), src.format, None, n, total, Ts, f"column {time_col!r} (s)", dev, sha256=file_sha256(src.path)
    )
    return rec, report


# ---------------------------------------------------------------------------------------------- helpers
def _listing(names: Sequence[str], limit: int = 40) -> str:
    shown = ", ".join(repr(n) for n in names[:limit])
    return shown + (f", ... ({len(names)} columns)" if len(names) > limit else "") if names else "no columns"


def _check_printable(path: Path, channels: Sequence[str], units: Mapping[str, str]) -> None:
    """Refuse channel names and units with control characters (they are printed: an ANSI escape in a name
    could forge a line of the report)."""
    try:
        for name in channels:
            check_text(name, f"{path}: channel name", max_length=MAX_NAME_LENGTH * 4)
        for name, unit in units.items():
            check_text(unit, f"{path}: unit of channel {name!r}", max_length=MAX_NAME_LENGTH)
    except DriveObsError as exc:
        raise RecordingFileError(str(exc)) from None


def _allocate(src: TableSource, n: int, names: Sequence[str], what: str, limits: ReadLimits) -> dict[str, FloatArray]:
    """``n``-long float64 arrays, one per name, once the claim of ``n`` rows has passed the limits."""
    check_claim(src.path, n, len(names), limits, what)
    try:
        return {name: np.empty(n, dtype=np.float64) for name in names}
    except MemoryError:
        raise RecordingFileError(
            f"{src.path}: {n} rows of {len(names)} arrays ({8 * n * len(names) / 2**30:.1f} "
            "GiB) do not fit in this machine's memory"
        ) from None


def _rows(src: TableSource, names: Sequence[str]) -> int:
    counter = getattr(src, "count_rows", None)
    return int(counter(names)) if counter is not None else int(src.n_rows)


def _check_columns(src: TableSource, names: Sequence[str], m: RecordingMapping | None) -> None:
    for name in dict.fromkeys(names):
        where = ""
        if m is not None:
            keys = [f"[signals.{s.key}]" for s in m.signals if name in s.columns]
            if name == m.time.column:
                keys.insert(0, "[time]")
            where = f" (mapping {m.source}, {', '.join(keys)})"
        count = src.columns.count(name)
        if count == 0:
            lower = {c.lower(): c for c in src.columns}
            close = [lower[c] for c in difflib.get_close_matches(name.lower(), list(lower), n=3)]
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise RecordingFileError(
                f"{src.path}: no column {name!r}{where}{hint}; the file has: {_listing(src.columns)}"
            )
        if count > 1:
            pos = [str(k + 1) for k, c in enumerate(src.columns) if c == name]
            raise RecordingFileError(
                f"{src.path}: column {name!r}{where} appears {count} times (columns {', '.join(pos)}): it is ambiguous"
            )


def _midpoints(values: FloatArray, left: np.ndarray, right: np.ndarray, angle: bool) -> FloatArray:
    a, b = values[left], values[right]
    if angle:
        return np.asarray(a + 0.5 * wrap_angle(b - a), dtype=np.float64)
    return np.asarray(0.5 * (a + b), dtype=np.float64)


def _convert(spec: SignalSpec, chunk: dict[str, FloatArray]) -> list[FloatArray]:
    """The channel values of ``spec`` from a block of raw columns, in SI units."""
    gain = spec.scale * spec.factor
    shift = spec.offset * spec.factor
    cols = [chunk[c] * gain + shift if (gain != 1.0 or shift != 0.0) else chunk[c] for c in spec.columns]
    if not spec.three_phase:
        return [cols[0]]
    if spec.balanced:
        a, b = cols
        return [a, (a + 2.0 * b) * (1.0 / math.sqrt(3.0))]
    a, b, c = cols
    return [(2.0 / 3.0) * (a - 0.5 * (b + c)), (b - c) * (1.0 / math.sqrt(3.0))]


class _Assembler:
    """Reads a source through a mapping into preallocated arrays (see the module docstring)."""

    def __init__(
        self, src: TableSource, m: RecordingMapping, chunk_rows: int, limits: ReadLimits, unit_names: Mapping[str, str]
    ) -> None:
        self.src, self.m, self.chunk_rows, self.limits = src, m, chunk_rows, limits
        self.unit_names = dict(unit_names)
        self.repairs: list[dict[str, Any]] = []

    def err(self, column: str, row: int, text: str) -> RecordingFileError:
        return RecordingFileError(f"{self.src.path}: column {column!r}, {self.src.where(row)}: {text}")

    def run(self) -> tuple[Recording, ReadReport]:
        src, m = self.src, self.m
        columns = list(m.columns)
        _check_columns(src, columns, m)
        n_file = _rows(src, columns)
        drop = m.repairs.drop_leading_rows
        if drop >= n_file:
            raise RecordingFileError(
                f"{src.path}: drop_leading_rows = {drop} (mapping {m.source}) leaves no data: "
                f"the file has {n_file} rows"
            )
        n = n_file - drop
        tc = m.time.column
        arrays = [*m.targets, *(["t"] if tc else [])]
        what = "the mapped columns " + ", ".join(map(repr, columns))
        out = _allocate(src, n, arrays, what, self.limits)
        t_out = out.pop("t") if tc else None
        missing: dict[str, list[np.ndarray]] = {}
        total = 0
        t_gain = m.time.scale * m.time.unit.factor
        t_shift = m.time.offset * m.time.unit.factor
        for row0, chunk in src.chunks(columns, self.chunk_rows, skip_rows=drop):
            k0 = row0 - drop
            size = len(next(iter(chunk.values())))
            for c in columns:
                values = chunk[c]
                if np.isfinite(values).all():
                    continue
                inf = np.flatnonzero(np.isinf(values))
                if inf.size:
                    raise self.err(c, row0 + int(inf[0]), f"infinite value {float(values[inf[0]])!r}")
                missing.setdefault(c, []).append(np.flatnonzero(np.isnan(values)) + k0)
            if t_out is not None and tc is not None:
                t_out[k0 : k0 + size] = chunk[tc] * t_gain + t_shift
            for spec in m.signals:
                for target, values in zip(spec.targets, _convert(spec, chunk), strict=True):
                    out[target][k0 : k0 + size] = values
            total = k0 + size
        if total == 0:
            raise RecordingFileError(f"{src.path}: no data rows" + (f" after the {drop} dropped" if drop else ""))
        if total < n:  # CSV: blank lines were counted as rows
            out = {k: v[:total] for k, v in out.items()}
            t_out = t_out[:total] if t_out is not None else None
        n = total
        if drop:
            self.repairs.append({"repair": "dropped leading rows", "rows": [1, drop], "count": drop})
        self._missing(missing, out, t_out, n)
        if t_out is None:
            assert m.time.sample_time is not None
            Ts = m.time.sample_time
            t = m.time.start + np.arange(n, dtype=np.float64) * Ts
            dev = 0.0
            source_text = f"sample time {Ts!r} s from the mapping, first sample at {m.time.start!r} s"
        else:
            assert tc is not None
            t, out, Ts, dev = self._time(t_out, out)
            source_text = f"column {tc!r} ({m.time.unit.name})"
        units = {s_t: self.unit_names.get(s_t, spec.unit.si) for spec in m.signals for s_t in spec.targets}
        report = ReadReport(
            path=str(src.path),
            format=src.format,
            mapping=m.source,
            rows_in_file=n_file,
            samples=int(t.size),
            Ts=float(Ts),
            time_source=source_text,
            max_step_deviation=float(dev),
            repairs=tuple(self.repairs),
            signals={target: spec.describe() for spec in m.signals for target in spec.targets},
            sha256=file_sha256(src.path),
        )
        metadata = {**m.metadata, "Ts": float(Ts), "read": report.to_json()}
        try:
            rec = Recording.adopt(t, out, units, metadata)
        except RecordingError as exc:
            raise RecordingFileError(f"{src.path}: {exc}") from None
        return rec, report

    # ------------------------------------------------------------------ missing cells
    def _missing(
        self, missing: dict[str, list[np.ndarray]], out: dict[str, FloatArray], t_out: FloatArray | None, n: int
    ) -> None:
        if not missing:
            return
        m, drop = self.m, self.m.repairs.drop_leading_rows
        rows = {c: np.concatenate(parts) for c, parts in missing.items()}
        if not m.repairs.interpolate_single_missing:
            c, k = min(((c, int(r[0])) for c, r in rows.items()), key=lambda ck: ck[1])
            raise self.err(
                c,
                k + drop,
                "missing value (empty cell or NaN); a mapping may opt into "
                "[repairs] interpolate_single_missing = true for isolated ones",
            )
        for c, r in rows.items():
            if r[0] == 0 or r[-1] == n - 1:
                k = int(r[0]) if r[0] == 0 else int(r[-1])
                raise self.err(
                    c,
                    k + drop,
                    "missing value at the edge of the data: it has only one neighbour "
                    "(drop_leading_rows can remove leading ones)",
                )
            runs = np.flatnonzero(np.diff(r) == 1)
            if runs.size:
                k = int(r[runs[0]])
                raise self.err(
                    c,
                    k + drop,
                    f"missing values in consecutive rows {k + drop + 1} and {k + drop + 2}: "
                    "only single missing samples are interpolated",
                )
        # repair the channels (a phase column's gap shows in both alpha and beta)
        targets_of: dict[str, list[tuple[str, bool]]] = {}
        for spec in m.signals:
            for c in spec.columns:
                targets_of.setdefault(c, []).extend((t, spec.is_angle) for t in spec.targets)
        for c, r in rows.items():
            entry = {
                "repair": "interpolated a missing sample",
                "column": c,
                "rows": [int(k) + drop + 1 for k in r[:20]],
                "count": int(r.size),
            }
            if c == m.time.column and t_out is not None:
                t_out[r] = _midpoints(t_out, r - 1, r + 1, False)
            for target, angle in targets_of.get(c, []):
                arr = out[target]
                if np.isnan(arr[r - 1]).any() or np.isnan(arr[r + 1]).any():
                    k = int(r[np.flatnonzero(np.isnan(arr[r - 1]) | np.isnan(arr[r + 1]))[0]])
                    raise self.err(
                        c,
                        k + drop,
                        f"missing value next to another missing one of channel {target!r} "
                        "(in another phase column): only single missing samples are "
                        "interpolated",
                    )
                arr[r] = _midpoints(arr, r - 1, r + 1, angle)
            self.repairs.append(entry)

    # ------------------------------------------------------------------ time
    def _time(
        self, t: FloatArray, out: dict[str, FloatArray]
    ) -> tuple[FloatArray, dict[str, FloatArray], float, float]:
        m, drop = self.m, self.m.repairs.drop_leading_rows
        tc = m.time.column
        assert tc is not None
        if t.size < 2:
            Ts = m.time.sample_time or math.nan
            if not math.isfinite(Ts):
                raise RecordingFileError(f"{self.src.path}: one sample only; give [time] sample_time")
            return t, out, Ts, 0.0
        dt = np.diff(t)
        bad = dt <= 0
        if bad.any():
            k = int(np.argmax(bad))
            raise self.err(
                tc,
                k + 1 + drop,
                f"time {float(t[k + 1])!r} s does not come after {float(t[k])!r} s (row "
                f"{k + drop + 1}): the time must be strictly increasing",
            )
        Ts = m.time.sample_time if m.time.sample_time is not None else float(np.median(dt))
        tol = max(m.time.tolerance, 1e-9)
        off = np.abs(dt - Ts) > tol * Ts
        gaps = np.empty(0, dtype=np.int64)
        if off.any():
            idx = np.flatnonzero(off)
            ratio = dt[idx] / Ts
            whole = np.rint(ratio)
            is_gap = (whole >= 2) & (np.abs(dt[idx] - whole * Ts) <= tol * Ts)
            first = int(idx[0])
            if not is_gap[0]:
                raise self.err(
                    tc,
                    first + 1 + drop,
                    f"time step t[{first + 1}] - t[{first}] = {float(dt[first])!r} s differs from the "
                    f"sample time Ts = {Ts!r} s by more than the tolerance {m.time.tolerance!r} (relative; "
                    "[time] tolerance in the mapping)",
                )
            if not is_gap.all():
                k = int(idx[np.flatnonzero(~is_gap)[0]])
                raise self.err(
                    tc,
                    k + 1 + drop,
                    f"time step t[{k + 1}] - t[{k}] = {float(dt[k])!r} s differs from the sample time "
                    f"Ts = {Ts!r} s by more than the tolerance {m.time.tolerance!r}",
                )
            single = whole == 2
            if not (m.repairs.interpolate_single_missing and single.all()):
                j = 0 if not m.repairs.interpolate_single_missing else int(np.flatnonzero(~single)[0])
                k = int(idx[j])
                lost = int(whole[j]) - 1
                raise self.err(
                    tc,
                    k + 1 + drop,
                    f"gap: {lost} sample(s) missing between rows {k + drop + 1} and {k + drop + 2} "
                    f"(t = {float(t[k])!r} .. {float(t[k + 1])!r} s, Ts = {Ts!r} s)"
                    + (
                        "; [repairs] interpolate_single_missing fills single missing samples only"
                        if lost == 1 or m.repairs.interpolate_single_missing
                        else ""
                    ),
                )
            gaps = idx
        if gaps.size:
            angles = {t_: spec.is_angle for spec in m.signals for t_ in spec.targets}
            at = gaps + 1
            t = np.insert(t, at, _midpoints(t, gaps, gaps + 1, False))
            out = {k: np.insert(v, at, _midpoints(v, gaps, gaps + 1, angles[k])) for k, v in out.items()}
            self.repairs.append(
                {
                    "repair": "inserted a missing sample (one missing time step)",
                    "column": tc,
                    "rows": [int(g) + drop + 1 for g in gaps[:20]],
                    "count": int(gaps.size),
                    "note": "between each listed row and the next: the mean of the two",
                }
            )
            dt = np.diff(t)
        dev = float(np.max(np.abs(dt - Ts)) / Ts)
        return t, out, float(Ts), dev
