"""Operating points given on the command line: ``--at NAME=VALUE ...`` (``driveobs analyze``, ``driveobs map``).

One parser for every command that takes a point, so that a malformed, non-finite or repeated value gets the
same message everywhere (naming the item as typed) and a non-zero exit through a
:class:`~driveobs.errors.DriveObsError`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .errors import DriveObsError

__all__ = ["parse_assignment", "parse_at"]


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
        name, v = parse_assignment(item, option="--at", allowed=allowed, expected=_expected(allowed, unit), error=error)
        if name in point:
            raise error(f"--at: {name!r} is given twice")
        point[name] = v
    return point


def parse_assignment(
    item: str,
    *,
    option: str,
    allowed: Sequence[str] | None = None,
    expected: str = "NAME=VALUE",
    error: type[DriveObsError] = DriveObsError,
) -> tuple[str, float]:
    """One ``NAME=VALUE`` word typed after ``option`` (``--at``, ``--param``): the name and the finite value.

    The name is checked against ``allowed`` (if given) before the value is read.

    Raises
    ------
    DriveObsError
        (``error``) ``"{option} {item!r}: expected {expected}"`` without ``=`` or an allowed name; a message
        naming the item if the value is not a finite number.
    """
    name, sep, text = item.partition("=")
    name = name.strip()
    if not sep or not name or (allowed is not None and name not in allowed):
        raise error(f"{option} {item!r}: expected {expected}")
    try:
        value = float(text)
    except ValueError:
        raise error(f"{option} {item!r}: {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise error(f"{option} {item!r}: the value must be finite")
    return name, value
