"""Nominal (scaling) values of a model's states and inputs, from the model's own parameters.

The nominal value of a state or an input scales the numeric measures (Gramian, sigma_min, the random
points of the generic rank). A library machine carries the paper machine's (100 A, 0.03 Wb, ...). When a
user gives their own parameters (``driveobs export --param ...``), a nominal that a parameter of the same
unit fixes is taken from it (the flux states of a PMSM from its magnet flux ``psi_r`` in Wb, a load-torque
state from a torque parameter); the others are kept and *named* in the exported file's header, with the
way to set them (``--nominal NAME=VALUE`` or ``[variables.NAME] nominal``), since no parameter of the model
gives their scale (a current scale needs the drive's rating, which a model does not hold).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

from .errors import DriveObsError
from .model import Model, Variable
from .names import check_identifier

__all__ = ["derived_nominals", "parse_nominals", "with_nominals"]


def derived_nominals(model: Model) -> dict[str, tuple[float, str]]:
    """Variable name -> (nominal, where it comes from) for every state and input of ``model``.

    A variable with a unit that some nonzero parameter also has gets the largest such parameter's magnitude
    (``"parameter NAME"``); the others keep their nominal (``"kept"``).
    """
    out: dict[str, tuple[float, str]] = {}
    for v in (*model.states, *model.inputs):
        same = [p for p in model.parameters if v.unit and p.unit == v.unit and p.value != 0]
        if same:
            p = max(same, key=lambda q: abs(q.value))
            out[v.name] = (abs(p.value), f"parameter {p.name}")
        else:
            out[v.name] = (v.nominal, "kept")
    return out


def parse_nominals(items: Sequence[str], model: Model) -> dict[str, float]:
    """``--nominal NAME=VALUE`` items (positive, finite, NAME a state or an input of ``model``)."""
    names = (*model.state_names, *model.input_names)
    out: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep:
            raise DriveObsError(f"--nominal {item!r}: expected NAME=VALUE")
        check_identifier(name, f"--nominal {item!r}")
        if name not in names:
            raise DriveObsError(
                f"--nominal {item!r}: {name!r} is neither a state nor an input of {model.name!r} ({', '.join(names)})"
            )
        try:
            value = float(text)
        except ValueError:
            raise DriveObsError(f"--nominal {item!r}: {text.strip()!r} is not a number") from None
        if not (math.isfinite(value) and value > 0):
            raise DriveObsError(f"--nominal {item!r}: a nominal value is a positive finite number")
        out[name] = value
    return out


def with_nominals(model: Model, nominals: Mapping[str, tuple[float, str]]) -> tuple[Model, list[str]]:
    """``model`` with the nominals of ``nominals``, and the lines saying where each comes from."""

    def put(vs: tuple[Variable, ...]) -> tuple[Variable, ...]:
        return tuple(dataclasses.replace(v, nominal=nominals[v.name][0]) if v.name in nominals else v for v in vs)

    new = dataclasses.replace(model, states=put(model.states), inputs=put(model.inputs))
    derived = [f"{k} = {v:g} ({src})" for k, (v, src) in nominals.items() if src not in ("kept", "--nominal")]
    given = [f"{k} = {v:g}" for k, (v, src) in nominals.items() if src == "--nominal"]
    kept = [f"{k} = {v:g}" for k, (v, src) in nominals.items() if src == "kept"]
    lines = []
    if derived:
        lines.append("nominal (scaling) values from the parameters: " + ", ".join(derived))
    if given:
        lines.append("nominal (scaling) values from --nominal: " + ", ".join(given))
    if kept:
        lines.append(
            "nominal values that no parameter fixes, kept from the model (set your drive's with --nominal "
            "NAME=VALUE or [variables.NAME] nominal): " + ", ".join(kept)
        )
    return new, lines
