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

A parameter without a ``constraint`` (a plain value or a table without the key) is ``"real"``: it carries
no sign assumption; ``"nonnegative"`` admits 0 (a friction coefficient), ``"positive"`` does not. Types are
strict: a boolean is ``true``/``false``, a unit or a description a string, a value a finite number. The
limits of :mod:`driveobs.limits` apply (file size, expression size and nesting, exponents, digits, number
of states).

Optional tables: ``[derived]`` (name = expression in parameters), ``[variables.NAME]`` with ``unit``,
``description``, ``nominal`` and ``angle`` for a state or input, ``[output_units]``, and ``[flux]``
(the machine's state roles and rotor-frame flux linkages, see :mod:`driveobs.flux`).
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any

from .errors import DriveObsError, ModelError
from .expressions import RESERVED_NAMES, format_expression
from .limits import MAX_LITERAL_DIGITS, MAX_MODEL_EXPRESSION_TEXT, MAX_MODEL_FILE_BYTES
from .model import CONSTRAINTS, Derived, Model, Parameter, Variable
from .names import check_identifier, check_text

#: the tables a model file may have
TABLES = ("model", "variables", "dynamics", "outputs", "parameters", "derived", "output_units", "flux")
_MODEL_KEYS = ("name", "states", "inputs", "description", "reference")
_VARIABLE_KEYS = ("unit", "description", "nominal", "angle")
#: the keys of a parameter given as a table, ``NAME = { value = ..., ... }`` (also in ``--params`` files)
PARAMETER_KEYS = ("value", "unit", "description", "constraint")


def load_model(path: str | Path) -> Model:
    """Read a TOML model file (UTF-8, at most :data:`~driveobs.limits.MAX_MODEL_FILE_BYTES`); errors name the file."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_MODEL_FILE_BYTES + 1)
    except OSError as exc:
        raise ModelError(f"{p}: cannot read the model file ({exc.strerror or exc})") from None
    if len(raw) > MAX_MODEL_FILE_BYTES:
        raise ModelError(f"{p}: the model file is larger than the limit of {MAX_MODEL_FILE_BYTES:,} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ModelError(
            f"{p}:{line}: the model file is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})"
        ) from None
    return model_from_toml(text.removeprefix("\ufeff"), source=str(p))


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


class _BadFloatError(Exception):
    """Raised by :func:`_parse_float` inside tomllib; turned into a ModelError that names the file and line."""

    def __init__(self, message: str, literal: str) -> None:
        super().__init__(message)
        self.literal = literal


def _parse_float(text: str) -> float:
    """TOML floats: finite, no silent underflow to 0, at most MAX_LITERAL_DIGITS digits."""
    mantissa = text.lower().split("e")[0]
    digits = sum(ch.isdigit() for ch in mantissa)
    if digits > MAX_LITERAL_DIGITS:
        raise _BadFloatError(f"the number {text[:60]!r} has {digits} digits, more than {MAX_LITERAL_DIGITS}", text)
    value = float(text.replace("_", ""))
    if not math.isfinite(value):
        raise _BadFloatError(f"the number {text!r} is not finite (inf and nan are not model values)", text)
    if value == 0.0 and any(ch in "123456789" for ch in mantissa):
        raise _BadFloatError(f"the number {text!r} is too small for a double (it would be 0)", text)
    return value


def _error(exc: DriveObsError) -> ModelError:
    return exc if isinstance(exc, ModelError) else ModelError(str(exc))


def model_from_toml(text: str, *, source: str = "<toml>") -> Model:
    """Parse a TOML model file's text into a :class:`Model`.

    Errors name the file, the line and the offending text, e.g.
    ``model.toml:7: [dynamics] i_a: call of '__import__' is not allowed in ...``. Every name is an ASCII
    identifier (:func:`driveobs.names.check_identifier`), every free text is printable
    (:func:`driveobs.names.check_text`), every value has the TOML type its key needs (a boolean is ``true``
    or ``false``, never ``"no"``; a unit is a string, never a table), and the limits of
    :mod:`driveobs.limits` apply.
    """
    data = _parse_toml(text, source)
    f = _File(source, _line_numbers(text))
    for key in data:
        if key not in TABLES:
            raise ModelError(f"{source}: unknown table [{_key(key)}] (known: {', '.join(TABLES)})")
    model_name, states, inputs, description, reference = _read_model_table(_table(data, "model", source), f)
    info = _table(data, "variables", source, required=False)
    for key in info:
        f.name(key, "variables")
        if key not in states and key not in inputs:
            raise ModelError(f"{source}: [variables.{key}] names neither a state nor an input")
    dynamics = _table(data, "dynamics", source)
    outputs = _table(data, "outputs", source)
    if not outputs:
        raise ModelError(f"{source}: [outputs] is empty: a model needs at least one measured output")
    params_tab = _table(data, "parameters", source, required=False)
    derived_tab = _table(data, "derived", source, required=False)
    out_units = _table(data, "output_units", source, required=False)
    for tab_name, tab in (
        ("dynamics", dynamics),
        ("outputs", outputs),
        ("parameters", params_tab),
        ("derived", derived_tab),
        ("output_units", out_units),
    ):
        for key in tab:
            f.name(key, tab_name)
    for key in out_units:
        if key not in outputs:
            raise ModelError(f"{f.at('output_units', key)}: names no output (outputs: {', '.join(outputs)})")
    units = {k: f.text(v, f.at("output_units", k)) for k, v in out_units.items()}
    params = [_read_parameter(f, pname, spec) for pname, spec in params_tab.items()]
    exprs = _read_expressions(f, {"dynamics": dynamics, "outputs": outputs, "derived": derived_tab})
    return Model.build(
        model_name,
        states=[_read_variable(f, n, info.get(n, {})) for n in states],
        inputs=[_read_variable(f, n, info.get(n, {})) for n in inputs],
        dynamics=exprs["dynamics"],
        outputs=exprs["outputs"],
        parameters=params,
        derived=exprs["derived"],
        description=description,
        reference=reference,
        output_units=units,
        source=source,
        flux=_table(data, "flux", source, required=False) if "flux" in data else None,
    )


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    """The TOML document, with the number checks of :func:`_parse_float`; every refusal names ``source``."""
    if len(text) > MAX_MODEL_FILE_BYTES:
        raise ModelError(f"{source}: the model file is larger than the limit of {MAX_MODEL_FILE_BYTES:,} bytes")
    try:
        return tomllib.loads(text, parse_float=_parse_float)
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"{source}: not valid TOML: {exc}") from None
    except _BadFloatError as exc:
        value = re.compile(rf"=\s*[+-]?{re.escape(exc.literal)}(?![\w.])")
        line = next((i for i, row in enumerate(text.splitlines(), start=1) if value.search(row)), None)
        raise ModelError(f"{source}:{line}: {exc}" if line else f"{source}: {exc}") from None
    except (RecursionError, MemoryError):
        raise ModelError(f"{source}: not valid TOML: nested too deeply") from None
    except ValueError:  # Python's limit of 4,300 digits on converting an integer
        raise ModelError(f"{source}: a number has more than {MAX_LITERAL_DIGITS} digits") from None


class _File:
    """Where a key stands in a model file, and the name and text checks whose messages say so."""

    def __init__(self, source: str, lines: dict[tuple[str, str], int]) -> None:
        self.source = source
        self.lines = lines

    def at(self, table: str, key: str) -> str:
        """``file:line: [table] key`` (without the line if the key is not on a line of its own)."""
        n = self.lines.get((table, key))
        return f"{self.source}:{n}: [{table}] {key}" if n else f"{self.source}: [{table}] {key}"

    def name(self, value: object, table: str, *, key: str | None = None, model_name: bool = False) -> str:
        """A name read in ``[table]``, as a key or as the value of ``key``: validated before any message uses it."""
        n = self.lines.get((table, key if key is not None else value)) if isinstance(value, str) else None
        where = f"{self.source}:{n}: [{table}]" if n else f"{self.source}: [{table}]"
        where = f"{where} {key}" if key is not None else where
        try:
            return check_identifier(value, where, reserved=() if model_name else RESERVED_NAMES)
        except DriveObsError as exc:
            raise _error(exc) from None

    def text(self, value: object, where: str) -> str:
        """A free text (description, unit, reference), printable."""
        try:
            return check_text(value, where)
        except DriveObsError as exc:
            raise _error(exc) from None


def _read_model_table(model: dict[str, Any], f: _File) -> tuple[str, list[str], list[str], str, str]:
    """The ``[model]`` table: name, states, inputs, description, reference."""
    source = f.source
    for key in model:
        if key not in _MODEL_KEYS:
            raise ModelError(f"{source}: [model] unknown key {_key(key)} (known: {', '.join(_MODEL_KEYS)})")
    if "name" not in model:
        raise ModelError(f"{source}: [model] needs a name")
    model_name = f.name(model["name"], "model", key="name", model_name=True)
    states = [f.name(n, "model", key="states") for n in _names(model, "states", source, required=True)]
    if not states:
        raise ModelError(f"{source}: [model] states is empty: a model needs at least one state")
    inputs = [f.name(n, "model", key="inputs") for n in _names(model, "inputs", source, required=False)]
    description = f.text(model.get("description", ""), f.at("model", "description"))
    reference = f.text(model.get("reference", ""), f.at("model", "reference"))
    return model_name, states, inputs, description, reference


def _read_variable(f: _File, n: str, spec: object) -> Variable:
    """State or input ``n`` with its ``[variables.n]`` table (empty if the file has none)."""
    tab = f"variables.{n}"
    if not isinstance(spec, dict):
        raise ModelError(f"{f.source}: [{tab}] must be a table")
    for key in spec:
        if key not in _VARIABLE_KEYS:
            raise ModelError(f"{f.source}: [{tab}] unknown key {_key(key)} (known: {', '.join(_VARIABLE_KEYS)})")
    angle = spec.get("angle", False)
    if not isinstance(angle, bool):
        raise ModelError(f"{f.at(tab, 'angle')}: must be true or false (a TOML boolean), got {_shown(angle)}")
    try:
        return Variable(
            n,
            unit=f.text(spec.get("unit", ""), f.at(tab, "unit")),
            description=f.text(spec.get("description", ""), f.at(tab, "description")),
            nominal=spec.get("nominal", 1.0),
            angle=angle,
        )
    except ModelError as exc:
        msg = str(exc).removeprefix(f"variable {n!r}: ")
        raise ModelError(f"{f.at(tab, 'nominal')}: {msg}") from None


def _read_parameter(f: _File, pname: str, spec: Any) -> Parameter:
    """``[parameters] pname = value`` (constraint ``"real"``) or ``pname = { value = ..., ... }``."""
    try:
        if not isinstance(spec, dict):
            return Parameter(pname, spec, constraint="real")
        for key in spec:
            if key not in PARAMETER_KEYS:
                raise ModelError(f"unknown key {_key(key)} (known: {', '.join(PARAMETER_KEYS)})")
        if "value" not in spec:
            raise ModelError("missing 'value'")
        constraint = spec.get("constraint", "real")
        if not isinstance(constraint, str) or constraint not in CONSTRAINTS:
            raise ModelError(f"constraint must be one of {', '.join(CONSTRAINTS)}, got {_shown(constraint)}")
        return Parameter(
            pname,
            spec["value"],
            unit=f.text(spec.get("unit", ""), "unit"),
            description=f.text(spec.get("description", ""), "description"),
            constraint=constraint,
        )
    except ModelError as exc:
        msg = str(exc).removeprefix(f"parameter {pname!r}: ")
        raise ModelError(f"{f.at('parameters', pname)}: {msg}") from None


def _read_expressions(f: _File, tables: dict[str, dict[str, Any]]) -> dict[str, dict[str, _Located]]:
    """The expression texts of ``tables`` (by table name), located, within the total size limit."""
    exprs = {
        tab_name: {k: _Located(_text(v, f.at(tab_name, k)), f.at(tab_name, k)) for k, v in tab.items()}
        for tab_name, tab in tables.items()
    }
    total = sum(len(e) for tab in exprs.values() for e in tab.values())
    if total > MAX_MODEL_EXPRESSION_TEXT:
        raise ModelError(
            f"{f.source}: the expressions have {total:,} characters together, more than the limit of "
            f"{MAX_MODEL_EXPRESSION_TEXT:,}"
        )
    return exprs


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
    if model.flux is not None:
        tab = model.flux.to_table()
        lines += ["", "[flux]"]
        for k, val in tab.items():
            if isinstance(val, list):
                lines.append(f"{k} = [" + ", ".join(_q(x) for x in val) + "]")
            elif isinstance(val, str):
                lines.append(f"{k} = {_q(val)}")
        for k, val in tab.items():
            if isinstance(val, dict):
                lines += ["", f"[flux.{k}]"] + [f"{n} = {_q(e)}" for n, e in val.items()]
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


def _names(model: dict[str, Any], key: str, source: str, required: bool) -> list[object]:
    if key not in model:
        if required:
            raise ModelError(f"{source}: [model] needs {key!r}")
        return []
    val = model[key]
    if not isinstance(val, list):
        raise ModelError(f"{source}: [model] {key} must be a list of names, got {type(val).__name__}")
    return list(val)


def _key(key: object) -> str:
    """A TOML key for a message: a plain key as it is, anything else as a shortened repr."""
    if isinstance(key, str) and re.fullmatch(r"[A-Za-z0-9_\-]{1,64}", key):
        return key
    return _shown(key)


def _shown(value: object) -> str:
    """A value for a message: a shortened repr (control characters escaped)."""
    shown = repr(value)
    return shown if len(shown) <= 80 else shown[:77] + "..."


def _text(v: object, where: str) -> str:
    if isinstance(v, bool):
        raise ModelError(f"{where}: expected an expression, got {v!r}")
    if isinstance(v, int):
        if v.bit_length() > 4 * MAX_LITERAL_DIGITS:
            raise ModelError(f"{where}: the integer has more than {MAX_LITERAL_DIGITS} digits")
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if not isinstance(v, str):
        raise ModelError(f"{where}: expected an expression as a string, got {type(v).__name__} {_shown(v)}")
    return v


__all__ = ["PARAMETER_KEYS", "Derived", "load_model", "model_from_toml", "model_to_toml"]
