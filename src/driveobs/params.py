"""A user's parameter values: ``--param NAME=VALUE`` and ``--params FILE.toml`` of the command line.

The values of a model's parameters come from, in increasing precedence,

1. the model itself: the library's values (the paper's appendix) or the model file's ``[parameters]``;
2. ``--params FILE.toml`` (repeatable, later files win): a ``[parameters]`` table in the form of model
   files, ``NAME = value`` or ``NAME = { value = ..., unit = "...", description = "..." }``; a ``unit``
   given must be the model's unit of that parameter (no conversion is guessed);
3. ``--param NAME=VALUE`` (repeatable; one name at most once).

Every name must be a parameter of the model (the message lists the model's parameters) and every value
must meet the parameter's constraint (positive, non-negative, ...); both are checked before anything runs.
:func:`parameter_record` lists every value used with its unit and its source, for ``summary.json``.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ModelError, ParameterError
from .model import CONSTRAINTS, Model
from .modelfile import PARAMETER_KEYS
from .names import check_identifier
from .points import parse_assignment
from .tomltable import read_toml

__all__ = [
    "LIBRARY_SOURCE",
    "ParameterError",
    "ParameterValues",
    "add_parameter_arguments",
    "apply_parameters",
    "base_source",
    "given_parameters",
    "library_note",
    "parameter_record",
    "read_parameter_options",
    "unused_names",
]

#: the source of a library machine's own values
LIBRARY_SOURCE = "library"
#: the source of a model file's own values
MODEL_FILE_SOURCE = "model file"

_MAX_PARAMS_FILE = 1 << 20  # bytes: a parameter file is a short table


@dataclass(frozen=True)
class ParameterValues:
    """Values given by the user: name -> (value, source, unit or ``""``), in the order given."""

    values: tuple[tuple[str, float, str, str], ...] = ()

    def __bool__(self) -> bool:
        return bool(self.values)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(v[0] for v in self.values)

    def as_dict(self) -> dict[str, float]:
        return {name: value for name, value, _, _ in self.values}

    def sources(self) -> dict[str, str]:
        return {name: source for name, _, source, _ in self.values}

    def files(self) -> dict[str, str]:
        """The ``--params`` files the values come from, as inputs for :func:`driveobs.outdir.check_output_folder`."""
        paths = sorted({src.removeprefix("--params ") for _, _, src, _ in self.values if src.startswith("--params ")})
        return {f"the parameter file {p}": p for p in paths}


def add_parameter_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--param NAME=VALUE`` and ``--params FILE.toml`` to a sub-command."""
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a parameter value of the model, SI units (repeatable; wins over --params)",
    )
    parser.add_argument(
        "--params",
        action="append",
        default=[],
        metavar="FILE.toml",
        help="a [parameters] table as in model files: NAME = value or NAME = { value = ..., "
        'unit = "..." } (repeatable)',
    )


def given_parameters(args: argparse.Namespace) -> ParameterValues:
    """The values given through the options of :func:`add_parameter_arguments` (``--params`` files, then
    ``--param`` items; none for a command without them)."""
    return read_parameter_options(getattr(args, "param", ()), getattr(args, "params", ()))


def base_source(model_file: str | os.PathLike[str] | None) -> str:
    """Where the values the user did not give come from: :data:`MODEL_FILE_SOURCE` with a model file, else
    :data:`LIBRARY_SOURCE` (for :func:`parameter_record`)."""
    return MODEL_FILE_SOURCE if model_file else LIBRARY_SOURCE


def _described(value: Any) -> str:
    """A wrong value in a message: ``bool True``, ``date 1979-05-27`` (its Python type and its repr)."""
    return f"{type(value).__name__} {value!r}"[:200]


def _read_file(path: str) -> list[tuple[str, float, str, str]]:
    """The ``[parameters]`` table of a ``--params`` file: errors name the file, the table, the key and its line."""
    top = read_toml(path, "parameter file", ParameterError, max_bytes=_MAX_PARAMS_FILE, describe=_described)
    for key in top:
        if key != "parameters":
            raise top.child_error(key, "unknown table (a parameter file holds a [parameters] table)")
    if not isinstance(top.raw("parameters", None), dict):
        raise top.error(None, "no [parameters] table")
    table = top.table("parameters")
    source = f"--params {Path(path)}"
    out = []
    for name in table:
        table.checked(name, name, check_identifier, "name")
        spec = table.raw(name)
        if not isinstance(spec, dict):
            out.append((name, table.value_number(name, spec), source, ""))
            continue
        entry = table.subtable(name, spec)
        unknown = [k for k in entry if k not in PARAMETER_KEYS]
        if unknown:
            raise entry.error(unknown[0], f"unknown key {unknown[0]!r} (allowed: {', '.join(PARAMETER_KEYS)})")
        value = entry.number("value")
        unit = entry.string("unit", "")
        entry.string("description", "")
        entry.string("constraint", "", choices=CONSTRAINTS)
        out.append((name, value, source, unit))
    return out


