"""The symbolic state-space model ``dx/dt = f(x, u)``, ``y = h(x)`` that everything else is derived from.

A :class:`Model` is immutable. It is validated when it is built: every free symbol of ``f`` and ``h`` must
be a declared state, input, parameter or derived quantity; every state has exactly one dynamics row;
names are unique; parameter values are numbers that meet their constraint.

Symbols carry sympy assumptions: states and inputs are real, parameters follow their constraint
(``positive`` parameters are positive symbols). Expressions handed to a model may be built with plain
``sympy.Symbol`` objects of the same names; they are mapped to the model's canonical symbols.

A model knows no file format: the TOML model file is read and written by :mod:`driveobs.modelfile`
(:func:`~driveobs.modelfile.load_model`, :func:`~driveobs.modelfile.model_from_toml`,
:func:`~driveobs.modelfile.model_to_toml`), which depends on this module and not the other way round.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Literal, Union

import numpy as np
import sympy as sp

from .errors import DriveObsError, ModelError
from .flux import MachineRoles
from .limits import MAX_DERIVED, MAX_INPUTS, MAX_MODEL_NODES, MAX_OUTPUTS, MAX_PARAMETERS, MAX_STATES
from .names import MAX_NAME_LENGTH, check_identifier, check_text

__all__ = [
    "CONSTRAINTS",
    "Constraint",
    "Derived",
    "ExprLike",
    "Model",
    "Output",
    "Parameter",
    "Variable",
    "make_symbol",
    "measuring_output",
    "symbols",
]

Constraint = Literal["real", "positive", "nonnegative", "nonzero"]
CONSTRAINTS: tuple[str, ...] = ("real", "positive", "nonnegative", "nonzero")
ExprLike = Union[sp.Expr, str, float, int]


def make_symbol(name: str, constraint: str = "real") -> sp.Symbol:
    """The canonical symbol for a name: real, plus the sign assumption of ``constraint``."""
    if constraint == "positive":
        return sp.Symbol(name, positive=True)
    if constraint == "nonnegative":
        return sp.Symbol(name, nonnegative=True, real=True)
    if constraint == "nonzero":
        return sp.Symbol(name, nonzero=True, real=True)
    return sp.Symbol(name, real=True)


def symbols(names: str, constraint: str = "real") -> tuple[sp.Symbol, ...]:
    """Canonical symbols for a space-separated list of names (states and inputs are ``real``)."""
    return tuple(make_symbol(n, constraint) for n in names.split())


@dataclass(frozen=True)
class Parameter:
    """A model parameter with its value in SI units.

    Attributes
    ----------
    name
        Symbol name, e.g. ``"R_s"``.
    value
        Value in SI units.
    unit
        SI unit, e.g. ``"ohm"``, ``"H"``, ``"kg m^2"``.
    description
        What the parameter is.
    constraint
        ``"positive"``, ``"nonnegative"``, ``"nonzero"`` or ``"real"``; the value must meet it and the
        symbol carries it as a sympy assumption.
    """

    name: str
    value: float
    unit: str = ""
    description: str = ""
    constraint: str = "positive"

    def __post_init__(self) -> None:
        if not isinstance(self.constraint, str) or self.constraint not in CONSTRAINTS:
            raise ModelError(
                f"parameter {self.name!r}: unknown constraint {self.constraint!r} (one of {', '.join(CONSTRAINTS)})"
            )
        value = self.value
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ModelError(
                f"parameter {self.name!r}: value must be a number, got {type(value).__name__} {_shown(value)}"
            )
        value = _to_float(value, f"parameter {self.name!r}: value")
        if not math.isfinite(value):
            raise ModelError(f"parameter {self.name!r}: value must be finite, got {value!r}")
        ok = {
            "real": True,
            "positive": value > 0,
            "nonnegative": value >= 0,
            "nonzero": value != 0,
        }[self.constraint]
        if not ok:
            raise ModelError(f"parameter {self.name!r}: value {value!r} is not {self.constraint}")
        object.__setattr__(self, "value", value)

    @property
    def symbol(self) -> sp.Symbol:
        return make_symbol(self.name, self.constraint)


@dataclass(frozen=True)
class Variable:
    """A state or an input.

    Attributes
    ----------
    name
        Symbol name, e.g. ``"i_sa"``.
    unit
        SI unit.
    description
        What it is.
    nominal
        A typical magnitude in SI units, used to scale numeric observability measures.
    angle
        True for angles, which are wrapped to (-pi, pi] when compared.
    """

    name: str
    unit: str = ""
    description: str = ""
    nominal: float = 1.0
    angle: bool = False

    def __post_init__(self) -> None:
        nominal = self.nominal
        if isinstance(nominal, bool) or not isinstance(nominal, (int, float, np.floating, np.integer)):
            raise ModelError(
                f"variable {self.name!r}: nominal value must be a positive number, got "
                f"{type(nominal).__name__} {_shown(nominal)}"
            )
        value = _to_float(nominal, f"variable {self.name!r}: nominal value")
        if not (math.isfinite(value) and value > 0):
            raise ModelError(f"variable {self.name!r}: nominal value must be a finite positive number, got {value!r}")
        if not isinstance(self.angle, (bool, np.bool_)):
            raise ModelError(f"variable {self.name!r}: angle must be true or false, got {_shown(self.angle)}")
        object.__setattr__(self, "nominal", value)
        object.__setattr__(self, "angle", bool(self.angle))

    @property
    def symbol(self) -> sp.Symbol:
        return make_symbol(self.name, "real")


@dataclass(frozen=True)
class Output:
    """A measured output ``y_k = h_k(x)``."""

    name: str
    expr: sp.Expr
    unit: str = ""


@dataclass(frozen=True)
class Derived:
    """A named quantity defined from parameters (e.g. ``L_sigma = sigma*L_s``).

    Derived symbols may appear in ``f`` and ``h``; they are constants for the analysis (kept as atoms, so
    results read as in the paper) and are expanded before any numeric evaluation.
    """

    name: str
    expr: sp.Expr
    description: str = ""

    @property
    def symbol(self) -> sp.Symbol:
        return make_symbol(self.name, _derived_constraint(self.expr))


def _derived_constraint(expr: sp.Expr) -> str:
    if expr.is_positive:
        return "positive"
    if expr.is_nonnegative:
        return "nonnegative"
    if expr.is_nonzero:
        return "nonzero"
    return "real"


def _check_names(source: str, groups: Sequence[tuple[str, Sequence[str]]], outputs: Sequence[str]) -> None:
    """Every name is a symbol name; states, inputs, parameters and derived quantities (``groups``, by kind)
    share one namespace, outputs have their own."""
    for kind, group in (*groups, ("output", outputs)):
        for nm in group:
            _symbol_name(nm, f"{source}: {kind}")
    seen: dict[str, str] = {}
    for kind, group in groups:
        for nm in group:
            if nm in seen:
                raise ModelError(f"{source}: duplicate name {nm!r} (a {seen[nm]} and a {kind})")
            seen[nm] = kind


def _check_dynamics_keys(source: str, dynamics: Mapping[str, object], state_names: Sequence[str]) -> None:
    """``dynamics`` has exactly one entry per state."""
    missing = [n for n in state_names if n not in dynamics]
    if missing:
        raise ModelError(f"{source}: state {missing[0]!r} has no dynamics (d{missing[0]}/dt)")
    extra = [n for n in dynamics if n not in state_names]
    if extra:
        raise ModelError(f"{source}: dynamics given for {extra[0]!r}, which is not a state")


@dataclass(frozen=True)
class Model:
    """An input-affine or general nonlinear state-space model ``dx/dt = f(x, u)``, ``y = h(x)``.

    Build it with :meth:`Model.build`; the fields hold canonical sympy symbols and expressions.
    """

    name: str
    states: tuple[Variable, ...]
    inputs: tuple[Variable, ...]
    dynamics: tuple[sp.Expr, ...]
    outputs: tuple[Output, ...]
    parameters: tuple[Parameter, ...]
    derived: tuple[Derived, ...] = ()
    description: str = ""
    reference: str = field(default="", compare=False)
    #: the roles of the states and the flux linkages (``[flux]`` table, :mod:`driveobs.flux`), or None
    flux: MachineRoles | None = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(
        cls,
        name: str,
        *,
        states: Sequence[Variable | str],
        inputs: Sequence[Variable | str] = (),
        dynamics: Mapping[str, ExprLike],
        outputs: Mapping[str, ExprLike] | Sequence[str],
        parameters: Sequence[Parameter],
        derived: Mapping[str, ExprLike] | Sequence[Derived] = (),
        description: str = "",
        reference: str = "",
        output_units: Mapping[str, str] | None = None,
        source: str = "<model>",
        flux: MachineRoles | Mapping[str, object] | None = None,
    ) -> Model:
        """Build and validate a model.

        Parameters
        ----------
        name
            Model name, e.g. ``"series_dc"``.
        states, inputs
            Variables (or bare names) in order.
        dynamics
            ``d(state)/dt`` for each state name, as sympy expressions or as text (parsed safely).
        outputs
            Output expressions by output name, or a list of state names that are measured directly.
        parameters
            Parameters with values.
        derived
            Quantities defined from parameters, by name.
        source
            Where the model comes from, used in error messages (e.g. the file name).
        flux
            The machine's roles and flux linkages (:mod:`driveobs.flux`), a built declaration or a
            ``[flux]`` table; None if the model declares none.
        """
        _check_model_name(name, source)
        st = tuple(v if isinstance(v, Variable) else Variable(_symbol_name(v, f"{source}: state")) for v in states)
        ins = tuple(v if isinstance(v, Variable) else Variable(_symbol_name(v, f"{source}: input")) for v in inputs)
        state_names = [v.name for v in st]
        der_names = list(derived) if isinstance(derived, Mapping) else [d.name for d in derived]
        out_names = list(outputs)
        _check_counts(source, len(st), len(ins), len(out_names), len(parameters), len(der_names))
        _check_names(
            source,
            (
                ("state", state_names),
                ("input", [v.name for v in ins]),
                ("parameter", [p.name for p in parameters]),
                ("derived quantity", der_names),
            ),
            out_names,
        )
        if isinstance(dynamics, Mapping):
            _check_dynamics_keys(source, dynamics, state_names)
        der_items = list(derived.items()) if isinstance(derived, Mapping) else [(d.name, d.expr) for d in derived]
        der_desc = {} if isinstance(derived, Mapping) else {d.name: d.description for d in derived}
        out_items: list[tuple[str, ExprLike]] = (
            list(outputs.items()) if isinstance(outputs, Mapping) else [(n, n) for n in outputs]
        )

        table = _SymbolTable(st, ins, parameters, source)
        der: list[Derived] = []
        for dname, dexpr in der_items:
            expr = table.convert(dexpr, f"{source}: derived {dname!r}", allow_states=False)
            d = Derived(dname, expr, der_desc.get(dname, ""))
            table.add_derived(d)
            der.append(d)
        dyn = tuple(table.convert(dynamics[n], f"{source}: dynamics of {n!r}") for n in state_names)
        units = dict(output_units or {})
        state_units = {v.name: v.unit for v in st}
        outs = tuple(
            Output(
                oname,
                table.convert(oexpr, f"{source}: output {oname!r}", allow_inputs=False),
                units.get(oname, state_units.get(str(oexpr), "")),
            )
            for oname, oexpr in out_items
        )
        roles = None
        if flux is not None:
            from .flux import roles_from_spec

            roles = roles_from_spec(flux, table.states, table.others, source)
        try:
            return cls(name, st, ins, dyn, outs, tuple(parameters), tuple(der), description, reference, roles)
        except ModelError as exc:  # the checks of __post_init__, located in the file
            raise ModelError(f"{source}: {str(exc).removeprefix(f'model {name!r}: ')}") from None

    def __post_init__(self) -> None:
        _check_model_name(self.name, "model")
        source = f"model {self.name!r}"
        _check_counts(
            source, len(self.states), len(self.inputs), len(self.outputs), len(self.parameters), len(self.derived)
        )
        for where, text in (("description", self.description), ("reference", self.reference)):
            _text(text, f"{source}: {where}")
        for v in self.states + self.inputs:
            _text(v.unit, f"{source}: unit of {v.name!r}")
            _text(v.description, f"{source}: description of {v.name!r}")
        for p in self.parameters:
            _text(p.unit, f"{source}: unit of {p.name!r}")
            _text(p.description, f"{source}: description of {p.name!r}")
        for o in self.outputs:
            _symbol_name(o.name, f"{source}: output")
            _text(o.unit, f"{source}: unit of {o.name!r}")
        for d in self.derived:
            _text(d.description, f"{source}: description of {d.name!r}")
        if len(self.dynamics) != len(self.states):
            raise ModelError(f"{source}: {len(self.states)} states but {len(self.dynamics)} dynamics rows")
        if not self.outputs:
            raise ModelError(f"{source}: a model needs at least one output")
        names: dict[str, str] = {}
        for kind, items in (
            ("state", [v.name for v in self.states]),
            ("input", [v.name for v in self.inputs]),
            ("parameter", [p.name for p in self.parameters]),
            ("derived quantity", [d.name for d in self.derived]),
        ):
            for n in items:
                _symbol_name(n, f"{source}: {kind}")
                if n in names:
                    raise ModelError(f"{source}: duplicate name {n!r} (a {names[n]} and a {kind})")
                names[n] = kind
        out_names = [o.name for o in self.outputs]
        dup = {n for n in out_names if out_names.count(n) > 1}
        if dup:
            raise ModelError(f"{source}: duplicate output name {sorted(dup)[0]!r}")
        table = _SymbolTable(self.states, self.inputs, self.parameters, source)
        for d in self.derived:
            table.check(d.expr, f"{source}: derived {d.name!r}", allow_states=False)
            table.add_derived(d)
        for v, e in zip(self.states, self.dynamics):
            table.check(e, f"{source}: dynamics of {v.name!r}")
        for o in self.outputs:
            table.check(o.expr, f"{source}: output {o.name!r}", allow_inputs=False)
        from .expressions import check_expression

        budget = MAX_MODEL_NODES
        for where, e in (
            *((f"derived {d.name!r}", d.expr) for d in self.derived),
            *((f"dynamics of {v.name!r}", e) for v, e in zip(self.states, self.dynamics)),
            *((f"output {o.name!r}", o.expr) for o in self.outputs),
        ):
            budget -= check_expression(e, f"{source}: {where}", max_nodes=budget)
        _check_expansion(self, source)
        if self.flux is not None:
            from .flux import check_roles

            check_roles(self.flux, table.states, table.others, source)

    # ------------------------------------------------------------------ symbols
    @cached_property
    def x(self) -> sp.Matrix:
        """State vector (column)."""
        return sp.Matrix([v.symbol for v in self.states])

    @cached_property
    def u(self) -> sp.Matrix:
        """Input vector (column)."""
        return sp.Matrix([v.symbol for v in self.inputs])

    @cached_property
    def f(self) -> sp.Matrix:
        """Vector field ``f(x, u)`` (column)."""
        return sp.Matrix(list(self.dynamics))

    @cached_property
    def h(self) -> sp.Matrix:
        """Output map ``h(x)`` (column)."""
        return sp.Matrix([o.expr for o in self.outputs])

    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.outputs)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @cached_property
    def symbol_map(self) -> dict[str, sp.Symbol]:
        """Every declared name mapped to its canonical symbol."""
        out: dict[str, sp.Symbol] = {}
        for v in self.states + self.inputs:
            out[v.name] = v.symbol
        for p in self.parameters:
            out[p.name] = p.symbol
        for d in self.derived:
            out[d.name] = d.symbol
        return out

    def sym(self, name: str) -> sp.Symbol:
        """The model's symbol called ``name``."""
        try:
            return self.symbol_map[name]
        except KeyError:
            raise ModelError(f"model {self.name!r} has no symbol {name!r}") from None

    def syms(self, names: str) -> tuple[sp.Symbol, ...]:
        """The model's symbols for a space-separated list of names."""
        return tuple(self.sym(n) for n in names.split())

    def parameter(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise ModelError(f"model {self.name!r} has no parameter {name!r}")

    @property
    def parameter_values(self) -> dict[str, float]:
        return {p.name: p.value for p in self.parameters}

    def parameter_array(self) -> np.ndarray:
        """Parameter values in declaration order (the array argument of compiled kernels)."""
        return np.array([p.value for p in self.parameters], dtype=float)

    @cached_property
    def derived_substitution(self) -> dict[sp.Symbol, sp.Expr]:
        """Derived symbols mapped to their expressions in parameters only."""
        sub: dict[sp.Symbol, sp.Expr] = {}
        for d in self.derived:
            sub[d.symbol] = d.expr.xreplace(sub)
        return sub

    def expand(self, expr: sp.Expr | sp.Matrix) -> sp.Expr | sp.Matrix:
        """Replace derived symbols in ``expr`` by their definitions in parameters."""
        sub = self.derived_substitution
        return expr.xreplace(sub) if sub else expr

    def numeric_substitution(self) -> dict[sp.Symbol, sp.Expr]:
        """Parameters and derived quantities mapped to their exact (rational) values."""
        vals: dict[sp.Symbol, sp.Expr] = {p.symbol: sp.Rational(repr(p.value)) for p in self.parameters}
        for d in self.derived:
            vals[d.symbol] = d.expr.xreplace(vals)
        return vals

    # ------------------------------------------------------------------ variants
    def with_parameters(self, **values: float) -> Model:
        """A copy with some parameter values changed (validated against their constraints)."""
        known = set(self.parameter_names)
        for k in values:
            if k not in known:
                raise ModelError(f"model {self.name!r} has no parameter {k!r}")
        params = tuple(replace(p, value=values[p.name]) if p.name in values else p for p in self.parameters)
        return replace(self, parameters=params)

    def with_outputs(
        self,
        outputs: Mapping[str, ExprLike] | Sequence[str],
        *,
        replace_all: bool = False,
        name: str | None = None,
    ) -> Model:
        """A copy with outputs added (or, with ``replace_all``, replaced).

        ``model.with_outputs(["omega"])`` adds the speed as a measured output.
        """
        items = list(outputs.items()) if isinstance(outputs, Mapping) else [(n, n) for n in outputs]
        table = _SymbolTable(self.states, self.inputs, self.parameters, f"model {self.name!r}")
        for d in self.derived:
            table.add_derived(d)
        units = {v.name: v.unit for v in self.states}
        new = tuple(
            Output(o, table.convert(e, f"model {self.name!r}: output {o!r}", allow_inputs=False), units.get(str(e), ""))
            for o, e in items
        )
        keep = () if replace_all else tuple(o for o in self.outputs if o.name not in {n for n, _ in items})
        return replace(self, name=name or self.name, outputs=keep + new)

    def substitute(self, mapping: Mapping[str, ExprLike], *, name: str | None = None) -> Model:
        """A copy with parameters, derived quantities or inputs replaced by expressions or values.

        Replaced parameters and inputs disappear from the model; e.g. ``wrsm.substitute({"L_2": 0})``
        makes the stator non-salient.
        """
        table = _SymbolTable(self.states, self.inputs, self.parameters, f"model {self.name!r}")
        for d in self.derived:
            table.add_derived(d)
        sub: dict[sp.Symbol, sp.Expr] = {}
        for k, v in mapping.items():
            s = self.sym(k)
            if k in self.state_names:
                raise ModelError(f"model {self.name!r}: cannot substitute the state {k!r}")
            sub[s] = table.convert(v, f"model {self.name!r}: substitution of {k!r}")
        gone = {str(s) for s in sub}
        der = tuple(replace(d, expr=d.expr.xreplace(sub)) for d in self.derived if d.name not in gone)
        full_sub = dict(sub)
        return Model(
            name=name or self.name,
            states=self.states,
            inputs=tuple(v for v in self.inputs if v.name not in gone),
            dynamics=tuple(sp.sympify(e.xreplace(full_sub)) for e in self.dynamics),
            outputs=tuple(replace(o, expr=o.expr.xreplace(full_sub)) for o in self.outputs),
            parameters=tuple(p for p in self.parameters if p.name not in gone),
            derived=der,
            description=self.description,
            reference=self.reference,
            flux=self.flux.substitute(full_sub) if self.flux is not None else None,
        )

    def expand_derived(self) -> Model:
        """A copy in which derived quantities are replaced by their definitions."""
        sub = self.derived_substitution
        return replace(
            self,
            dynamics=tuple(e.xreplace(sub) for e in self.dynamics),
            outputs=tuple(replace(o, expr=o.expr.xreplace(sub)) for o in self.outputs),
            derived=(),
            flux=self.flux.substitute(sub) if self.flux is not None else None,
        )

    def augment_parameters(self, names: Iterable[str] | None = None) -> Model:
        """A copy in which the named parameters (default: all) are constant states ``dp/dt = 0``.

        Used to study identifiability; derived quantities are expanded first.
        """
        base = self.expand_derived()
        chosen = list(base.parameter_names if names is None else names)
        for n in chosen:
            base.parameter(n)
        new_states = base.states + tuple(
            Variable(p.name, p.unit, p.description, nominal=abs(p.value) or 1.0)
            for p in base.parameters
            if p.name in chosen
        )
        sub = {base.parameter(n).symbol: make_symbol(n, "real") for n in chosen}
        return Model(
            name=f"{self.name[: MAX_NAME_LENGTH - 7]}_params",
            states=new_states,
            inputs=base.inputs,
            dynamics=tuple(e.xreplace(sub) for e in base.dynamics) + tuple(sp.Integer(0) for _ in chosen),
            outputs=tuple(replace(o, expr=o.expr.xreplace(sub)) for o in base.outputs),
            parameters=tuple(p for p in base.parameters if p.name not in chosen),
            description=self.description,
        )


def measuring_output(model: Model, state: str) -> str | None:
    """The output of ``model`` that measures the state ``state`` directly (``h_j = state``), or ``None``."""
    sym = model.sym(state)
    return next((o.name for o in model.outputs if o.expr == sym), None)


def _shown(value: object) -> str:
    shown = repr(value)
    return shown if len(shown) <= 80 else shown[:77] + "..."


def _to_float(value: float | int | np.floating | np.integer, where: str) -> float:
    """``float(value)``; a Python integer beyond the range of a double is refused (it would overflow)."""
    try:
        return float(value)
    except OverflowError:
        digits = len(str(abs(int(value)))) if abs(int(value)).bit_length() < 14000 else "too many"
        raise ModelError(f"{where} has {digits} digits, beyond the range of a double") from None


def _symbol_name(name: object, where: str) -> str:
    """A state, input, output, parameter or derived name: a safe identifier, not a model-file function."""
    from .expressions import RESERVED_NAMES

    try:
        return check_identifier(name, where, reserved=RESERVED_NAMES)
    except ModelError:
        raise
    except DriveObsError as exc:
        if isinstance(name, str) and name in RESERVED_NAMES:
            raise ModelError(f"{where}: name {name!r} is reserved (a function or constant of model files)") from None
        raise ModelError(str(exc)) from None


def _check_model_name(name: object, where: str) -> None:
    try:
        check_identifier(name, f"{where} name")
    except ModelError:
        raise
    except DriveObsError as exc:
        raise ModelError(str(exc)) from None


def _text(text: object, where: str) -> str:
    try:
        return check_text(text, where)
    except ModelError:
        raise
    except DriveObsError as exc:
        raise ModelError(str(exc)) from None


def _check_expansion(model: Model, source: str) -> None:
    """Derived quantities expanded (as the kernels and the Taylor engine do) stay within the limits.

    A chain ``d_2 = d_1 + k*d_1``, ``d_3 = d_2 + k*d_2`` ... is small as written but doubles at every step
    when expanded, and ``d_i = (d_(i-1) + 1)**100`` has an exact value of 100**i digits. Refused before
    anything expands them: an expanded size beyond :data:`~driveobs.limits.MAX_MODEL_NODES` nodes (counted
    without building the expansion), and a derived quantity or a parameter-only subexpression whose value
    at the parameter values is not a finite real double of magnitude at most
    :data:`~driveobs.limits.MAX_CONSTANT_MAGNITUDE`.
    """
    from .expressions import constant_nodes, numeric_value
    from .limits import MAX_CONSTANT_MAGNITUDE

    sizes: dict[sp.Basic, int] = {}

    def expanded_size(expr: sp.Basic, where: str) -> int:
        total = 0
        stack = [expr]
        while stack:
            e = stack.pop()
            known = sizes.get(e) if e.is_Symbol else None
            if known is not None:
                total += known
            else:
                total += 1
                stack.extend(e.args)
            if total > MAX_MODEL_NODES:
                raise ModelError(
                    f"{where}: expanded with its derived quantities it has more than {MAX_MODEL_NODES:,} nodes"
                )
        return total

    def check_value(value: sp.Basic, what: str) -> sp.Float:
        num = numeric_value(value)
        if num is None or abs(num.imag) > 1e-12 * max(1.0, abs(num.real)) or abs(num.real) > MAX_CONSTANT_MAGNITUDE:
            shown = "not a finite number" if num is None else f"{num:.6g}"
            raise ModelError(
                f"{source}: {what} is {shown} at the parameter values "
                f"(a value must be a finite real number of magnitude at most {MAX_CONSTANT_MAGNITUDE:g})"
            )
        return sp.Float(num.real)

    values: dict[sp.Basic, sp.Basic] = {p.symbol: sp.Float(p.value) for p in model.parameters}
    for d in model.derived:
        sizes[d.symbol] = expanded_size(d.expr, f"{source}: derived {d.name!r}")
        values[d.symbol] = check_value(d.expr.xreplace(values), f"the derived quantity {d.name!r}")
    total = 0
    constants = set(values)
    for where, e in (
        *((f"dynamics of {v.name!r}", e) for v, e in zip(model.states, model.dynamics)),
        *((f"output {o.name!r}", o.expr) for o in model.outputs),
    ):
        total += expanded_size(e, f"{source}: {where}")
        if total > MAX_MODEL_NODES:
            raise ModelError(f"{source}: the expressions expanded have more than {MAX_MODEL_NODES:,} nodes")
        in_parameters = constant_nodes(e, lambda s: s in constants)
        stack = [e]
        while stack:
            sub = stack.pop()
            if sub.is_Atom:
                continue
            if id(sub) in in_parameters:
                check_value(sub.xreplace(values), f"{where}: {_shown(str(sub))}")
            else:
                stack.extend(sub.args)


def _check_counts(source: str, n_states: int, n_inputs: int, n_outputs: int, n_params: int, n_derived: int) -> None:
    """The limits of :mod:`driveobs.limits` on the size of a model."""
    for what, n, limit in (
        ("states", n_states, MAX_STATES),
        ("inputs", n_inputs, MAX_INPUTS),
        ("outputs", n_outputs, MAX_OUTPUTS),
        ("parameters", n_params, MAX_PARAMETERS),
        ("derived quantities", n_derived, MAX_DERIVED),
    ):
        if n > limit:
            raise ModelError(f"{source}: {n:,} {what}, more than the limit of {limit}")


class _SymbolTable:
    """Maps names to canonical symbols and checks that expressions use only declared symbols."""

    def __init__(
        self,
        states: Sequence[Variable],
        inputs: Sequence[Variable],
        parameters: Sequence[Parameter],
        source: str,
    ) -> None:
        self.source = source
        self.states = {v.name: v.symbol for v in states}
        self.inputs = {v.name: v.symbol for v in inputs}
        self.others: dict[str, sp.Symbol] = {p.name: p.symbol for p in parameters}

    def add_derived(self, d: Derived) -> None:
        self.others[d.name] = d.symbol

    def _allowed(self, allow_states: bool, allow_inputs: bool) -> dict[str, sp.Symbol]:
        allowed = dict(self.others)
        if allow_states:
            allowed.update(self.states)
        if allow_inputs:
            allowed.update(self.inputs)
        return allowed

    def convert(self, value: ExprLike, where: str, *, allow_states: bool = True, allow_inputs: bool = True) -> sp.Expr:
        allowed = self._allowed(allow_states, allow_inputs)
        if isinstance(value, str):
            from .expressions import parse_expression

            where = getattr(value, "where", where)
            # parse against every declared name so that a misplaced name gets a precise message
            every = {**self.states, **self.inputs, **self.others}
            expr = parse_expression(value, every, where=where)
        elif isinstance(value, bool):
            raise ModelError(f"{where}: expected an expression, got {value!r}")
        elif isinstance(value, (int, np.integer)):
            expr = sp.Integer(int(value))
        elif isinstance(value, (float, np.floating)):
            expr = sp.Rational(repr(float(value)))
        elif isinstance(value, sp.Basic):
            expr = value
            every = {**self.states, **self.inputs, **self.others}
            repl = {
                s: every[s.name]
                for s in expr.free_symbols
                if isinstance(s, sp.Symbol) and s.name in every and every[s.name] != s
            }
            if repl:
                expr = expr.xreplace(repl)
        else:
            raise ModelError(f"{where}: expected an expression, got {type(value).__name__} {value!r}")
        self.check(expr, where, allow_states=allow_states, allow_inputs=allow_inputs, allowed=allowed)
        return sp.sympify(expr)

    def check(
        self,
        expr: sp.Expr,
        where: str,
        *,
        allow_states: bool = True,
        allow_inputs: bool = True,
        allowed: dict[str, sp.Symbol] | None = None,
    ) -> None:
        allowed = allowed if allowed is not None else self._allowed(allow_states, allow_inputs)
        if not isinstance(expr, sp.Basic):
            raise ModelError(f"{where}: expected a sympy expression, got {type(expr).__name__}")
        for s in sorted(expr.free_symbols, key=str):
            name = str(s)
            if name in allowed and allowed[name] == s:
                continue
            if name in self.inputs and not allow_inputs:
                raise ModelError(f"{where}: uses the input {name!r}, but an output may depend on states only")
            if name in self.states and not allow_states:
                raise ModelError(f"{where}: uses the state {name!r}, but may depend on parameters only")
            if name in allowed:
                raise ModelError(f"{where}: symbol {name!r} does not carry the model's assumptions")
            raise ModelError(f"{where}: unknown symbol {name!r} (not a state, input or parameter)")
