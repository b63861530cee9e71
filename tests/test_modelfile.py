"""TOML model files: the safe parser, round trips, refused input."""

from __future__ import annotations

from pathlib import Path

import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from driveobs import ModelError
from driveobs.expressions import format_expression, parse_expression
from driveobs.machines import MACHINES, get_machine
from driveobs.modelfile import load_model, model_from_toml, model_to_toml

DESIGN_EXAMPLE = """
[model]
name = "series_dc"
states = ["i_a", "Omega", "T_l"]
inputs = ["v"]
[dynamics]          # d(state)/dt, one line per state
i_a = "(v - R*i_a - K*i_a*Omega)/L"
Omega = "(K*i_a**2 - T_l - f_v*Omega)/J"
T_l = "0"
[outputs]
i_a = "i_a"
[parameters]        # value in SI units
R = 0.5
L = 0.01
K = 0.05
J = 0.01
f_v = 1e-4
"""


def test_design_example_parses_to_the_series_dc_equations() -> None:
    m = model_from_toml(DESIGN_EXAMPLE, source="design.toml")
    i_a, Omega, T_l, v, R, L, K, J, f_v = m.syms("i_a Omega T_l v R L K J f_v")
    assert sp.simplify(m.f[0] - (v - R * i_a - K * i_a * Omega) / L) == 0
    assert sp.simplify(m.f[1] - (K * i_a**2 - T_l - f_v * Omega) / J) == 0
    assert m.parameter("f_v").value == 1e-4


@pytest.mark.parametrize("name", list(MACHINES))
def test_library_round_trip(name: str, tmp_path: Path) -> None:
    m = get_machine(name)
    path = tmp_path / f"{name}.toml"
    path.write_text(model_to_toml(m))
    back = load_model(path)
    assert back.state_names == m.state_names and back.output_names == m.output_names
    assert back.parameters == m.parameters and back.states == m.states
    for a, b in zip(list(back.f) + list(back.h), list(m.f) + list(m.h)):
        assert sp.simplify(a - b) == 0
    assert model_to_toml(back) == model_to_toml(m)


def _write(tmp_path: Path, dyn: str = '"-k*x"', params: str = "k = 2.0", extra: str = "") -> Path:
    text = (
        f'[model]\nname = "m"\nstates = ["x"]\n[dynamics]\nx = {dyn}\n[outputs]\ny = "x"\n'
        f"[parameters]\n{params}\n{extra}"
    )
    p = tmp_path / "m.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "expr, message",
    [
        ("__import__('os').system('true')", "call of .*__import__.* is not allowed"),
        ("x.__class__", "is not allowed"),
        ("(lambda: 1)()", "is not allowed"),
        ("k if x else 1", "is not allowed"),
        ("eval('1')", "call of 'eval' is not allowed"),
        ("sin(x, k)", "sin takes 1 argument"),
        ("'text'", "only numbers"),
        ("-k*z", "unknown symbol 'z'"),
        ("-k*", "syntax error"),
    ],
)
def test_refused_expressions_name_file_line_and_text(tmp_path: Path, expr: str, message: str) -> None:
    p = _write(tmp_path, dyn=f'"{expr}"')
    with pytest.raises(ModelError, match=message) as info:
        load_model(p)
    assert f"{p}:5: [dynamics] x" in str(info.value)


def test_non_numeric_parameter_in_file(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"m.toml:9: \[parameters\] k: value must be a number"):
        load_model(_write(tmp_path, params='k = "two"'))


def test_state_without_dynamics_in_file(tmp_path: Path) -> None:
    p = tmp_path / "m.toml"
    p.write_text('[model]\nname = "m"\nstates = ["x", "z"]\n[dynamics]\nx = "-x"\n[outputs]\ny = "x"\n')
    with pytest.raises(ModelError, match="state 'z' has no dynamics"):
        load_model(p)


def test_unknown_table_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"unknown table \[solver\]"):
        load_model(_write(tmp_path, extra="[solver]\na = 1\n"))
    with pytest.raises(ModelError, match="cannot read the model file"):
        load_model(tmp_path / "missing.toml")


