"""The mapping file: which column of a recorded file is which signal, in which unit and scale.

A bench log rarely uses the paper's symbols or SI units. A TOML mapping file says how to turn its columns
into a :class:`~driveobs.recording.Recording` whose channels are named after the model's variables
(``i_sa``, ``v_f``, ``theta``, ``omega_e``, ...) and are in SI units, angles and speeds electrical
(DESIGN.md). Every key is checked; an unknown key, unit or value is refused with the file and the key, and
nothing is guessed (an angle must say whether it is mechanical, a mechanical one its pole pairs)::

    [file]                        # optional: how to read the file
    format = "csv"                # csv | parquet | mat | hdf5 (default: from the file name)
    delimiter = ","               # CSV: field separator (default ",")
    decimal = "."                 # CSV: decimal mark (default ".")
    comment = "#"                 # CSV: lines starting with it before the header are skipped (default "#")
    group = "/bench"              # HDF5 / MAT: the group (struct) holding the columns (default: the root)

    [time]                        # a time column ...
    column = "time_us"
    unit = "us"
    sample_time = 1e-4            # nominal sample time, s (default: the median step of the time column)
    tolerance = 0.1               # largest allowed |t[k+1] - t[k] - Ts| / Ts (default 1e-6)
    # ... or no column: sample_time = 1e-4 and start = 0.0 (s) give t = start + k sample_time

    [signals.i_s]                 # three phases -> alpha-beta by the amplitude-invariant Clarke transform
    phases = ["ia_mA", "ib_mA", "ic_mA"]   # or two phases with balanced = true (i_c = -i_a - i_b)
    to = ["i_sa", "i_sb"]         # default: the key + "a" and + "b" (i_s -> i_sa, i_sb)
    unit = "mA"

    [signals.i_f]                 # one column -> one channel
    column = "if_raw"
    unit = "A"
    scale = 0.01                  # value in `unit` = raw * scale + offset (defaults 1 and 0)
    offset = -20.48

    [signals.theta]               # encoder: mechanical counts -> electrical angle
    column = "enc"
    unit = "count"
    counts_per_revolution = 4096
    mechanical = true             # required for every angle and speed
    pole_pairs = 2                # required when a mechanical signal feeds an electrical channel

    [repairs]                     # opt-in, documented, and reported in the summary
    drop_leading_rows = 0         # ignore the first rows of data (before any check)
    interpolate_single_missing = false   # a single missing sample (empty or NaN cell, or one missing
                                         # time step) is replaced by the mean of its two neighbours

    [metadata]                    # optional: copied into the recording's metadata
    bench = "test bench 3"

Channel names ending in ``_m`` are mechanical (DESIGN.md); any other angle or speed channel is electrical,
so a mechanical source is multiplied by ``pole_pairs``.

What is checked where it is read (each refusal names the file, the table and the key):

- the file is UTF-8 text of at most :data:`MAX_MAPPING_BYTES` bytes, and valid TOML;
- every channel name (a ``[signals.<name>]`` key, the names in ``to``) is an ASCII identifier
  (:func:`driveobs.names.check_identifier`: it may become a model variable in generated code); column
  names, the group, descriptions and metadata text contain no control characters
  (:func:`driveobs.names.check_text`);
- numbers are numbers: a boolean, a string, a TOML date or time, a table or an array where a number is
  expected is refused; so is NaN or an infinity; ``sample_time`` is positive, ``scale`` not zero (it may be
  negative: a sensor wired the other way round), ``pole_pairs`` and ``counts_per_revolution`` are
  positive integers;
- units are read by :mod:`driveobs.io.units` (pint); :meth:`RecordingMapping.check_units` compares them
  with the quantities a model expects (``unit 'A' is a current (A), but channel 'psi' is a flux linkage
  (Wb)``);
- ``[metadata]`` holds strings, numbers, booleans, arrays and tables only (no dates: they are not JSON).
"""

from __future__ import annotations

import datetime
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import DriveObsError, MappingError
from ..names import check_identifier, check_text
from .units import Unit, UnitError, known_units, parse_unit, quantity_of

__all__ = ["FORMATS", "FileOptions", "MappingError", "RecordingMapping", "Repairs", "SignalSpec", "TimeSpec"]

