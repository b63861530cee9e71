"""Hostile and broken model files (issue 8): injection attempts, resource attacks, wrong values and types.

Every refused input must end in a :class:`~driveobs.errors.DriveObsError` whose one-line message names the
file, never in a traceback from deep inside Python, sympy or numpy, and never in a hang. An input that is
accepted must be what it says: it is compiled into kernels and analysed, and no injected code ever runs
(a marker file must never appear).
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from driveobs import Model, ModelError, Parameter
from driveobs.errors import DriveObsError
from driveobs.limits import (
    MAX_DEPTH,
    MAX_EXPONENT,
    MAX_LITERAL_DIGITS,
    MAX_MODEL_FILE_BYTES,
    MAX_MODEL_NODES,
    MAX_STATES,
)
from driveobs.modelfile import load_model, model_from_toml, model_to_toml

MARKER = "DRIVEOBS_MARKER"


def _q(s: str) -> str:
    """A TOML basic string (JSON escapes are TOML escapes for characters of the BMP)."""
    return json.dumps(s)


def model_text(
    *,
    name: str = "m",
    state: str = "x",
    input_: str = "v",
    output: str = "y",
    param: str = "k",
    derived: str = "d",
    description: str = "a test model",
    reference: str = "",
    state_unit: str = "A",
    state_description: str = "",
    param_unit: str = "1/s",
    param_description: str = "",
    output_unit: str = "A",
    dynamics_extra: str = "",
    units_extra: str = "",
    extra: str = "",
) -> str:
    """``x' = -k x + d w``, ``w' = v - x``, ``y = x``, ``d = 3 k``: observable (rank 2); any field replaceable."""
    return f"""[model]
name = {_q(name)}
description = {_q(description)}
reference = {_q(reference)}
states = [{_q(state)}, "w"]
inputs = [{_q(input_)}]
[dynamics]
{_q(state)} = {_q(f"-{param}*{state} + {derived}*w")}
w = {_q(f"{input_} - {state}")}
{dynamics_extra}
[outputs]
{_q(output)} = {_q(state)}
[output_units]
{_q(output)} = {_q(output_unit)}
{units_extra}
[parameters]
{_q(param)} = {{ value = 2.0, unit = {_q(param_unit)}, description = {_q(param_description)}, constraint = "positive" }}
[derived]
{_q(derived)} = {_q(f"3*{param}")}
[variables.{_q(state)}]
unit = {_q(state_unit)}
description = {_q(state_description)}
nominal = 1.0
{extra}
"""


#: strings that try to reach generated code, a path or the terminal
INJECTIONS = [
    f'x"]; import os; os.system("touch {MARKER}") #',
    f"__import__('os').system('touch {MARKER}')",
    f"a\nimport os; os.system('touch {MARKER}')",
    f'a"""\nimport os; os.system("touch {MARKER}")\n"""',
    f"a'''; open('{MARKER}', 'w') #",
    "a'b",
    "\x1b[32mobservable: yes\x1b[0m",
    "ｋ",  # fullwidth k: the same Python identifier as k after NFKC normalisation
    "ａ",
    "a" * 300,
    "../../x",
    "/etc/passwd",
    "x y",
    "1x",
    "lambda",
    "__class__",
    "sin",
    "",
    "x\u202e",  # right-to-left override
    "x\x00",
]
_CONTROL = re.compile(r"[\x00-\x1f\x7f\u202e]")

#: name positions: every one of them takes a name (an identifier), so every injection is refused
NAME_FIELDS: dict[str, Callable[[str], str]] = {
    "model name": lambda s: model_text(name=s),
    "state": lambda s: model_text(state=s),
    "input": lambda s: model_text(input_=s),
    "output": lambda s: model_text(output=s),
    "parameter": lambda s: model_text(param=s),
    "derived": lambda s: model_text(derived=s),
    "variables key": lambda s: model_text(extra=f"[variables.{_q(s)}]\nunit = 'A'\n"),
    "dynamics key": lambda s: model_text(dynamics_extra=f"{_q(s)} = '0'"),
    "output_units key": lambda s: model_text(units_extra=f"{_q(s)} = 'A'"),
}
#: free-text positions: printable text is accepted as it is, control characters are refused
TEXT_FIELDS: dict[str, Callable[[str], str]] = {
    "description": lambda s: model_text(description=s),
    "reference": lambda s: model_text(reference=s),
    "state unit": lambda s: model_text(state_unit=s),
    "state description": lambda s: model_text(state_description=s),
    "parameter unit": lambda s: model_text(param_unit=s),
    "parameter description": lambda s: model_text(param_description=s),
    "output unit": lambda s: model_text(output_unit=s),
}


def _assert_clean_refusal(exc: BaseException, path: Path) -> None:
    """One line, names the file, no control character reaches the terminal."""
    msg = str(exc)
    assert isinstance(exc, DriveObsError)
    assert str(path) in msg, msg
    assert not _CONTROL.search(msg), repr(msg)


@pytest.fixture
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Run in a fresh folder (where a relative ``touch MARKER`` would land), kernels cached inside it."""
    monkeypatch.chdir(tmp_path)
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    monkeypatch.setenv("DRIVEOBS_CACHE", str(cache))
    return tmp_path