def test_floats_become_exact_rationals() -> None:
    e = parse_expression("0.1*x", {"x": sp.Symbol("x")})
    assert e == sp.Rational(1, 10) * sp.Symbol("x")


_names = st.sampled_from(["x", "y", "k"])
_leaf = st.one_of(_names, st.integers(-5, 5).map(str), st.sampled_from(["0.25", "3.5", "pi"]))
_SYMS = {n: sp.Symbol(n, real=True) for n in "xyk"}


def _combine(children: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    """Valid expressions only: divisors, sqrt and log arguments are positive, exp arguments bounded."""
    bounded = st.one_of(
        st.tuples(st.sampled_from(["sin", "cos", "tanh", "atan"]), children).map(lambda t: f"{t[0]}({t[1]})"),
        st.tuples(children, children).map(lambda t: f"atan2({t[0]}, 1 + ({t[1]})**2)"),
    )
    positive = st.one_of(
        st.integers(1, 5).map(str),
        children.map(lambda c: f"(1 + ({c})**2)"),
        bounded.map(lambda c: f"exp({c})"),
    )
    return st.one_of(
        st.tuples(children, st.sampled_from(["+", "-", "*"]), children).map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(children, positive).map(lambda t: f"({t[0]} / {t[1]})"),
        bounded,
        bounded.map(lambda c: f"exp({c})"),
        st.tuples(st.sampled_from(["sqrt", "log"]), positive).map(lambda t: f"{t[0]}({t[1]})"),
        st.tuples(st.one_of(_leaf, bounded), st.integers(1, 3)).map(lambda t: f"({t[0]})**{t[1]}"),
        children.map(lambda c: f"-{c}"),
        children.map(lambda c: f"abs({c})"),
    )


_valid = st.recursive(_leaf, _combine, max_leaves=8)


@settings(max_examples=150, suppress_health_check=list(HealthCheck))
@given(_valid)
def test_format_parse_round_trip(text: str) -> None:
    """Every valid expression is read, and what is written is read back to the same expression."""
    e = parse_expression(text, _SYMS)  # a parser that refuses valid input fails here
    assert not e.has(sp.zoo, sp.nan, sp.oo, sp.I)
    back = parse_expression(format_expression(e), _SYMS)
    assert back == e or sp.simplify(back - e) == 0


_INVALID = [
    "({e}) / 0",
    "({e}) / (k - k)",
    "({e}) + sqrt(-1)",
    "sin(sqrt(-1)) + ({e})",
    "({e}) * log(-2)",
    "({e}) + (-1)**(1/2)",
    "({e})**(9**9**9)",
    "({e})**100000",
    "({e}) + __import__('os')",
    "({e}).__class__",
    "({e}) + z",
    "({e}) + 'a'",
    "({e}) +",
    "atan2({e})",
    "tanh({e}, k)",
    "({e}) + " + "1" * 60,
    "({e}) * 1e400",
]


@settings(max_examples=150, suppress_health_check=list(HealthCheck))
@given(_valid, st.sampled_from(_INVALID))
def test_invalid_expressions_raise_a_model_error(text: str, template: str) -> None:
    """A valid expression made invalid is refused with a ModelError (not another exception, not accepted)."""
    with pytest.raises(ModelError):
        parse_expression(template.format(e=text), _SYMS, where="m.toml:5: [dynamics] x")


@settings(max_examples=300, suppress_health_check=list(HealthCheck))
@given(st.text(alphabet="xk0123456789+-*/().e ", max_size=40))
def test_any_text_is_read_or_refused_cleanly(text: str) -> None:
    """Arbitrary text is either a finite real expression or a ModelError, never another exception."""
    try:
        e = parse_expression(text, _SYMS)
    except ModelError as exc:
        assert str(exc).startswith("<expression>: ")
        return
    assert not e.has(sp.zoo, sp.nan, sp.oo, sp.I)
    assert e.free_symbols <= set(_SYMS.values())