#: the file formats, by the names used in mapping files and on the command line
FORMATS = ("csv", "parquet", "mat", "hdf5")
#: largest mapping file read, bytes
MAX_MAPPING_BYTES = 1 << 20


@dataclass(frozen=True)
class FileOptions:
    """How to read the file (table ``[file]``).

    Attributes
    ----------
    format
        One of :data:`FORMATS`, or ``None`` for "from the file name".
    delimiter, decimal, comment
        CSV field separator, decimal mark and comment prefix (lines before the header).
    group
        HDF5 group or MAT struct holding the columns (``""``: the root).
    """

    format: str | None = None
    delimiter: str = ","
    decimal: str = "."
    comment: str = "#"
    group: str = ""


@dataclass(frozen=True)
class TimeSpec:
    """Where the time comes from (table ``[time]``).

    Attributes
    ----------
    column
        The time column, or ``None`` when the samples are ``sample_time`` apart from ``start``.
    unit, scale, offset
        Time in ``unit`` = ``raw * scale + offset``.
    sample_time
        Nominal sample time, s; ``None`` with a column means the median step.
    start
        Time of the first sample when there is no column, s.
    tolerance
        Largest allowed relative deviation of a time step from the sample time.
    """

    column: str | None
    unit: Unit
    scale: float = 1.0
    offset: float = 0.0
    sample_time: float | None = None
    start: float = 0.0
    tolerance: float = 1e-6


