"""TOML model files: read a user's model, write a library model in the same form.

Form (see ``DESIGN.md``)::

    [model]
    name = "series_dc"
    states = ["i_a", "Omega", "T_l"]
    inputs = ["v"]
    [dynamics]
    i_a = "(v - R*i_a - K*i_a*Omega)/L"
    ...
    [outputs]
    i_a = "i_a"
    [parameters]
    R = 0.5                                              # plain value: constraint "real"
    L = { value = 0.01, unit = "H", constraint = "positive", description = "inductance" }

Optional tables: ``[derived]`` (name = expression in parameters), ``[variables.NAME]`` with ``unit``,
``description``, ``nominal`` and ``angle`` for a state or input, and ``[output_units]``.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

from .errors import ModelError
from .expressions import format_expression
from .model import Derived, Model, Parameter, Variable


def load_model(path: str | Path) -> Model:
    """Read a TOML model file; errors name the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ModelError(f"{p}: cannot read the model file ({exc.strerror})") from None
    return model_from_toml(text, source=str(p))


def _line_numbers(text: str) -> dict[tuple[str, str], int]:
    """(table, key) -> 1-based line number of ``key = ...`` in ``text`` (simple tables only)."""
    out: dict[tuple[str, str], int] = {}
    table = ""
    for i, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        m = re.match(r"^\[\s*([A-Za-z0-9_.\-]+)\s*\]", line)
        if m:
            table = m.group(1)
            continue
        m = re.match(r"^([A-Za-z0-9_\-]+)\s*=", line)
        if m:
            out.setdefault((table, m.group(1)), i)
    return out


