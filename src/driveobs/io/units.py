"""Units a recording's columns may be in, and their factors to SI (DESIGN.md: SI units everywhere).

A column in a unit ``u`` holds ``value_u``; its SI value is ``value_u * factor(u)``. Angles and speeds are
converted to rad and rad/s here; whether they are mechanical or electrical is the mapping's business
(:mod:`driveobs.io.mapping`: ``mechanical`` and ``pole_pairs``). The unit ``count`` (an encoder's counts)
has no fixed factor: the mapping gives ``counts_per_revolution``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["UNITS", "Unit", "find_unit", "known_units"]


@dataclass(frozen=True)
class Unit:
    """A unit of a recorded column.

    Attributes
    ----------
    name
        The spelling used in the mapping file, e.g. ``"mA"``.
    quantity
        ``"current"``, ``"voltage"``, ``"time"``, ``"angle"``, ``"speed"``, ``"flux"``, ``"torque"``,
        ``"frequency"``, ``"resistance"``, ``"power"`` or ``"dimensionless"``.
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


def _table() -> dict[str, Unit]:
    rows: list[tuple[str, str, str, float]] = [
        ("A", "current", "A", 1.0),
        ("mA", "current", "A", 1e-3),
        ("uA", "current", "A", 1e-6),
        ("kA", "current", "A", 1e3),
        ("V", "voltage", "V", 1.0),
        ("mV", "voltage", "V", 1e-3),
        ("kV", "voltage", "V", 1e3),
        ("s", "time", "s", 1.0),
        ("ms", "time", "s", 1e-3),
        ("us", "time", "s", 1e-6),
        ("µs", "time", "s", 1e-6),
        ("ns", "time", "s", 1e-9),
        ("min", "time", "s", 60.0),
        ("rad", "angle", "rad", 1.0),
        ("mrad", "angle", "rad", 1e-3),
        ("deg", "angle", "rad", math.pi / 180.0),
        ("rev", "angle", "rad", 2.0 * math.pi),
        ("turn", "angle", "rad", 2.0 * math.pi),
        ("count", "angle", "rad", math.nan),
        ("rad/s", "speed", "rad/s", 1.0),
        ("deg/s", "speed", "rad/s", math.pi / 180.0),
        ("rpm", "speed", "rad/s", 2.0 * math.pi / 60.0),
        ("rev/min", "speed", "rad/s", 2.0 * math.pi / 60.0),
        ("rev/s", "speed", "rad/s", 2.0 * math.pi),
        ("Hz", "frequency", "Hz", 1.0),
        ("kHz", "frequency", "Hz", 1e3),
        ("Wb", "flux", "Wb", 1.0),
        ("mWb", "flux", "Wb", 1e-3),
        ("N m", "torque", "N m", 1.0),
        ("Nm", "torque", "N m", 1.0),
        ("N.m", "torque", "N m", 1.0),
        ("kN m", "torque", "N m", 1e3),
        ("ohm", "resistance", "ohm", 1.0),
        ("mohm", "resistance", "ohm", 1e-3),
        ("W", "power", "W", 1.0),
        ("kW", "power", "W", 1e3),
        ("1", "dimensionless", "", 1.0),
        ("%", "dimensionless", "", 1e-2),
    ]
    return {name: Unit(name, q, si, f) for name, q, si, f in rows}


#: every unit by its spelling
UNITS: dict[str, Unit] = _table()


def known_units() -> str:
    """The known spellings, for error messages."""
    return ", ".join(UNITS)


def find_unit(name: str) -> Unit | None:
    """The unit spelled ``name`` (``""`` is dimensionless), or ``None``."""
    if name == "":
        return UNITS["1"]
    return UNITS.get(name.strip())