@dataclass(frozen=True)
class SignalSpec:
    """One entry of ``[signals]``: columns -> channel(s).

    Attributes
    ----------
    key
        The key in the mapping file (``signals.<key>``).
    columns
        One column, or the two or three phase columns of a Clarke transform.
    targets
        The channel names: one, or the alpha and beta channels.
    unit, scale, offset
        Value in ``unit`` = ``raw * scale + offset``.
    mechanical
        For angles and speeds: whether the column is a mechanical quantity; ``None`` for other quantities.
    pole_pairs
        ``p``, when a mechanical column feeds an electrical channel (or the reverse).
    counts_per_revolution
        For ``unit = "count"``.
    balanced
        Two phase columns, the third being minus their sum.
    description
        Free text for the summary.
    """

    key: str
    columns: tuple[str, ...]
    targets: tuple[str, ...]
    unit: Unit
    scale: float = 1.0
    offset: float = 0.0
    mechanical: bool | None = None
    pole_pairs: float | None = None
    counts_per_revolution: float | None = None
    balanced: bool = False
    description: str = ""

    @property
    def three_phase(self) -> bool:
        """Whether this entry applies the Clarke transform."""
        return len(self.targets) == 2

    @property
    def is_angle(self) -> bool:
        """Angles are interpolated along the shorter way round when repaired."""
        return self.unit.quantity == "angle"

    @property
    def factor(self) -> float:
        """SI value of the channel per unit of ``raw * scale + offset``."""
        f = self.unit.factor
        if self.unit.name == "count":
            assert self.counts_per_revolution is not None
            f = 2.0 * math.pi / self.counts_per_revolution
        if self.mechanical is not None and self.pole_pairs is not None:
            electrical_target = not self.targets[0].endswith("_m")
            if self.mechanical and electrical_target:
                f *= self.pole_pairs
            elif not self.mechanical and not electrical_target:
                f /= self.pole_pairs
        return f

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description for the summary."""
        out: dict[str, Any] = {
            "columns": list(self.columns),
            "unit": self.unit.name,
            "si_unit": self.unit.si,
            "scale": self.scale,
            "offset": self.offset,
            "factor_to_si": self.factor,
        }
        if self.three_phase:
            out["transform"] = "Clarke, amplitude-invariant" + (
                " (balanced: third phase = -a - b)" if self.balanced else ""
            )
        if self.mechanical is not None:
            out["mechanical"] = self.mechanical
        if self.pole_pairs is not None:
            out["pole_pairs"] = self.pole_pairs
        if self.counts_per_revolution is not None:
            out["counts_per_revolution"] = self.counts_per_revolution
        if self.description:
            out["description"] = self.description
        return out


@dataclass(frozen=True)
class Repairs:
    """Opt-in repairs (table ``[repairs]``); every repair done is reported.

    Attributes
    ----------
    drop_leading_rows
        Rows of data ignored at the start of the file.
    interpolate_single_missing
        Replace a single missing sample (an empty or NaN cell whose neighbours are present, or one missing
        time step) by the mean of its two neighbours (along the shorter way round for angles).
    """

    drop_leading_rows: int = 0
    interpolate_single_missing: bool = False


@dataclass(frozen=True)
class RecordingMapping:
    """A parsed mapping file.

    Attributes
    ----------
    source
        Where it comes from (the file name), for messages.
    file, time, signals, repairs
        The tables of the file.
    metadata
        The ``[metadata]`` table.
    """

    source: str
    file: FileOptions
    time: TimeSpec
    signals: tuple[SignalSpec, ...]
    repairs: Repairs = field(default_factory=Repairs)
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def targets(self) -> tuple[str, ...]:
        """Every channel the mapping makes, in order."""
        return tuple(t for s in self.signals for t in s.targets)

    @property
    def columns(self) -> tuple[str, ...]:
        """Every column the mapping reads (time first), without repetition."""
        cols: list[str] = [self.time.column] if self.time.column else []
        for s in self.signals:
            cols.extend(s.columns)
        return tuple(dict.fromkeys(cols))

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description for the summary."""
        return {
            "source": self.source,
            "time": {
                "column": self.time.column,
                "unit": self.time.unit.name,
                "sample_time": self.time.sample_time,
                "tolerance": self.time.tolerance,
            },
            "signals": {t: s.describe() for s in self.signals for t in s.targets},
            "repairs": {
                "drop_leading_rows": self.repairs.drop_leading_rows,
                "interpolate_single_missing": self.repairs.interpolate_single_missing,
            },
        }

    @classmethod
    def from_toml(cls, text: str, *, source: str = "<mapping>") -> RecordingMapping:
        """Parse a mapping file's text.

        Raises
        ------
        MappingError
            With ``source`` and the offending key.
        """
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise MappingError(f"{source}: not valid TOML ({exc})") from None
        except ValueError as exc:  # an integer of more than 4300 digits
            raise MappingError(f"{source}: not a valid mapping ({exc})") from None
        except RecursionError:
            raise MappingError(f"{source}: not a valid mapping (arrays or tables nested too deeply)") from None
        return _parse(data, source)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> RecordingMapping:
        """Read a mapping file."""
        p = Path(path)
        if not p.is_file():
            raise MappingError(f"{p}: no such mapping file")
        try:
            size = p.stat().st_size
            if size > MAX_MAPPING_BYTES:
                raise MappingError(f"{p}: the mapping file has {size} bytes, more than {MAX_MAPPING_BYTES}")
            raw = p.read_bytes()
        except OSError as exc:
            raise MappingError(f"{p}: cannot read the mapping file ({exc.strerror or exc})") from None
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = raw[: exc.start].count(b"\n") + 1
            raise MappingError(
                f"{p}: line {line}: the mapping file is not UTF-8 text (byte {raw[exc.start]:#04x}); save it as UTF-8"
            ) from None
        return cls.from_toml(text, source=str(p))

    def check_units(self, expected: Mapping[str, str]) -> None:
        """Refuse a signal whose unit is not of the quantity a model expects for its channel.

        Parameters
        ----------
        expected
            Channel -> the unit a model has for it (``"Wb"``, ``"rad/s"``, any spelling
            :func:`~driveobs.io.units.parse_unit` reads). Channels not listed, and units that are not of a
            known quantity (free text in a model), are not checked.

        Raises
        ------
        MappingError
            ``map.toml: [signals.psi] unit: 'A' is a current (A), but channel 'psi' is a flux linkage (Wb)``.
        """
        for spec in self.signals:
            for target in spec.targets:
                want = quantity_of(expected[target]) if target in expected else None
                if want is not None and want.name != spec.unit.quantity:
                    raise MappingError(
                        f"{self.source}: [signals.{spec.key}] unit: {spec.unit.name!r} is "
                        f"{spec.unit.described}, but channel {target!r} is {want.described} in the "
                        "model"
                    )