def model_from_toml(text: str, *, source: str = "<toml>") -> Model:
    """Parse a TOML model file's text into a :class:`Model`.

    Errors name the file, the line and the offending text, e.g.
    ``model.toml:7: [dynamics] i_a: call of '__import__' is not allowed in ...``.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"{source}: not valid TOML: {exc}") from None
    lines = _line_numbers(text)

    def at(table: str, key: str) -> str:
        n = lines.get((table, key))
        return f"{source}:{n}: [{table}] {key}" if n else f"{source}: [{table}] {key}"

    model = _table(data, "model", source)
    name = model.get("name")
    if not isinstance(name, str) or not name:
        raise ModelError(f"{source}: [model] name must be a non-empty string")
    states = _names(model, "states", source, required=True)
    inputs = _names(model, "inputs", source, required=False)
    info = data.get("variables", {})
    if not isinstance(info, dict):
        raise ModelError(f"{source}: [variables] must be a table")
    for key in info:
        if key not in states and key not in inputs:
            raise ModelError(f"{source}: [variables.{key}] names neither a state nor an input")

    def variable(n: str) -> Variable:
        spec = info.get(n, {})
        if not isinstance(spec, dict):
            raise ModelError(f"{source}: [variables.{n}] must be a table")
        unknown = set(spec) - {"unit", "description", "nominal", "angle"}
        if unknown:
            raise ModelError(f"{source}: [variables.{n}] unknown key {sorted(unknown)[0]!r}")
        try:
            return Variable(
                n,
                unit=str(spec.get("unit", "")),
                description=str(spec.get("description", "")),
                nominal=spec.get("nominal", 1.0),
                angle=bool(spec.get("angle", False)),
            )
        except ModelError as exc:
            raise ModelError(f"{source}: [variables.{n}]: {exc}") from None

    dynamics = _table(data, "dynamics", source)
    outputs = _table(data, "outputs", source)
    if not outputs:
        raise ModelError(f"{source}: [outputs] is empty: a model needs at least one measured output")
    params_tab = _table(data, "parameters", source, required=False)
    params: list[Parameter] = []
    for pname, spec in params_tab.items():
        where = at("parameters", pname)
        try:
            if isinstance(spec, dict):
                unknown = set(spec) - {"value", "unit", "description", "constraint"}
                if unknown:
                    raise ModelError(f"unknown key {sorted(unknown)[0]!r}")
                if "value" not in spec:
                    raise ModelError("missing 'value'")
                params.append(
                    Parameter(
                        pname,
                        spec["value"],
                        unit=str(spec.get("unit", "")),
                        description=str(spec.get("description", "")),
                        constraint=str(spec.get("constraint", "real")),
                    )
                )
            else:
                params.append(Parameter(pname, spec, constraint="real"))
        except ModelError as exc:
            msg = str(exc).removeprefix(f"parameter {pname!r}: ")
            raise ModelError(f"{where}: {msg}") from None
    derived_tab = _table(data, "derived", source, required=False)
    out_units = data.get("output_units", {})
    for key in data:
        if key not in {"model", "variables", "dynamics", "outputs", "parameters", "derived", "output_units"}:
            raise ModelError(f"{source}: unknown table [{key}]")
    for key in model:
        if key not in {"name", "states", "inputs", "description", "reference"}:
            raise ModelError(f"{source}: [model] unknown key {key!r}")
    return Model.build(
        name,
        states=[variable(n) for n in states],
        inputs=[variable(n) for n in inputs],
        dynamics={k: _Located(_text(v, at("dynamics", k)), at("dynamics", k)) for k, v in dynamics.items()},
        outputs={k: _Located(_text(v, at("outputs", k)), at("outputs", k)) for k, v in outputs.items()},
        parameters=params,
        derived={k: _Located(_text(v, at("derived", k)), at("derived", k)) for k, v in derived_tab.items()},
        description=str(model.get("description", "")),
        reference=str(model.get("reference", "")),
        output_units={str(k): str(v) for k, v in out_units.items()},
        source=source,
    )


def model_to_toml(model: Model) -> str:
    """Write ``model`` as a TOML model file that :func:`model_from_toml` reads back to an equal model."""
    lines = ["[model]", f"name = {_q(model.name)}"]
    if model.description:
        lines.append(f"description = {_q(model.description)}")
    if model.reference:
        lines.append(f"reference = {_q(model.reference)}")
    lines.append("states = [" + ", ".join(_q(n) for n in model.state_names) + "]")
    lines.append("inputs = [" + ", ".join(_q(n) for n in model.input_names) + "]")
    lines += ["", "[dynamics]"]
    for v, e in zip(model.states, model.dynamics):
        lines.append(f"{v.name} = {_q(format_expression(e))}")
    lines += ["", "[outputs]"]
    for o in model.outputs:
        lines.append(f"{o.name} = {_q(format_expression(o.expr))}")
    units = {o.name: o.unit for o in model.outputs if o.unit}
    if units:
        lines += ["", "[output_units]"] + [f"{k} = {_q(v)}" for k, v in units.items()]
    lines += ["", "[parameters]"]
    for p in model.parameters:
        fields = [f"value = {p.value!r}", f"unit = {_q(p.unit)}", f"constraint = {_q(p.constraint)}"]
        if p.description:
            fields.append(f"description = {_q(p.description)}")
        lines.append(f"{p.name} = {{ {', '.join(fields)} }}")
    if model.derived:
        lines += ["", "[derived]"]
        for d in model.derived:
            lines.append(f"{d.name} = {_q(format_expression(d.expr))}")
    for v in model.states + model.inputs:
        if v != Variable(v.name):
            lines += ["", f"[variables.{v.name}]"]
            lines.append(f"unit = {_q(v.unit)}")
            if v.description:
                lines.append(f"description = {_q(v.description)}")
            lines.append(f"nominal = {v.nominal!r}")
            if v.angle:
                lines.append("angle = true")
    return "\n".join(lines) + "\n"


class _Located(str):
    """An expression text that knows where it stands in the file (for error messages)."""

    where: str

    def __new__(cls, text: str, where: str) -> _Located:
        obj = super().__new__(cls, text)
        obj.where = where
        return obj


def _q(s: str) -> str:
    """A TOML basic string."""
    out = s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{out}"'


def _table(data: dict[str, Any], key: str, source: str, required: bool = True) -> dict[str, Any]:
    if key not in data:
        if required:
            raise ModelError(f"{source}: missing table [{key}]")
        return {}
    tab = data[key]
    if not isinstance(tab, dict):
        raise ModelError(f"{source}: [{key}] must be a table")
    return tab


def _names(model: dict[str, Any], key: str, source: str, required: bool) -> list[str]:
    if key not in model:
        if required:
            raise ModelError(f"{source}: [model] needs {key!r}")
        return []
    val = model[key]
    if not isinstance(val, list) or not all(isinstance(v, str) for v in val):
        raise ModelError(f"{source}: [model] {key} must be a list of names")
    return list(val)


def _text(v: object, where: str) -> str:
    if isinstance(v, bool):
        raise ModelError(f"{where}: expected an expression, got {v!r}")
    if isinstance(v, (int, float)):
        return repr(v)
    if not isinstance(v, str):
        raise ModelError(f"{where}: expected an expression as a string, got {type(v).__name__}")
    return v


__all__ = ["Derived", "load_model", "model_from_toml", "model_to_toml"]