def _read_option(item: str) -> tuple[str, float, str, str]:
    name, value = parse_assignment(item, option="--param", error=ParameterError)
    check_identifier(name, f"--param {item!r}")
    return name, value, "--param", ""


def read_parameter_options(params: Sequence[str] | None = (), files: Sequence[str] | None = ()) -> ParameterValues:
    """Read ``--params`` files then ``--param`` items (later wins; one ``--param`` name at most once)."""
    merged: dict[str, tuple[str, float, str, str]] = {}
    for path in files or ():
        for entry in _read_file(path):
            merged[entry[0]] = entry
    seen: set[str] = set()
    for item in params or ():
        entry = _read_option(item)
        if entry[0] in seen:
            raise ParameterError(f"--param: {entry[0]!r} is given twice")
        seen.add(entry[0])
        merged[entry[0]] = entry
    return ParameterValues(tuple(merged.values()))


def _check_known(model: Model, given: ParameterValues) -> None:
    known = model.parameter_names
    for name, _, source, unit in given.values:
        if name not in known:
            raise ParameterError(
                f"{source}: {name!r} is not a parameter of the model {model.name!r} (its parameters: "
                f"{', '.join(known) or 'none'})"
            )
        want = model.parameter(name).unit
        if unit and unit != want:
            raise ParameterError(
                f"{source}: {name} is given in {unit!r}, but the model {model.name!r} has it in "
                f"{want!r}: give the value in {want!r}"
            )


def apply_parameters(model: Model, given: ParameterValues, *, require_all: bool = True) -> Model:
    """``model`` with the user's values (checked: known names, units, constraints).

    ``require_all`` (the default) refuses a name the model does not have; with ``False`` such names are
    skipped (a scenario applies the same values to each of its models; the caller checks that every name is
    used by one of them).
    """
    if not given:
        return model
    if require_all:
        _check_known(model, given)
    else:
        given = ParameterValues(tuple(v for v in given.values if v[0] in model.parameter_names))
        _check_known(model, given)
    values = given.as_dict()
    try:
        return model.with_parameters(**values)
    except ModelError as exc:
        sources = given.sources()
        name = next((n for n in values if f"{n!r}" in str(exc)), None)
        where = f"{sources[name]} {name}={values[name]!r}" if name else "--param/--params"
        raise ParameterError(f"{where}: {exc} (model {model.name!r})") from None


def parameter_record(
    model: Model, given: ParameterValues, *, base: str, base_file: str | os.PathLike[str] | None = None
) -> list[dict[str, Any]]:
    """Every parameter value of ``model`` with its unit and its source, for a summary.

    ``base`` is the source of the values the user did not give (:data:`LIBRARY_SOURCE` or
    :data:`MODEL_FILE_SOURCE`); ``base_file`` the model file, if any.
    """
    sources = given.sources()
    out = []
    for p in model.parameters:
        row: dict[str, Any] = {"name": p.name, "value": p.value, "unit": p.unit}
        src = sources.get(p.name)
        if src is None:
            row["source"] = base
            if base_file is not None:
                row["file"] = str(base_file)
        elif src.startswith("--params "):
            row["source"], row["file"] = "--params", src.removeprefix("--params ")
        else:
            row["source"] = src
        out.append(row)
    return out


def unused_names(given: ParameterValues, models: Iterable[Model]) -> list[str]:
    """The names of ``given`` that none of ``models`` has."""
    have: set[str] = set()
    for m in models:
        have.update(m.parameter_names)
    return [n for n in given.names if n not in have]


def library_note(model: Model, given: ParameterValues) -> str | None:
    """The sentence saying that the library's values are used, or ``None`` if the user gave every one."""
    missing = [p.name for p in model.parameters if p.name not in set(given.names)]
    if not missing:
        return None
    ref = f" ({model.reference})" if model.reference else ""
    n = len(missing)
    what = "every parameter" if n == len(model.parameters) else f"{n} parameters ({', '.join(missing)})"
    return (
        f"the library's values of {what} of {model.name!r} are used{ref}, i.e. the paper's appendix machine: "
        "give your machine's with --param NAME=VALUE or --params FILE.toml"
    )
