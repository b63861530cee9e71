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

What is checked where it is read (each refusal names the file, the table, the key and its line, see
:mod:`driveobs.tomltable`):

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

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import partial
from typing import Any

from ..errors import DriveObsError, MappingError
from ..names import check_identifier, check_text
from ..tomltable import Table, describe_rich, parse_toml, read_toml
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
        return _parse(parse_toml(text, source, MappingError, describe=describe_rich, what="mapping"))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> RecordingMapping:
        """Read a mapping file."""
        top = read_toml(
            path, "mapping file", MappingError, max_bytes=MAX_MAPPING_BYTES, describe=describe_rich, what="mapping"
        )
        return _parse(top)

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
def _unit(tab: Table, key: str = "unit") -> Unit:
    """The unit of a column (:func:`~driveobs.io.units.parse_unit`)."""
    v = tab.raw(key, None)
    if v is None:
        raise tab.error(key, f"missing: the unit of the column ({known_units()})")
    try:
        return parse_unit(v)
    except UnitError as exc:
        raise tab.error(key, str(exc)) from None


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
    raise MappingError(f"{where}: {describe_rich(value)} cannot be stored in the metadata (use a string)")


def _parse(top: Table) -> RecordingMapping:
    source = top.source.name
    options = _file_options(top.subtable("file", top.raw("file", {})))
    if top.raw("time", None) is None:
        raise MappingError(f"{source}: [time] is missing: give a time column or a sample_time")
    time = _time(top.table("time"))
    sig_data = top.raw("signals", None)
    if not sig_data:
        raise MappingError(f"{source}: [signals] is missing or empty: map at least one column")
    if not isinstance(sig_data, Mapping):
        raise MappingError(f"{source}: signals must be a table of [signals.<name>] tables")
    signals_t = top.table("signals")
    signals: list[SignalSpec] = []
    made: dict[str, str] = {}
    for key in signals_t:
        check_identifier(key, f"{source}: [signals] channel name")
        spec = _signal(signals_t.table(key), key)
        for target in spec.targets:
            if target in made:
                raise MappingError(
                    f"{source}: [signals.{key}] makes channel {target!r}, already made by [signals.{made[target]}]"
                )
            if target == "t":
                raise MappingError(f"{source}: [signals.{key}]: 't' is the time, not a channel name")
            made[target] = key
        signals.append(spec)
    repairs = _repairs(top.subtable("repairs", top.raw("repairs", {})))
    meta = top.raw("metadata", {})
    if not isinstance(meta, Mapping):
        raise MappingError(f"{source}: [metadata] must be a table")
    try:
        meta = _metadata(meta, f"{source}: [metadata]")
    except DriveObsError as exc:
        raise MappingError(str(exc)) from None
    top.done()
    return RecordingMapping(source, options, time, tuple(signals), repairs, dict(meta))


def _file_options(file_t: Table) -> FileOptions:
    fmt = file_t.string("format", None)
    if fmt is not None and fmt not in FORMATS:
        raise file_t.error("format", f"unknown format {fmt!r} (one of {', '.join(FORMATS)})")
    delimiter = file_t.string("delimiter", ",")
    decimal = file_t.string("decimal", ".")
    comment = file_t.string("comment", "#")
    for key, value in (("delimiter", delimiter), ("decimal", decimal)):
        if len(value) != 1:
            raise file_t.error(key, f"must be one character, got {value!r}")
    if delimiter == decimal:
        raise file_t.error("decimal", f"the decimal mark cannot be the delimiter {delimiter!r}")
    group = file_t.string("group", "")
    if "\x00" in group:
        raise file_t.error("group", "contains a NUL character")
    file_t.done()
    return FileOptions(fmt, delimiter, decimal, comment, group)


def _time(time_t: Table) -> TimeSpec:
    column = time_t.string("column", None)
    sample_time = time_t.number("sample_time", None, positive=True)
    start = time_t.number("start", 0.0)
    tolerance = time_t.number("tolerance", 1e-6)
    if not 0 <= tolerance < 0.5:
        raise time_t.error("tolerance", f"must be in [0, 0.5) (a fraction of the sample time), got {tolerance!r}")
    if column is None:
        if sample_time is None:
            raise MappingError(f"{time_t.source.name}: [time] needs a column or a sample_time (s)")
        for key in ("unit", "scale", "offset"):
            if time_t.has(key):
                raise time_t.error(key, "only with a time column")
        t_unit = parse_unit("s")
        scale, offset = 1.0, 0.0
    else:
        if time_t.has("start"):
            raise time_t.error("start", "only without a time column (the column gives the times)")
        t_unit = _unit(time_t)
        if t_unit.quantity != "time":
            raise time_t.error("unit", f"{t_unit.name!r} is not a unit of time")
        scale = time_t.number("scale", 1.0)
        offset = time_t.number("offset", 0.0)
    time_t.done()
    return TimeSpec(column, t_unit, scale, offset, sample_time, start, tolerance)


