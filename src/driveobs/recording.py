"""Recordings: sampled signals on a common time base, with units and metadata.

A :class:`Recording` holds a strictly increasing time vector ``t`` (s) and named float64 channels of the same
length, each with an SI unit, plus JSON-serialisable metadata. It is what the simulation produces and what
the estimators and monitors consume, whether the data are simulated or measured.

It converts to and from a :class:`pandas.DataFrame` (column ``t`` first, then the channels in order) and is
stored as Parquet, with the units and the metadata as JSON in the Parquet schema metadata (keys
``driveobs.units`` and ``driveobs.metadata``). Saving is atomic: the file is written under a temporary name
in the target folder and moved into place, so a reader never sees a half-written file.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from .errors import MissingChannelError, RecordingError

__all__ = ["MissingChannelError", "Recording", "RecordingError", "span_slice", "stack", "write_parquet"]

_UNITS_KEY = b"driveobs.units"
_METADATA_KEY = b"driveobs.metadata"
_FORMAT_KEY = b"driveobs.format"
_FORMAT = "driveobs.recording/1"


def _float_vector(name: str, value: ArrayLike, copy: bool = True) -> NDArray[np.float64]:
    try:
        if copy:
            arr = np.array(value, dtype=np.float64, copy=True)
        else:
            arr = np.asarray(value)
            if not (isinstance(value, np.ndarray) and arr.dtype == np.float64):
                raise RecordingError(f"channel {name!r}: Recording.adopt needs float64 numpy arrays, got {arr.dtype}")
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"channel {name!r}: values must be numbers ({exc})") from None
    if arr.ndim != 1:
        raise RecordingError(f"channel {name!r}: expected a 1-D array, got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        k = int(np.argmax(bad))
        raise RecordingError(f"channel {name!r}: non-finite value {float(arr[k])!r} at sample {k}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Recording:
    """Sampled signals on a common time base.

    Attributes
    ----------
    t
        Sample times, s, shape ``(N,)``, strictly increasing, finite.
    channels
        Channel name -> values, each shape ``(N,)``, float64, finite. Order is kept.
    units
        Channel name -> SI unit (``""`` when dimensionless or unknown). Every channel has an entry; ``t`` is
        always in ``s``.
    metadata
        Free-form, JSON-serialisable description (model name, sample time, seed, scenario, ...).

    Notes
    -----
    The arrays are copied on construction and made read-only, so a recording cannot be changed in place;
    derive new ones with :meth:`select`, :meth:`window` or :meth:`with_channels`.
    """

    t: NDArray[np.float64]
    channels: dict[str, NDArray[np.float64]]
    units: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._validate(copy=True)

    @classmethod
    def adopt(
        cls,
        t: NDArray[np.float64],
        channels: Mapping[str, NDArray[np.float64]],
        units: Mapping[str, str] | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> Recording:
        """A recording that takes ownership of float64 arrays instead of copying them.

        The checks are those of the constructor; the arrays are made read-only in place, so the caller must
        not keep writing to them. Meant for recordings of tens of millions of samples read from files
        (:mod:`driveobs.io`), where a copy of every channel would double the memory.

        Raises
        ------
        RecordingError
            As the constructor; also when an array is not a float64 numpy array.
        """
        obj = object.__new__(cls)
        object.__setattr__(obj, "t", t)
        object.__setattr__(obj, "channels", dict(channels))
        object.__setattr__(obj, "units", dict(units or {}))
        object.__setattr__(obj, "metadata", dict(metadata or {}))
        obj._validate(copy=False)
        return obj

    def _validate(self, copy: bool) -> None:
        t = _float_vector("t", self.t, copy)
        if t.size == 0:
            raise RecordingError("channel 't': a recording needs at least one sample")
        if t.size > 1:
            steps = np.diff(t)
            if not (steps > 0).all():
                k = int(np.argmax(steps <= 0))
                raise RecordingError(
                    f"channel 't': time must be strictly increasing, but t[{k + 1}] = {float(t[k + 1])!r} "
                    f"follows t[{k}] = {float(t[k])!r}"
                )
        if not isinstance(self.channels, Mapping):
            raise RecordingError(f"channels: expected a mapping of name -> array, got {type(self.channels).__name__}")
        channels: dict[str, NDArray[np.float64]] = {}
        for name, values in self.channels.items():
            if not isinstance(name, str) or not name:
                raise RecordingError(f"channel name {name!r}: must be a non-empty string")
            if name == "t":
                raise RecordingError("channel 't': the name 't' is reserved for the time vector")
            arr = _float_vector(name, values, copy)
            if arr.shape != t.shape:
                raise RecordingError(f"channel {name!r}: {arr.size} samples, but t has {t.size}")
            channels[name] = arr
        if not isinstance(self.units, Mapping):
            raise RecordingError(f"units: expected a mapping of channel -> unit, got {type(self.units).__name__}")
        units: dict[str, str] = {}
        for name, unit in self.units.items():
            if name != "t" and name not in channels:
                raise RecordingError(f"units: unit given for {name!r}, which is not a channel")
            if not isinstance(unit, str):
                raise RecordingError(f"units: unit of {name!r} must be a string, got {unit!r}")
        if self.units.get("t", "s") != "s":
            raise RecordingError(f"units: 't' is in seconds, got {self.units['t']!r}")
        for name in channels:
            units[name] = self.units.get(name, "")
        if not isinstance(self.metadata, Mapping):
            raise RecordingError(f"metadata: expected a mapping, got {type(self.metadata).__name__}")
        metadata = dict(self.metadata)
        for key, value in metadata.items():
            if not isinstance(key, str):
                raise RecordingError(f"metadata: key {key!r} must be a string")
            try:
                json.dumps(value, allow_nan=False)
            except (TypeError, ValueError) as exc:
                raise RecordingError(f"metadata {key!r}: value is not JSON-serialisable ({exc})") from None
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "units", units)
        object.__setattr__(self, "metadata", metadata)

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return int(self.t.size)

    def __contains__(self, name: object) -> bool:
        return name in self.channels

    @property
    def names(self) -> tuple[str, ...]:
        """Channel names in order."""
        return tuple(self.channels)

    def channel(self, name: str) -> NDArray[np.float64]:
        """The values of channel ``name`` (read-only).

        Raises
        ------
        MissingChannelError
            If there is no such channel; the message names it and lists the channels there are.
        """
        if name == "t":
            return self.t
        try:
            return self.channels[name]
        except KeyError:
            raise MissingChannelError(
                f"no channel {name!r} in the recording; it has: {', '.join(self.channels) or '(none)'}"
            ) from None

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        return self.channel(name)

    def unit(self, name: str) -> str:
        """The unit of channel ``name`` (``"s"`` for ``t``)."""
        if name == "t":
            return "s"
        self.channel(name)
        return self.units[name]

    def select(self, names: Iterable[str]) -> Recording:
        """A recording with only the named channels, in the given order (``t`` is always kept)."""
        chosen = [n for n in names if n != "t"]
        dup = {n for n in chosen if chosen.count(n) > 1}
        if dup:
            raise RecordingError(f"select: channel {sorted(dup)[0]!r} named twice")
        return Recording(
            self.t,
            {n: self.channel(n) for n in chosen},
            {n: self.units[n] for n in chosen},
            self.metadata,
        )

    def window(self, t0: float, t1: float) -> Recording:
        """The samples with ``t0 <= t <= t1``.

        The bounds are inclusive up to a round-off tolerance of ``1e-12 max(1, |t0|, |t1|)`` s, so that
        ``window(1.0, 1.5)`` on the grid ``k Ts`` keeps the samples at 1.0 and 1.5 s.

        Raises
        ------
        RecordingError
            If ``t0 > t1`` or no sample falls in the window.
        """
        if not (math.isfinite(t0) and math.isfinite(t1)):
            raise RecordingError(f"window: bounds must be finite, got t0={t0!r}, t1={t1!r}")
        if t0 > t1:
            raise RecordingError(f"window: t0 = {t0!r} s is after t1 = {t1!r} s")
        tol = 1e-12 * max(1.0, abs(t0), abs(t1))
        mask = (self.t >= t0 - tol) & (self.t <= t1 + tol)
        if not mask.any():
            raise RecordingError(
                f"window: no sample in [{t0!r}, {t1!r}] s; the recording spans "
                f"[{float(self.t[0])!r}, {float(self.t[-1])!r}] s"
            )
        return Recording(self.t[mask], {n: v[mask] for n, v in self.channels.items()}, self.units, self.metadata)

    def with_channels(self, channels: Mapping[str, ArrayLike], units: Mapping[str, str] | None = None) -> Recording:
        """A recording with channels added (or replaced, keeping their position)."""
        merged: dict[str, Any] = dict(self.channels)
        merged.update(channels)
        new_units = dict(self.units)
        new_units.update(units or {})
        return Recording(self.t, merged, {n: new_units.get(n, "") for n in merged}, self.metadata)

    def with_metadata(self, **metadata: Any) -> Recording:
        """A recording with metadata entries added or replaced."""
        return Recording(self.t, self.channels, self.units, {**self.metadata, **metadata})

    def equals(self, other: Recording) -> bool:
        """True when time, channels (names, order and values, bit for bit), units and metadata are equal."""
        return (
            isinstance(other, Recording)
            and np.array_equal(self.t, other.t)
            and list(self.channels) == list(other.channels)
            and all(np.array_equal(v, other.channels[n]) for n, v in self.channels.items())
            and self.units == other.units
            and self.metadata == other.metadata
        )

    def __repr__(self) -> str:
        span = f"{self.t[0]:g}..{self.t[-1]:g} s"
        return f"Recording({len(self)} samples, {span}, channels={list(self.channels)})"

    # ------------------------------------------------------------------ pandas
    def to_dataframe(self) -> pd.DataFrame:
        """A DataFrame with column ``t`` first, then the channels in order.

        Units and metadata are also attached as ``df.attrs["units"]`` and ``df.attrs["metadata"]``.
        """
        data: dict[str, NDArray[np.float64]] = {"t": self.t.copy()}
        data.update({n: v.copy() for n, v in self.channels.items()})
        df = pd.DataFrame(data)
        df.attrs["units"] = dict(self.units)
        df.attrs["metadata"] = json.loads(json.dumps(self.metadata))
        return df

    @classmethod
    def from_dataframe(
        cls,
        df: pd.DataFrame,
        *,
        units: Mapping[str, str] | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> Recording:
        """Build a recording from a DataFrame with a ``t`` column and one column per channel.

        Parameters
        ----------
        df
            Column ``t`` (s) and numeric channel columns.
        units, metadata
            Units by channel and metadata; default to ``df.attrs["units"]`` and ``df.attrs["metadata"]``
            when present (as written by :meth:`to_dataframe`).
        """
        if not isinstance(df, pd.DataFrame):
            raise RecordingError(f"from_dataframe: expected a pandas DataFrame, got {type(df).__name__}")
        cols = [str(c) for c in df.columns]
        if len(set(cols)) != len(cols):
            dup = sorted({c for c in cols if cols.count(c) > 1})[0]
            raise RecordingError(f"from_dataframe: column {dup!r} appears twice")
        if "t" not in cols:
            raise RecordingError(f"from_dataframe: no column 't' (time, s); the columns are {cols}")
        channels: dict[str, NDArray[np.float64]] = {}
        for col, name in zip(df.columns, cols, strict=True):
            if name == "t":
                continue
            series = df[col]
            if not (pd.api.types.is_numeric_dtype(series) and not pd.api.types.is_bool_dtype(series)):
                raise RecordingError(f"channel {name!r}: column has non-numeric dtype {series.dtype}")
            channels[name] = series.to_numpy(dtype=np.float64)
        if units is None:
            units = df.attrs.get("units", {})
        if metadata is None:
            metadata = df.attrs.get("metadata", {})
        units = {k: v for k, v in dict(units or {}).items() if k == "t" or k in channels}
        return cls(df["t"].to_numpy(dtype=np.float64), channels, units, dict(metadata or {}))

    # ------------------------------------------------------------------ parquet
    def save_parquet(self, path: str | os.PathLike[str]) -> Path:
        """Write the recording to a Parquet file, atomically (:func:`driveobs.atomic.atomic_path`).

        Returns
        -------
        Path
            The path written.
        """
        return write_parquet(path, self.t, self.channels, self.units, self.metadata)

    @classmethod
    def load_parquet(cls, path: str | os.PathLike[str]) -> Recording:
        """Read a recording written by :meth:`save_parquet` (or any Parquet file with a ``t`` column)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        source = Path(path)
        if not source.is_file():
            raise RecordingError(f"{source}: no such file")
        try:
            table = pq.read_table(source)
        except (OSError, pa.ArrowException) as exc:
            raise RecordingError(f"{source}: not a readable Parquet file ({exc})") from None
        schema_meta = table.schema.metadata or {}
        try:
            units = json.loads(schema_meta.get(_UNITS_KEY, b"{}"))
            metadata = json.loads(schema_meta.get(_METADATA_KEY, b"{}"))
        except json.JSONDecodeError as exc:
            raise RecordingError(f"{source}: corrupt driveobs metadata ({exc})") from None
        names = list(table.column_names)
        if "t" not in names:
            raise RecordingError(f"{source}: no column 't' (time, s); the columns are {names}")
        columns = {}
        for name in names:
            col = table.column(name)
            if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
                raise RecordingError(f"{source}: channel {name!r} has non-numeric type {col.type}")
            if col.null_count:
                raise RecordingError(f"{source}: channel {name!r} has {col.null_count} missing values")
            columns[name] = col.to_numpy().astype(np.float64, copy=False)
        t = columns.pop("t")
        try:
            return cls(t, columns, {k: v for k, v in units.items() if k == "t" or k in columns}, metadata)
        except RecordingError as exc:
            raise RecordingError(f"{source}: {exc}") from None


