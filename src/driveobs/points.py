"""Operating points given on the command line: ``--at NAME=VALUE ...`` (``driveobs analyze``, ``driveobs map``).

One parser for every command that takes a point, so that a malformed, non-finite or repeated value gets the
same message everywhere (naming the item as typed) and a non-zero exit through a
:class:`~driveobs.errors.DriveObsError`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .errors import DriveObsError

__all__ = ["parse_at"]


def _expected(allowed: Sequence[str] | None, unit: str) -> str:
    if not allowed:
        return "name=value"
    forms = [f"{n}=VALUE" for n in allowed]
    text = forms[0] if len(forms) == 1 else f"{', '.join(forms[:-1])} or {forms[-1]}"
    return f"{text} ({unit})" if unit else text


def parse_at(
    items: Sequence[str],
    *,
    allowed: Sequence[str] | None = None,
    unit: str = "",
    error: type[DriveObsError] = DriveObsError,
) -> dict[str, float]:
    """The point ``{name: value}`` of ``--at NAME=VALUE ...``.

    Parameters
    ----------
    items
        The ``NAME=VALUE`` words as typed.
    allowed
        The names the command accepts (any name if ``None``; the model checks it later).
    unit
        The unit of the values, for the message (e.g. ``"A"``).
    error
        The :class:`DriveObsError` subclass to raise (the command's own).

    Raises
    ------
    DriveObsError
        (``error``) If an item is not ``NAME=VALUE`` with an allowed name, the value is not a finite number, or a
        name is given twice; the message names the item.
    """
    point: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name or (allowed is not None and name not in allowed):
            raise error(f"--at {item!r}: expected {_expected(allowed, unit)}")
        try:
            v = float(value)
        except ValueError:
            raise error(f"--at {item!r}: {value!r} is not a number") from None
        if not math.isfinite(v):
            raise error(f"--at {item!r}: the value must be finite")
        if name in point:
            raise error(f"--at: {name!r} is given twice")
        point[name] = v
    return point