# ---------------------------------------------------------------------------------------------- parsing
class _Table:
    """A TOML table being parsed: typed getters that name the key, and a check for unknown keys."""

    def __init__(self, source: str, where: str, data: Any) -> None:
        if not isinstance(data, Mapping):
            raise MappingError(f"{source}: [{where}] must be a table")
        self.source, self.where, self.data = source, where, dict(data)
        self.used: set[str] = set()

    def err(self, key: str, text: str) -> MappingError:
        shown = key if key.isascii() and key.isprintable() and len(key) <= 64 else repr(key[:64])
        return MappingError(f"{self.source}: [{self.where}] {shown}: {text}")

    def get(self, key: str) -> Any:
        self.used.add(key)
        return self.data.get(key)

    def string(self, key: str, default: str | None = None) -> str | None:
        v = self.get(key)
        if v is None:
            return default
        if not isinstance(v, str):
            raise self.err(key, f"expected a string, got {_kind(v)}")
        try:
            return check_text(v, "text")
        except DriveObsError as exc:
            raise self.err(key, str(exc).removeprefix("text: ")) from None

    def number(self, key: str, default: float | None = None, *, positive: bool = False) -> float | None:
        v = self.get(key)
        if v is None:
            return default
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(key, f"expected a number, got {_kind(v)}")
        try:
            value = float(v)
        except OverflowError:  # an integer of hundreds of digits
            raise self.err(key, "the integer is too large (more than 1e308)") from None
        if not math.isfinite(value):
            raise self.err(key, f"expected a finite number, got {v!r}")
        if positive and not value > 0:
            raise self.err(key, f"must be positive, got {v!r}")
        return value

    def count(self, key: str) -> int | None:
        """A positive integer (``2`` or ``2.0``), or ``None`` when absent."""
        v = self.number(key, positive=True)
        if v is None:
            return None
        if v != int(v):
            raise self.err(key, f"must be a whole number, got {v!r}")
        return int(v)

    def boolean(self, key: str, default: bool | None = None) -> bool | None:
        v = self.get(key)
        if v is None:
            return default
        if not isinstance(v, bool):
            raise self.err(key, f"expected true or false, got {_kind(v)}")
        return v

    def strings(self, key: str) -> tuple[str, ...] | None:
        v = self.get(key)
        if v is None:
            return None
        if not (isinstance(v, list) and all(isinstance(x, str) and x for x in v)):
            raise self.err(key, f"expected a list of non-empty strings, got {_kind(v)}")
        for x in v:
            try:
                check_text(x, "text")
            except DriveObsError as exc:
                raise self.err(key, str(exc).removeprefix("text: ")) from None
        return tuple(v)

    def unit(self, key: str = "unit", default: str | None = None) -> Unit:
        v = self.get(key)
        if v is None:
            v = default
        if v is None:
            raise self.err(key, f"missing: the unit of the column ({known_units()})")
        try:
            return parse_unit(v)
        except UnitError as exc:
            raise self.err(key, str(exc)) from None

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise self.err(extra[0], f"unknown key (allowed: {', '.join(sorted(self.used))})")


def _kind(v: Any) -> str:
    """What a TOML value is, for messages."""
    if isinstance(v, bool):
        return f"a boolean ({str(v).lower()})"
    if isinstance(v, (datetime.datetime, datetime.date, datetime.time)):
        return f"a TOML date/time ({v.isoformat()})"
    if isinstance(v, Mapping):
        return "a table"
    if isinstance(v, list):
        return f"an array of {len(v)}"
    if isinstance(v, str):
        shown = repr(v) if len(v) <= 40 else repr(v[:37] + "...")
        return f"the string {shown}"
    return f"{type(v).__name__} {v!r:.40}"


#: deepest nesting of arrays and tables in ``[metadata]``
MAX_METADATA_DEPTH = 16