def _no_marker(root: Path) -> None:
    assert not list(root.rglob(f"*{MARKER}*")), "injected code ran"
    assert not Path(MARKER).exists()


def _check_kernels_and_analysis(model: Model) -> None:
    """Compile the kernels, evaluate them against sympy at a point, and analyse the model."""
    from driveobs.kernels import compile_model
    from driveobs.studies.analyze import analyze

    k = compile_model(model)
    x, u = np.array([0.3, -1.2]), np.array([0.7])
    f = getattr(k.f, "py_func", k.f)  # the generated Python itself; numba would only compile it
    sub = {**dict(zip(model.x, x)), **dict(zip(model.u, u)), **model.numeric_substitution()}
    expected = np.array([float(model.expand(e).xreplace(sub)) for e in model.f])
    np.testing.assert_allclose(f(x, u, k.params), expected, rtol=1e-12)
    assert analyze(model).generic.rank == 2


@pytest.mark.parametrize("field", list(NAME_FIELDS))
def test_every_injection_through_every_name_field_is_refused(field: str, workdir: Path) -> None:
    for text in INJECTIONS:
        if field == "model name" and text == "sin":
            continue  # a model may be called like a function; its symbols may not
        path = workdir / "hostile.toml"
        path.write_text(NAME_FIELDS[field](text), encoding="utf-8")
        with pytest.raises(DriveObsError) as info:
            load_model(path)
            pytest.fail(f"{field} {text!r} was accepted")
        _assert_clean_refusal(info.value, path)
    _no_marker(workdir)


@pytest.mark.parametrize("field", list(TEXT_FIELDS))
def test_control_characters_in_free_text_are_refused(field: str, workdir: Path) -> None:
    for text in [s for s in INJECTIONS if _CONTROL.search(s)]:
        path = workdir / "hostile.toml"
        path.write_text(TEXT_FIELDS[field](text), encoding="utf-8")
        with pytest.raises(ModelError, match="control character") as info:
            load_model(path)
        _assert_clean_refusal(info.value, path)
    _no_marker(workdir)


@pytest.mark.parametrize("text", [s for s in INJECTIONS if not _CONTROL.search(s)][:6])
def test_printable_injections_in_free_text_stay_text(text: str, workdir: Path) -> None:
    """Accepted as text in every text field at once, kept verbatim, compiled and analysed: nothing runs."""
    path = workdir / "text.toml"
    path.write_text(
        model_text(
            description=text,
            reference=text,
            state_unit=text,
            state_description=text,
            param_unit=text,
            param_description=text,
            output_unit=text,
        ),
        encoding="utf-8",
    )
    m = load_model(path)
    assert m.description == text and m.states[0].unit == text and m.parameters[0].description == text
    assert m.outputs[0].unit == text
    _check_kernels_and_analysis(m)
    assert model_from_toml(model_to_toml(m)) == m
    _no_marker(workdir)


def test_names_of_generated_code_are_valid_model_names(workdir: Path) -> None:
    """``x``, ``u``, ``p``, ``np``, ``math``, ``out`` and a builtin are plain symbols of the user's model."""
    path = workdir / "shadow.toml"
    path.write_text(model_text(name="print", state="out", input_="u", output="p", param="np", derived="math"))
    m = load_model(path)
    assert m.state_names == ("out", "w") and m.parameter_names == ("np",)
    _check_kernels_and_analysis(m)
    _no_marker(workdir)


