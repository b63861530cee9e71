"""Units a recording's columns may be in, and their factors to SI (DESIGN.md: SI units everywhere).

A column in a unit ``u`` holds ``value_u``; its SI value is ``value_u * factor(u)``. Units are read by
:mod:`pint` (imported on first use: it takes about half a second), so the usual spellings and every SI
prefix work: ``mA``, ``kV``, ``V s``, ``V*s``, ``V·s`` and ``Vs`` (Wb), ``mWb``, ``N m``, ``N.m`` and
``Nm`` (torque), ``rpm``, ``krpm``, ``rev/s``, ``deg``, ``deg/s``, ``mrad``, ``us`` and ``µs``, ``kHz``,
``mohm`` and ``mΩ``, ``%``, ``1``. A spelling is a product of unit names, each with an optional exponent
(``^2``, ``**-1``, one digit), joined by spaces, ``*``, ``·`` or ``.``; ``/`` divides by the next one.
Numbers other than exponents are refused (the mapping's ``scale`` says how many units a raw value is).

Each unit is classified by its dimension into one :data:`QUANTITIES` entry, which gives the SI unit the
values are converted to (the unit written into the :class:`~driveobs.recording.Recording`):

- angles (rad, deg, rev, turn) and angular speeds (rad/s, rpm, deg/s, rev/s) are told apart from
  dimensionless numbers and frequencies by the radian in their definition: ``Hz`` (1/s) is a frequency
  and stays in Hz; it is **not** converted to an angular speed, since that would need a 2 pi that the
  unit does not say (write ``rev/s`` for revolutions per second, which is 2 pi rad/s);
- whether an angle or a speed is mechanical or electrical is the mapping's business
  (:mod:`driveobs.io.mapping`: ``mechanical`` and ``pole_pairs``);
- ``count`` (an encoder's counts) has no fixed factor: the mapping gives ``counts_per_revolution``.

A unit whose dimension is none of these (a length, a temperature) is refused with its dimension named.
"""

from __future__ import annotations

import functools
import math
import re
import unicodedata
from dataclasses import dataclass
from typing import Any

from ..errors import UnitError

__all__ = ["QUANTITIES", "Quantity", "Unit", "UnitError", "find_unit", "known_units", "parse_unit", "quantity_of"]

#: longest unit spelling accepted
MAX_UNIT_LENGTH = 40


@dataclass(frozen=True)
class Quantity:
    """A kind of signal a recording holds.

    Attributes
    ----------
    name
        ``"current"``, ``"voltage"``, ...
    si
        Its SI unit, as written into recordings (``""`` for dimensionless numbers).
    described
        For messages: ``"a flux linkage (Wb)"``.
    """

    name: str
    si: str
    described: str


#: the quantities a recorded column may be, keyed by the dimension (pint's) and the power of the radian
QUANTITIES: dict[tuple[tuple[tuple[str, int], ...], int], Quantity] = {
    ((("[current]", 1),), 0): Quantity("current", "A", "a current (A)"),
    ((("[current]", -1), ("[length]", 2), ("[mass]", 1), ("[time]", -3)), 0): Quantity("voltage", "V", "a voltage (V)"),
    ((("[current]", -1), ("[length]", 2), ("[mass]", 1), ("[time]", -2)), 0): Quantity(
        "flux", "Wb", "a flux linkage (Wb)"
    ),
    ((("[current]", -2), ("[length]", 2), ("[mass]", 1), ("[time]", -2)), 0): Quantity(
        "inductance", "H", "an inductance (H)"
    ),
    ((("[current]", -2), ("[length]", 2), ("[mass]", 1), ("[time]", -3)), 0): Quantity(
        "resistance", "ohm", "a resistance (ohm)"
    ),
    ((("[time]", 1),), 0): Quantity("time", "s", "a time (s)"),
    ((), 1): Quantity("angle", "rad", "an angle (rad)"),
    ((("[time]", -1),), 1): Quantity("speed", "rad/s", "an angular speed (rad/s)"),
    ((("[time]", -1),), 0): Quantity("frequency", "Hz", "a frequency (Hz)"),
    ((("[length]", 2), ("[mass]", 1), ("[time]", -2)), 0): Quantity("torque", "N m", "a torque (N m)"),
    ((("[length]", 2), ("[mass]", 1), ("[time]", -3)), 0): Quantity("power", "W", "a power (W)"),
    ((), 0): Quantity("dimensionless", "", "a dimensionless number"),
}
_BY_NAME = {q.name: q for q in QUANTITIES.values()}
#: the SI unit of each quantity, as pint reads it
_PINT_SI = {"N m": "N*m", "rad/s": "rad/s", "": "dimensionless"}

#: spellings that pint reads differently from a drive engineer (``Nm`` would be a "number metre", ``Vs`` and
#: ``rev`` are not defined): the whole word is replaced before pint sees it
_WORDS = {
    "Nm": "N*m",
    "kNm": "kN*m",
    "mNm": "mN*m",
    "Vs": "V*s",
    "mVs": "mV*s",
    "uVs": "uV*s",
    "kVs": "kV*s",
    "As": "A*s",
    "Ws": "W*s",
    "rev": "revolution",
    "revs": "revolution",
    "Ohm": "ohm",
    "mOhm": "mohm",
    "kOhm": "kohm",
    "%": "percent",
}
_TRANSLATE = str.maketrans(
    {
        "·": "*",
        "⋅": "*",
        "•": "*",
        "×": "*",
        "µ": "u",
        "μ": "u",
        "Ω": "ohm",
        "°": "deg",
        "²": "^2",
        "³": "^3",
        "⁻": "^-",
        "¹": "1",
    }
)
_TOKEN = re.compile(r"\s*([*./]?)\s*([A-Za-z%]+)(?:(?:\^|\*\*)(-?[0-9]))?")