def _metadata(value: Any, where: str, depth: int = 0) -> Any:
    """``[metadata]`` values as JSON-ready values, refusing what JSON cannot hold (dates, NaN)."""
    if isinstance(value, (Mapping, list)) and depth >= MAX_METADATA_DEPTH:
        raise MappingError(f"{where}: nested more than {MAX_METADATA_DEPTH} levels deep")
    if isinstance(value, Mapping):
        out = {}
        for key, v in value.items():
            check_text(key, f"{where}: key")
            out[key] = _metadata(v, f"{where}.{key}", depth + 1)
        return out
    if isinstance(value, list):
        return [_metadata(v, f"{where}[{k}]", depth + 1) for k, v in enumerate(value)]
    if isinstance(value, str):
        return check_text(value, where)
    if isinstance(value, (bool, int)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise MappingError(f"{where}: {value!r} is not a finite number")
        return value
    raise MappingError(f"{where}: {_kind(value)} cannot be stored in the metadata (use a string)")


def _parse(data: dict[str, Any], source: str) -> RecordingMapping:
    top = _Table(source, "top level", data)
    file_t = _Table(source, "file", top.get("file") or {})
    fmt = file_t.string("format")
    if fmt is not None and fmt not in FORMATS:
        raise file_t.err("format", f"unknown format {fmt!r} (one of {', '.join(FORMATS)})")
    delimiter = file_t.string("delimiter", ",")
    decimal = file_t.string("decimal", ".")
    comment = file_t.string("comment", "#")
    assert delimiter is not None and decimal is not None and comment is not None
    for key, value in (("delimiter", delimiter), ("decimal", decimal)):
        if len(value) != 1:
            raise file_t.err(key, f"must be one character, got {value!r}")
    if delimiter == decimal:
        raise file_t.err("decimal", f"the decimal mark cannot be the delimiter {delimiter!r}")
    group = file_t.string("group", "") or ""
    if "\x00" in group:
        raise file_t.err("group", "contains a NUL character")
    file_t.done()
    options = FileOptions(fmt, delimiter, decimal, comment, group)

    if top.get("time") is None:
        raise MappingError(f"{source}: [time] is missing: give a time column or a sample_time")
    time_t = _Table(source, "time", top.get("time"))
    column = time_t.string("column")
    sample_time = time_t.number("sample_time", positive=True)
    start = time_t.number("start", 0.0)
    tolerance = time_t.number("tolerance", 1e-6)
    assert start is not None and tolerance is not None
    if not 0 <= tolerance < 0.5:
        raise time_t.err("tolerance", f"must be in [0, 0.5) (a fraction of the sample time), got {tolerance!r}")
    if column is None:
        if sample_time is None:
            raise MappingError(f"{source}: [time] needs a column or a sample_time (s)")
        for key in ("unit", "scale", "offset"):
            if time_t.data.get(key) is not None:
                raise time_t.err(key, "only with a time column")
        t_unit = parse_unit("s")
        scale, offset = 1.0, 0.0
    else:
        if time_t.data.get("start") is not None:
            raise time_t.err("start", "only without a time column (the column gives the times)")
        t_unit = time_t.unit("unit")
        if t_unit.quantity != "time":
            raise time_t.err("unit", f"{t_unit.name!r} is not a unit of time")
        scale_v = time_t.number("scale", 1.0)
        offset_v = time_t.number("offset", 0.0)
        assert scale_v is not None and offset_v is not None
        scale, offset = scale_v, offset_v
    time_t.done()
    time = TimeSpec(column, t_unit, scale, offset, sample_time, start, tolerance)

    sig_data = top.get("signals")
    if not sig_data:
        raise MappingError(f"{source}: [signals] is missing or empty: map at least one column")
    if not isinstance(sig_data, Mapping):
        raise MappingError(f"{source}: signals must be a table of [signals.<name>] tables")
    signals: list[SignalSpec] = []
    made: dict[str, str] = {}
    for key, entry in sig_data.items():
        check_identifier(key, f"{source}: [signals] channel name")
        spec = _signal(source, key, entry)
        for target in spec.targets:
            if target in made:
                raise MappingError(
                    f"{source}: [signals.{key}] makes channel {target!r}, already made by [signals.{made[target]}]"
                )
            if target == "t":
                raise MappingError(f"{source}: [signals.{key}]: 't' is the time, not a channel name")
            made[target] = key
        signals.append(spec)

    rep_t = _Table(source, "repairs", top.get("repairs") or {})
    drop = rep_t.get("drop_leading_rows")
    if drop is None:
        drop = 0
    if isinstance(drop, bool) or not isinstance(drop, int) or drop < 0:
        raise rep_t.err("drop_leading_rows", f"expected a non-negative integer, got {drop!r}")
    interp = rep_t.boolean("interpolate_single_missing", False)
    assert interp is not None
    rep_t.done()
    meta = top.get("metadata") or {}
    if not isinstance(meta, Mapping):
        raise MappingError(f"{source}: [metadata] must be a table")
    try:
        meta = _metadata(meta, f"{source}: [metadata]")
    except DriveObsError as exc:
        raise MappingError(str(exc)) from None
    top.done()
    return RecordingMapping(source, options, time, tuple(signals), Repairs(int(drop), interp), dict(meta))


def _signal(source: str, key: str, entry: Any) -> SignalSpec:
    tab = _Table(source, f"signals.{key}", entry)
    column = tab.string("column")
    phases = tab.strings("phases")
    to = tab.strings("to")
    if (column is None) == (phases is None):
        raise tab.err("column", 'give either column = "..." (one column) or phases = [...] (Clarke)')
    balanced = tab.boolean("balanced", False)
    assert balanced is not None
    if phases is not None:
        if len(phases) == 2 and not balanced:
            raise tab.err("phases", "two phase columns need balanced = true (third phase = -a - b)")
        if len(phases) not in (2, 3):
            raise tab.err("phases", f"expected 3 phase columns (or 2 with balanced = true), got {len(phases)}")
        if len(phases) == 3 and balanced:
            raise tab.err("balanced", "only with two phase columns")
        if len(set(phases)) != len(phases):
            raise tab.err("phases", f"a column is named twice: {list(phases)}")
        targets = to if to is not None else (f"{key}a", f"{key}b")
        if len(targets) != 2:
            raise tab.err("to", f"expected the alpha and beta channel names, got {list(targets)}")
        columns: tuple[str, ...] = phases
    else:
        if to is not None:
            raise tab.err("to", "only with phases (the channel is the key)")
        if balanced:
            raise tab.err("balanced", "only with phases")
        assert column is not None
        if not column:
            raise tab.err("column", "must not be empty")
        targets = (key,)
        columns = (column,)
    for target in targets:
        try:
            check_identifier(target, "channel name")
        except DriveObsError as exc:
            raise tab.err("to" if to is not None else "phases", str(exc)) from None
    unit = tab.unit()
    scale = tab.number("scale", 1.0)
    offset = tab.number("offset", 0.0)
    assert scale is not None and offset is not None
    if scale == 0:
        raise tab.err("scale", "must not be zero")
    mechanical = tab.boolean("mechanical")
    pole_pairs = tab.count("pole_pairs")
    cpr = tab.count("counts_per_revolution")
    description = tab.string("description", "") or ""
    tab.done()
    if unit.is_angle_or_speed:
        if phases is not None:
            raise tab.err("phases", f"a Clarke transform of {unit.quantity}s makes no sense")
        if mechanical is None:
            raise tab.err(
                "mechanical",
                f"missing: say whether the {unit.quantity} in {column!r} is mechanical (true) or electrical (false)",
            )
        target_mech = targets[0].endswith("_m")
        if mechanical != target_mech and pole_pairs is None:
            what = "a mechanical column feeds an electrical" if mechanical else "an electrical one feeds a mechanical"
            raise tab.err("pole_pairs", f"missing: {what} channel {targets[0]!r}")
        if mechanical == target_mech and pole_pairs is not None:
            raise tab.err(
                "pole_pairs",
                f"not used: column and channel {targets[0]!r} are both {'mechanical' if mechanical else 'electrical'}",
            )
    else:
        for k, v in (("mechanical", mechanical), ("pole_pairs", pole_pairs)):
            if v is not None:
                raise tab.err(k, f"only for angles and speeds (this column is a {unit.quantity})")
    if unit.name == "count":
        if cpr is None:
            raise tab.err("counts_per_revolution", 'missing: needed with unit = "count"')
    elif cpr is not None:
        raise tab.err("counts_per_revolution", 'only with unit = "count"')
    return SignalSpec(
        key, columns, tuple(targets), unit, scale, offset, mechanical, pole_pairs, cpr, balanced, description
    )