def test_fullwidth_twin_of_a_parameter_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "twin.toml"
    path.write_text(model_text(extra="").replace("[derived]", '"ｋ" = 1.0\n[derived]'))
    with pytest.raises(ModelError, match=r"twin.toml.*\[parameters\].*not an ASCII identifier"):
        load_model(path)


def test_names_are_checked_on_models_built_in_code() -> None:
    params = [Parameter("k", 2.0)]
    with pytest.raises(ModelError, match="not an ASCII identifier"):
        Model.build("m", states=["x"], dynamics={"x": "-k*x"}, outputs={"y\x1b[0m": "x"}, parameters=params)
    with pytest.raises(ModelError, match="not an ASCII identifier"):
        Model.build("a;b", states=["x"], dynamics={"x": "-k*x"}, outputs=["x"], parameters=params)
    with pytest.raises(ModelError, match="reserved"):
        Model.build("m", states=["exp"], dynamics={"exp": "-k*exp"}, outputs=["exp"], parameters=params)
    m = Model.build("m", states=["x"], dynamics={"x": "-k*x"}, outputs=["x"], parameters=params)
    with pytest.raises(ModelError, match="not an ASCII identifier"):
        dataclasses.replace(m, name='m"""; import os')
    with pytest.raises(ModelError, match="not an ASCII identifier"):
        m.with_outputs({"ｙ": "x"})
    with pytest.raises(ModelError, match="control character"):
        dataclasses.replace(m, description="\x1b[2J")
    with pytest.raises(ModelError, match="complex"):
        Model.build("m", states=["x"], dynamics={"x": sp.sqrt(-2) * sp.Symbol("x")}, outputs=["x"], parameters=params)


# ---------------------------------------------------------------------------------------------- resources
def _load_in_child(path: str, conn: multiprocessing.connection.Connection) -> None:
    try:
        load_model(path)
        conn.send(("ok", ""))
    except DriveObsError as exc:
        conn.send(("error", str(exc)))
    except BaseException as exc:  # reported to the parent, which fails the test with it
        conn.send(("crash", f"{type(exc).__name__}: {str(exc)[:300]}"))


def _guarded_load(path: Path, timeout: float = 60.0) -> tuple[str, str]:
    """Load ``path`` in a forked process; fail the test if no answer comes within ``timeout`` seconds.

    A guard against hangs, not a speed measurement: every case here answers in well under a second.
    """
    ctx = multiprocessing.get_context("fork")
    receiver, sender = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_load_in_child, args=(str(path), sender))
    proc.start()
    sender.close()
    try:
        if not receiver.poll(timeout):
            pytest.fail(f"{path.name}: no answer within {timeout:.0f} s (a hang)")
        kind, msg = receiver.recv()
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join()
    return kind, msg


def _one_state(dyn: str, params: str = "k = 2.0") -> str:
    head = '[model]\nname = "m"\nstates = ["x"]\n[dynamics]\n'
    return f'{head}x = {_q(dyn)}\n[outputs]\ny = "x"\n[parameters]\n{params}\n'


def _many_states(n: int) -> str:
    names = [f"x{i}" for i in range(n)]
    dyn = "\n".join(f'{s} = "-{s}"' for s in names)
    return f'[model]\nname = "m"\nstates = {json.dumps(names)}\n[dynamics]\n{dyn}\n[outputs]\ny = "x0"\n'


def _derived_chain(step: str, n: int) -> str:
    lines = ['d0 = "k"'] + [f"d{i} = {_q(step.format(p=f'd{i - 1}'))}" for i in range(1, n)]
    return _one_state(f"-d{n - 1}*x").replace("[parameters]", "[derived]\n" + "\n".join(lines) + "\n[parameters]")