def _repairs(rep_t: Table) -> Repairs:
    drop = rep_t.raw("drop_leading_rows", 0)
    if isinstance(drop, bool) or not isinstance(drop, int) or drop < 0:
        raise rep_t.error("drop_leading_rows", f"expected a non-negative integer, got {drop!r}")
    interp = rep_t.boolean("interpolate_single_missing", False)
    rep_t.done()
    return Repairs(int(drop), interp)


def _columns(tab: Table, key: str) -> tuple[tuple[str, ...], tuple[str, ...], bool]:
    """The columns, the channels they make and ``balanced``: one ``column`` (the channel is the key) or
    the ``phases`` of a Clarke transform (channels ``to``)."""
    column = tab.string("column", None)
    phases = tab.strings("phases", None, nonempty=True)
    to = tab.strings("to", None, nonempty=True)
    if (column is None) == (phases is None):
        raise tab.error("column", 'give either column = "..." (one column) or phases = [...] (Clarke)')
    balanced = tab.boolean("balanced", False)
    if phases is not None:
        if len(phases) == 2 and not balanced:
            raise tab.error("phases", "two phase columns need balanced = true (third phase = -a - b)")
        if len(phases) not in (2, 3):
            raise tab.error("phases", f"expected 3 phase columns (or 2 with balanced = true), got {len(phases)}")
        if len(phases) == 3 and balanced:
            raise tab.error("balanced", "only with two phase columns")
        if len(set(phases)) != len(phases):
            raise tab.error("phases", f"a column is named twice: {list(phases)}")
        targets = to if to is not None else (f"{key}a", f"{key}b")
        if len(targets) != 2:
            raise tab.error("to", f"expected the alpha and beta channel names, got {list(targets)}")
        columns: tuple[str, ...] = phases
    else:
        if to is not None:
            raise tab.error("to", "only with phases (the channel is the key)")
        if balanced:
            raise tab.error("balanced", "only with phases")
        assert column is not None
        if not column:
            raise tab.error("column", "must not be empty")
        targets = (key,)
        columns = (column,)
    for target in targets:
        tab.wrap("to" if to is not None else "phases", partial(check_identifier, target, "channel name"))
    return columns, tuple(targets), balanced


def _signal(tab: Table, key: str) -> SignalSpec:
    columns, targets, balanced = _columns(tab, key)
    unit = _unit(tab)
    scale = tab.number("scale", 1.0)
    offset = tab.number("offset", 0.0)
    if scale == 0:
        raise tab.error("scale", "must not be zero")
    mechanical = tab.boolean("mechanical", None)
    pole_pairs = tab.count("pole_pairs", None)
    cpr = tab.count("counts_per_revolution", None)
    description = tab.string("description", "")
    tab.done()
    if unit.is_angle_or_speed:
        _check_angle(tab, unit, columns, targets, mechanical, pole_pairs)
    else:
        for k, v in (("mechanical", mechanical), ("pole_pairs", pole_pairs)):
            if v is not None:
                raise tab.error(k, f"only for angles and speeds (this column is a {unit.quantity})")
    if unit.name == "count":
        if cpr is None:
            raise tab.error("counts_per_revolution", 'missing: needed with unit = "count"')
    elif cpr is not None:
        raise tab.error("counts_per_revolution", 'only with unit = "count"')
    return SignalSpec(key, columns, targets, unit, scale, offset, mechanical, pole_pairs, cpr, balanced, description)


def _check_angle(
    tab: Table,
    unit: Unit,
    columns: tuple[str, ...],
    targets: tuple[str, ...],
    mechanical: bool | None,
    pole_pairs: int | None,
) -> None:
    """An angle or a speed: one column, said to be mechanical or not, with the pole pairs when it feeds a
    channel of the other kind (and only then)."""
    if len(columns) > 1:
        raise tab.error("phases", f"a Clarke transform of {unit.quantity}s makes no sense")
    if mechanical is None:
        raise tab.error(
            "mechanical",
            f"missing: say whether the {unit.quantity} in {columns[0]!r} is mechanical (true) or electrical (false)",
        )
    target_mech = targets[0].endswith("_m")
    if mechanical != target_mech and pole_pairs is None:
        what = "a mechanical column feeds an electrical" if mechanical else "an electrical one feeds a mechanical"
        raise tab.error("pole_pairs", f"missing: {what} channel {targets[0]!r}")
    if mechanical == target_mech and pole_pairs is not None:
        raise tab.error(
            "pole_pairs",
            f"not used: column and channel {targets[0]!r} are both {'mechanical' if mechanical else 'electrical'}",
        )