@dataclass(frozen=True)
class Unit:
    """A unit of a recorded column.

    Attributes
    ----------
    name
        The spelling used in the mapping file, e.g. ``"mA"``.
    quantity
        ``"current"``, ``"voltage"``, ``"flux"``, ``"inductance"``, ``"resistance"``, ``"time"``, ``"angle"``,
        ``"speed"``, ``"frequency"``, ``"torque"``, ``"power"`` or ``"dimensionless"``.
    si
        The SI unit the values are converted to (the unit written into the :class:`Recording`).
    factor
        SI value per unit (``nan`` for ``count``, whose factor comes from the mapping).
    """

    name: str
    quantity: str
    si: str
    factor: float

    @property
    def is_angle_or_speed(self) -> bool:
        """Angles and speeds need ``mechanical`` (and maybe ``pole_pairs``) in the mapping."""
        return self.quantity in ("angle", "speed")

    @property
    def described(self) -> str:
        """The quantity for messages: ``"a flux linkage (Wb)"``."""
        return _BY_NAME[self.quantity].described


@functools.cache
def _registry() -> Any:
    import pint

    return pint.UnitRegistry()


def _pint_unit(text: str, shown: str) -> Any:
    """The pint unit of a normalised spelling, parsed factor by factor (no expression evaluation)."""
    import pint

    reg = _registry()
    unit = reg.dimensionless
    pos = 0
    first = True
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos or (first and m.group(1) in ("*", ".")):
            rest = text[pos:].strip()
            raise UnitError(
                f"unit {shown}: cannot read {rest[:20]!r} (a unit is a product of unit names with "
                "one-digit exponents, e.g. 'V s', 'rad/s', 'm/s^2')"
            )
        sep, word, exp = m.group(1), m.group(2), m.group(3)
        word = _WORDS.get(word, word)
        try:
            factor = reg.parse_units(word)
        except (pint.errors.PintError, ValueError, AttributeError, TypeError) as exc:
            raise UnitError(f"unit {shown}: {word!r} is not a unit ({exc})") from None
        probe = (1 * factor).to_root_units()
        if probe.dimensionless and not dict(probe.unit_items()) and word != "percent":
            raise UnitError(f"unit {shown}: {word!r} is a number, not a unit (give numbers as the scale)")
        power = int(exp) if exp is not None else 1
        unit = unit / factor**power if sep == "/" else unit * factor**power
        pos = m.end()
        first = False
    return unit


def parse_unit(name: object) -> Unit:
    """The unit spelled ``name`` (see the module docstring).

    Raises
    ------
    UnitError
        If it is not a string, cannot be read, or is not of a quantity in :data:`QUANTITIES`; the message
        starts with ``unit '<name>'`` and says why.
    """
    if not isinstance(name, str):
        raise UnitError(f"unit: expected a string such as 'A' or 'rad/s', got {type(name).__name__} {name!r:.60}")
    shown = repr(name) if len(name) <= 60 else repr(name[:57] + "...")
    if len(name) > MAX_UNIT_LENGTH:
        raise UnitError(f"unit {shown} is longer than {MAX_UNIT_LENGTH} characters")
    for ch in name:
        if unicodedata.category(ch) in {"Cc", "Cf", "Cs", "Co", "Cn"}:
            raise UnitError(f"unit {shown} contains the control character U+{ord(ch):04X}")
    text = name.strip()
    if text in ("", "1", "-"):
        return Unit(name, "dimensionless", "", 1.0)
    if text in ("count", "counts", "cnt"):
        return Unit(name, "angle", "rad", math.nan)
    import pint

    normal = re.sub(r"\A1\s*/", "/", unicodedata.normalize("NFKC", text.translate(_TRANSLATE)))
    unit = _pint_unit(normal, shown)
    root = (1 * unit).to_root_units()
    radians = dict(root.unit_items()).get("radian", 0)
    dims = tuple(sorted((str(k), int(v)) for k, v in dict(unit.dimensionality).items()))
    qty = QUANTITIES.get((dims, int(radians)))
    if qty is None:
        what = " ".join(f"{k}^{v}" if v != 1 else k for k, v in dims) or "dimensionless"
        if radians:
            what += f" rad^{radians}" if radians != 1 else " rad"
        raise UnitError(
            f"unit {shown} has the dimension {what}, which is none of the quantities a recording holds "
            f"({', '.join(q.described for q in QUANTITIES.values())})"
        )
    try:
        factor = float((1 * unit).to(_PINT_SI.get(qty.si, qty.si)).magnitude)
    except (pint.errors.PintError, ValueError) as exc:  # offset units (degC) and the like
        raise UnitError(f"unit {shown}: cannot be converted to {qty.si!r} ({exc})") from None
    if not (math.isfinite(factor) and factor > 0):
        raise UnitError(f"unit {shown}: its factor to {qty.si!r} is {factor!r}")
    return Unit(name, qty.name, qty.si, factor)


def known_units() -> str:
    """Examples of spellings, for error messages."""
    return "e.g. A, mA, V, kV, Wb, V s, mWb, s, ms, us, rad, deg, rev, count, rad/s, rpm, deg/s, Hz, N m, ohm, W, %"


def find_unit(name: str) -> Unit | None:
    """The unit spelled ``name`` (``""`` is dimensionless), or ``None`` if it cannot be read."""
    try:
        return parse_unit(name)
    except UnitError:
        return None


def quantity_of(si: str) -> Quantity | None:
    """The quantity whose unit a model names ``si`` (any spelling :func:`parse_unit` reads), or ``None``."""
    try:
        unit = parse_unit(si)
    except UnitError:
        return None
    return _BY_NAME[unit.quantity]