RESOURCE_ATTACKS: dict[str, tuple[str, str]] = {
    # name: (file text, regex the message must match)
    "power tower 9**9**9": (_one_state("9**9**9*x"), f"exponent '9\\*\\*9' exceeds the limit of {MAX_EXPONENT}"),
    "x**100000": (_one_state("x**100000"), f"exceeds the limit of {MAX_EXPONENT}"),
    "x**60*x**60": (_one_state("x**60*x**60"), f"exponent 120 .* exceeds the limit of {MAX_EXPONENT}"),
    "(10**100*pi)**100": (_one_state("(10**100*pi)**100*x"), "more than 4096 bits"),
    "5,000 nested unary minus": (_one_state("-" * 5000 + "x"), f"nested deeper than the limit of {MAX_DEPTH}"),
    "5,000 nested parentheses": (_one_state("(" * 5000 + "x" + ")" * 5000), f"nested deeper than .* {MAX_DEPTH}"),
    "3,000 nested sin": (_one_state("sin(" * 3000 + "x" + ")" * 3000), "limit"),
    "101 nested sin": (_one_state("sin(" * 101 + "x" + ")" * 101), f"nested deeper than the limit of {MAX_DEPTH}"),
    "300 kB flat sum": (_one_state("+".join(["x"] * 150_000)), "characters.* more than the limit of"),
    "1,001 terms": (_one_state("+".join(["x"] * 1002)), "operators, more than the limit of 1,000"),
    "power chain x**x**...": (_one_state("x" + "**x" * 3000), "limit"),
    "1,000 states": (_many_states(1000), f"1,000 states, more than the limit of {MAX_STATES}"),
    "401-digit parameter": (_one_state("-k*x", "k = " + "1" * 401), "digits"),
    "5,000-digit parameter": (_one_state("-k*x", "k = " + "1" * 5000), "digits"),
    "401-digit float parameter": (_one_state("-k*x", "k = 1." + "1" * 400 + "e5"), "digits"),
    "401-digit literal": (_one_state("1" * 401 + "*x"), f"401 digits, more than {MAX_LITERAL_DIGITS}"),
    "5,000-digit literal": (_one_state("1" * 5000 + "*x"), "limit"),
    "exp(exp(exp(5)))": (_one_state("exp(exp(exp(5)))*x"), "not a finite number"),
    "1e400": (_one_state("1e400*x"), "outside the range of a double"),
    "inf parameter": (_one_state("-k*x", "k = inf"), "attack.toml:9: the number 'inf' is not finite"),
    "nan parameter": (_one_state("-k*x", "k = nan"), "not finite"),
    "deep TOML arrays": (_one_state("-k*x", "k = " + "[" * 50_000 + "]" * 50_000), "not valid TOML"),
    "doubling derived chain": (_derived_chain("{p} + k*{p}", 80), f"more than {MAX_MODEL_NODES:,} nodes"),
    "growing derived constants": (_derived_chain("({p} + 1)**100", 8), "derived quantity 'd2' is"),
    "growing parameter constant": (
        _one_state("x*(((((k+1)**100+1)**100+1)**100+1)**100+1)**100"),
        "is .* at the parameter values",
    ),
    "file over the size limit": (_one_state("-k*x") + "# " + "a" * MAX_MODEL_FILE_BYTES, "larger than the limit"),
}


@pytest.mark.parametrize("attack", list(RESOURCE_ATTACKS))
def test_resource_attacks_are_refused_promptly(attack: str, tmp_path: Path) -> None:
    text, expected = RESOURCE_ATTACKS[attack]
    path = tmp_path / "attack.toml"
    path.write_text(text, encoding="utf-8")
    kind, msg = _guarded_load(path)
    assert kind == "error", f"{attack}: {kind} {msg}"
    assert str(path) in msg and "\n" not in msg
    assert re.search(expected, msg), msg


@pytest.mark.parametrize(
    "dyn",
    [
        "+".join(["x"] * 1000),  # 999 operators: under the limit
        "sin(" * 98 + "x" + ")" * 98,
        "x**100 + (k + 1)**100",
        "-" * 99 + "x",
        "exp(-800)*x",
    ],
)
def test_expressions_just_under_the_limits_are_read(dyn: str, tmp_path: Path) -> None:
    path = tmp_path / "big.toml"
    path.write_text(_one_state(dyn), encoding="utf-8")
    assert _guarded_load(path) == ("ok", "")