def stack(rec: Recording, names: Sequence[str]) -> NDArray[np.float64]:
    """The channels ``names`` of ``rec`` as the columns of one C-contiguous ``(N, len(names))`` array (the
    inputs ``u`` or the outputs ``y`` of a model, in its order).

    Raises
    ------
    MissingChannelError
        If a channel is not in the recording.
    """
    out = np.empty((len(rec), len(names)), dtype=np.float64)
    for j, n in enumerate(names):
        out[:, j] = rec[n]
    return out


def span_slice(t: NDArray[np.float64], a: float, b: float) -> slice:
    """The samples with ``a <= t <= b`` of an increasing time vector ``t``, as a slice (no copy)."""
    return slice(int(np.searchsorted(t, a, side="left")), int(np.searchsorted(t, b, side="right")))


def write_parquet(
    path: str | os.PathLike[str],
    t: NDArray[np.float64],
    columns: Mapping[str, NDArray[np.float64]],
    units: Mapping[str, str],
    metadata: Mapping[str, Any],
    blocks: Sequence[tuple[Sequence[str], NDArray[np.float64]]] = (),
    *,
    chunk: int = 1 << 20,
    compression: str = "snappy",
    dictionary: bool = True,
    tag: bool = True,
) -> Path:
    """Write the table ``t`` + ``columns`` (+ the columns of each 2-D block, e.g. the ``(N, n)`` estimates and
    covariances of a filter, without stacking them) as Parquet, atomically (:func:`driveobs.atomic.atomic_path`).

    The one Parquet writer of driveobs: recordings (:meth:`Recording.save_parquet`), estimates and
    indicators. Rows go out in row groups of ``chunk`` rows (bounded memory); the units (``t`` in s) and the
    metadata (JSON, no NaN: pass it through :func:`driveobs.jsonfile.json_safe` first) go into the schema
    metadata under the keys :meth:`Recording.load_parquet` reads. ``tag`` marks the file as a driveobs
    recording (``driveobs.format``); indicator tables, which may hold NaN where an indicator is undefined,
    are written without it.

    Returns
    -------
    Path
        The path written.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    from .atomic import atomic_path

    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    names = ["t", *columns, *(n for block_names, _ in blocks for n in block_names)]
    meta = {
        _UNITS_KEY: json.dumps({"t": "s", **{k: units.get(k, "") for k in names[1:]}}).encode(),
        _METADATA_KEY: json.dumps(metadata, allow_nan=False).encode(),
    }
    if tag:
        meta = {_FORMAT_KEY: _FORMAT.encode(), **meta}
    schema = pa.schema([(n, pa.float64()) for n in names]).with_metadata(meta)
    n_rows = int(np.shape(t)[0])

    def rows(r0: int, r1: int) -> pa.Table:
        arrays = [pa.array(np.ascontiguousarray(a[r0:r1], dtype=np.float64)) for a in (t, *columns.values())]
        for _, block in blocks:  # one transposing copy per block and row group
            part = np.ascontiguousarray(block[r0:r1].T, dtype=np.float64)
            arrays.extend(pa.array(part[j]) for j in range(part.shape[0]))
        return pa.Table.from_arrays(arrays, schema=schema)

    with atomic_path(target) as tmp:
        if n_rows <= chunk:  # one row group
            pq.write_table(rows(0, n_rows), str(tmp), compression=compression, use_dictionary=dictionary)
            return target
        writer = pq.ParquetWriter(str(tmp), schema, compression=compression, use_dictionary=dictionary)
        try:
            for r0 in range(0, n_rows, chunk):
                writer.write_table(rows(r0, min(r0 + chunk, n_rows)))
        finally:
            writer.close()
    return target