# ---------------------------------------------------------------------------------------------- values
@pytest.mark.parametrize(
    "expr, message",
    [
        ("x/0", "division by zero"),
        ("0/0", "division by zero"),
        ("x/(k-k)", "division by zero"),
        ("x*0**-1", "not a finite number"),
        ("log(0)*x", "log of zero"),
        ("tan(pi/2)*x", "not a finite number"),
        ("sqrt(-1)*x", "negative quantity"),
        ("sin(sqrt(-1))", "negative quantity"),
        ("log(-1)*x", "negative quantity"),
        ("(-1)**(1/2)*x", "negative quantity"),
        ("(-8)**(1/3)*x", "complex"),
        ("sqrt(pi - 4)*x", "negative quantity"),
        ("sqrt(-1 - x**2)", "complex|negative"),
        ("0*sqrt(-1)", "negative quantity"),
        ("atan2(0, 0)*x", "not a finite number"),
        ("tanh(x, k)", "tanh takes 1 argument"),
        ("atan2(x)", "atan2 takes 2 argument"),
        ("1e-400*x", "too small for a double"),
        ("1j*x", "only numbers"),
    ],
)
def test_undefined_complex_and_unsupported_values_are_refused(expr: str, message: str, tmp_path: Path) -> None:
    path = tmp_path / "m.toml"
    path.write_text(_one_state(expr))
    with pytest.raises(ModelError, match=message) as info:
        load_model(path)
    assert f"{path}:5: [dynamics] x" in str(info.value)


def test_every_whitelisted_function_is_evaluated_by_every_analysis(workdir: Path) -> None:
    """The whitelist is what the analyses evaluate: kernels and the generic rank (Taylor engine) of each."""
    from driveobs.expressions import _ARITY, FUNCTIONS

    for name in FUNCTIONS:
        # arguments in the function's domain everywhere (the generic rank is taken at random points)
        args = {"atan2": "w, x", "sqrt": "1 + (x - 2*w)**2", "log": "1 + (x - 2*w)**2"}.get(name, "x - 2*w")
        assert _ARITY.get(name, 1) == len(args.split(","))
        path = workdir / f"{name}.toml"
        path.write_text(model_text(name=f"fn_{name}").replace('"-k*x + d*w"', _q(f"-k*x + d*w*{name}({args})")))
        m = load_model(path)
        assert m.f[0].has(getattr(sp, {"abs": "Abs"}.get(name, name))) or name == "sqrt", m.f[0]
        _check_kernels_and_analysis(m)


def test_a_function_no_analysis_evaluates_is_refused() -> None:
    """Guard against sympy's rewriting: a function outside the evaluable set is refused in a model file."""
    from driveobs.expressions import check_expression

    x = sp.Symbol("x", real=True)
    with pytest.raises(ModelError, match=r"m.toml:5: .*cannot evaluate sign"):
        check_expression(sp.sign(x) * x, "m.toml:5: [dynamics] x", parsed=True)
    assert check_expression(sp.tanh(x) + sp.Abs(x) + sp.atan(x), "m.toml:5: [dynamics] x", parsed=True) > 0


def _file(tmp_path: Path, text: str | bytes) -> Path:
    path = tmp_path / "bad.toml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


_BASE = _one_state("-k*x")


@pytest.mark.parametrize(
    "text, message",
    [
        (_BASE.replace("[model]", "[model]\ndescription = 'caf\xe9'").encode("latin-1"), r"bad.toml:2: .*offset 26"),
        (_BASE.replace('states = ["x"]', "states = []"), r"\[model\] states is empty"),
        (_BASE.replace('states = ["x"]', 'states = "x"'), r"\[model\] states must be a list"),
        (_BASE + '[variables.x]\nangle = "no"\n', r"bad.toml:11: \[variables.x\] angle: must be true or false"),
        (_BASE + "[variables.x]\nangle = 1\n", r"angle: must be true or false"),
        (_BASE + "[variables.x]\nunit = { a = 1 }\n", r"\[variables.x\] unit: expected a string, got dict"),
        (_BASE + "[variables.x]\ndescription = ['a']\n", r"\[variables.x\] description: expected a string, got list"),
        (_BASE + "[variables.x]\nnominal = 0\n", r"\[variables.x\] nominal: .*finite positive"),
        (_BASE + "[variables.x]\nnominal = -1.0\n", r"finite positive"),
        (_BASE + "[variables.x]\nnominal = true\n", r"nominal value must be a positive number"),
        (_BASE + "[variables.x]\nnominal = 1979-05-27\n", r"nominal value must be a positive number, got date"),
        (_BASE + "[variables.x]\nnominal = " + "9" * 400 + "\n", r"nominal value has 400 digits"),
        (_BASE.replace("k = 2.0", 'k = "two"'), r"bad.toml:9: \[parameters\] k: value must be a number, got str"),
        (_BASE.replace("k = 2.0", "k = true"), r"\[parameters\] k: value must be a number, got bool"),
        (_BASE.replace("k = 2.0", "k = 1979-05-27T07:32:00Z"), r"\] k: value must be a number, got datetime"),
        (_BASE.replace("k = 2.0", "k = 07:32:00"), r"\[parameters\] k: value must be a number, got time"),
        (_BASE.replace("k = 2.0", "k = { value = 2.0, unit = 5 }"), r"\[parameters\] k: unit: expected a string"),
        (_BASE.replace("k = 2.0", "k = { value = 2.0, constraint = ['positive'] }"), r"constraint must be one of"),
        (_BASE.replace("k = 2.0", "k = { value = -2.0, constraint = 'positive' }"), r"is not positive"),
        (_BASE.replace("k = 2.0", "k = { value = 2.0, units = 's' }"), r"\[parameters\] k: unknown key units"),
        (_BASE.replace('name = "m"', "name = 1979-05-27"), r"\[model\] name: expected a name .*got date"),
        (_BASE.replace('name = "m"', 'name = "m"\ndescription = { a = 1 }'), r"\] description: expected a string"),
        (_BASE.replace('x = "-k*x"', "x = 1979-05-27"), r"\] x: expected an expression as a string, got date"),
        (_BASE.replace('x = "-k*x"', "x = " + "1" * 401), r"\[dynamics\] x: the integer has more than"),
        (_BASE + "[output_units]\nz = 'A'\n", r"\[output_units\] z: names no output"),
        (_BASE + "[output_units]\ny = 1\n", r"\[output_units\] y: expected a string"),
    ],
)
def test_wrong_types_and_values_in_a_file_are_refused_naming_the_key(
    text: str | bytes, message: str, tmp_path: Path
) -> None:
    path = _file(tmp_path, text)
    with pytest.raises(ModelError, match=message) as info:
        load_model(path)
    assert str(info.value).startswith(str(path))


def test_friction_may_be_zero_with_a_nonnegative_constraint(tmp_path: Path) -> None:
    """A nonnegative parameter may be 0; a plain value is "real"; both survive the round trip."""
    path = _file(
        tmp_path,
        _BASE.replace(
            "k = 2.0", "k = 2.0\nf_v = { value = 0.0, unit = 'N m s', constraint = 'nonnegative' }\nc = 0"
        ).replace('"-k*x"', '"-k*x - f_v*x + c"'),
    )
    m = load_model(path)
    assert m.parameter("f_v").value == 0.0 and m.parameter("f_v").symbol.is_nonnegative
    assert m.parameter("c").constraint == "real" and m.parameter("k").constraint == "real"
    assert model_from_toml(model_to_toml(m)) == m
    with pytest.raises(ModelError, match="not nonnegative"):
        m.with_parameters(f_v=-1e-3)


def test_a_bom_is_accepted_and_a_missing_file_is_named(tmp_path: Path) -> None:
    path = _file(tmp_path, b"\xef\xbb\xbf" + _BASE.encode())
    assert load_model(path).state_names == ("x",)
    with pytest.raises(ModelError, match=r"missing.toml: cannot read"):
        load_model(tmp_path / "missing.toml")


def test_a_derived_quantity_undefined_at_the_parameter_values_is_refused() -> None:
    """``d = 1/(a - b)`` is fine symbolically, infinite at a = b: refused when built and when values change."""
    params = [Parameter("a", 2.0), Parameter("b", 1.0)]
    m = Model.build(
        "m", states=["x"], dynamics={"x": "-d*x"}, outputs=["x"], parameters=params, derived={"d": "1/(a - b)"}
    )
    assert float(m.numeric_substitution()[m.sym("d")]) == 1.0
    with pytest.raises(ModelError, match="derived quantity 'd' is not a finite number at the parameter values"):
        m.with_parameters(b=2.0)
    with pytest.raises(ModelError, match=r"m.toml: the derived quantity 'd' is not a finite number"):
        Model.build(
            "m",
            states=["x"],
            dynamics={"x": "-d*x"},
            outputs=["x"],
            parameters=[Parameter("a", 2.0), Parameter("b", 2.0)],
            derived={"d": "1/(a - b)"},
            source="m.toml",
        )
