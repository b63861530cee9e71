"""The TOML table reader: typed values, unknown keys refused, and errors that name the file, the table, the
key and the key's line (found by scanning the text: tomllib gives no positions)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from driveobs.errors import DriveObsError, MappingError, ScenarioError
from driveobs.names import check_label
from driveobs.tomltable import Table, describe_rich, parse_toml, read_toml, toml_lines

DOC = """\
# a comment with key = 1
title = "x = 1 is not a key"   # nor is key = 2
[plant]
model = "wrsm"
x0 = { theta = 1.0, "omega e" = 2.0 }
gains.kp = 3.0
"quoted.key" = 4
'literal' = 5
notes = \"\"\"
fake = 1
[fake]
\"\"\"
lit = '''
[[fake]]
'''
points = [
  [0.0, 1.0],  # fake = 3
  [2.0, "three"],
  { k = 1 },
]
[[windows]]
name = 'a'
[[windows]]
name = 'b'
t = [0.0, 1.0]
[[figures]]
file = "f"
[[figures.panels]]
states = ["theta"]
[[figures.panels]]
states = ["omega"]
[ekf."my ekf".tunings.paper]
Q = [1.0, 2.0]
"""


def _line(text: str, needle: str) -> int:
    """The line (from 1) of the only line that starts with ``needle``."""
    hits = [i + 1 for i, line in enumerate(text.splitlines()) if line.startswith(needle)]
    assert len(hits) == 1, needle
    return hits[0]


def _top(text: str = DOC) -> Table:
    return parse_toml(text, "doc.toml", ScenarioError)


# ---------------------------------------------------------------------------------------------- lines
@pytest.mark.parametrize(
    ("path", "needle"),
    [
        (("title",), "title ="),
        (("plant",), "[plant]"),
        (("plant", "model"), "model ="),
        (("plant", "x0", "omega e"), "x0 ="),  # a quoted key inside an inline table
        (("plant", "gains", "kp"), "gains.kp"),  # a dotted key
        (("plant", "quoted.key"), '"quoted.key"'),  # a quoted key with a dot is one key
        (("plant", "literal"), "'literal'"),
        (("plant", "lit"), "lit ="),
        (("plant", "points", 1, 1), "  [2.0,"),  # an element of an array spanning lines
        (("plant", "points", 2, "k"), "  { k"),
        (("windows", 1, "t"), "t ="),
        (("figures", 0, "panels", 1, "states"), 'states = ["omega"]'),
        (("ekf", "my ekf", "tunings", "paper", "Q"), "Q ="),
    ],
)
def test_the_line_of_every_kind_of_key(path: tuple[str | int, ...], needle: str) -> None:
    assert toml_lines(DOC)[path] == _line(DOC, needle)


def test_keys_inside_strings_and_comments_are_not_keys() -> None:
    lines = toml_lines(DOC)
    assert ("fake",) not in lines and ("plant", "fake") not in lines and ("key",) not in lines
    assert ("windows", 2) not in lines  # two [[windows]], numbered 0 and 1
    assert lines[("windows", 0, "name")] == _line(DOC, "name = 'a'")


def test_lines_match_the_parsed_structure_of_random_documents() -> None:
    """Every key tomllib finds in a generated document is found by the scanner, on the line where the
    generator wrote it (bare, quoted and literal keys, dotted keys, headers, arrays of tables)."""
    rng = np.random.default_rng(7)
    for _ in range(40):
        text, where = _random_document(rng)
        data = tomllib.loads(text)
        lines = toml_lines(text)
        for path, line in where.items():
            node: object = data
            for part in path:
                assert isinstance(node, (dict, list))
                node = node[part]  # type: ignore[index]
            assert lines[path] == line, (path, text)


def _random_document(rng: np.random.Generator) -> tuple[str, dict[tuple[str | int, ...], int]]:
    spellings = [
        lambda k: k,
        lambda k: f'"{k}"',
        lambda k: f"'{k}'",
        lambda k: f'"{k} x"',  # a key with a space: only quoted
    ]
    out: list[str] = ["# generated"]
    where: dict[tuple[str | int, ...], int] = {}
    counts: dict[str, int] = {}
    for t in range(int(rng.integers(1, 5))):
        name = f"t{t}"
        array = bool(rng.integers(0, 2))
        if array:
            n = int(rng.integers(1, 3))
            for k in range(n):
                out.append(f"[[{name}]]")
                path: tuple[str | int, ...] = (name, k)
                _random_keys(rng, spellings, out, where, path)
            counts[name] = n
        else:
            out.append(f"[{name}]")
            _random_keys(rng, spellings, out, where, (name,))
    return "\n".join(out) + "\n", where


def _random_keys(rng, spellings, out, where, path) -> None:  # type: ignore[no-untyped-def]
    for j in range(int(rng.integers(1, 5))):
        key = f"k{j}"
        spell = spellings[int(rng.integers(0, len(spellings)))]
        shown = spell(key)
        real = key + " x" if shown.endswith(' x"') else key
        if rng.integers(0, 3) == 0:  # a dotted key
            out.append(f"{shown} . sub = {int(rng.integers(0, 9))}")
            where[(*path, real, "sub")] = len(out)
        elif rng.integers(0, 2) == 0:  # an array over two lines
            out.append(f"{shown} = [")
            out.append(f'  1, "a = b", # {key} = 2')
            out.append("]")
            where[(*path, real)] = len(out) - 2
            where[(*path, real, 1)] = len(out) - 1
        else:
            out.append(f"{shown} = {{ inner = 'x', other = 1.5 }}")
            where[(*path, real, "other")] = len(out)


# ---------------------------------------------------------------------------------------------- errors
def test_an_error_names_the_file_the_table_the_key_and_its_line() -> None:
    top = _top()
    plant = top.table("plant")
    with pytest.raises(ScenarioError) as err:
        plant.string("model", choices=("im", "pmsm"))
    assert str(err.value) == (
        f"doc.toml: [plant] model: must be one of 'im', 'pmsm', got 'wrsm' (line {_line(DOC, 'model =')})"
    )
    points = plant.raw("points")
    with pytest.raises(ScenarioError, match=rf"\[plant\] points\[1\]\[1\]: .*'three' \(line {_line(DOC, '  [2.0,')}\)"):
        plant.value_number("points", points[1][1], at=(1, 1))
    x0 = plant.table("x0")
    assert x0.number("theta", positive=True) == 1.0
    with pytest.raises(
        ScenarioError, match=rf"\[plant\.x0\] omega e: expected an integer.* \(line {_line(DOC, 'x0 =')}\)$"
    ):
        x0.integer("omega e")
    panel = top.tables("figures")[0].tables("panels")[1]
    with pytest.raises(ScenarioError) as err:
        panel.number("states")
    line = _line(DOC, 'states = ["omega"]')
    assert str(err.value) == (
        f"doc.toml: [figures[0].panels[1]] states: expected a number, got an array ['omega'] (line {line})"
    )
    paper = top.table("ekf").table("my ekf").table("tunings").table("paper")
    with pytest.raises(ScenarioError, match=r"\[ekf\.my ekf\.tunings\.paper\] Q: expected 3 diagonal entries"):
        paper.matrix("Q", 3)


def test_unknown_and_missing_keys() -> None:
    top = _top()
    w = top.tables("windows")[1]
    w.string("name")
    with pytest.raises(ScenarioError) as err:
        w.done()
    assert str(err.value) == f"doc.toml: [windows[1]] t: unknown key (allowed: name) (line {_line(DOC, 't =')})"
    with pytest.raises(ScenarioError, match=r"\[windows\[1\]\] t: unknown key \(allowed: t0, span\)"):
        w.done(allowed=("t0", "span"))
    header = _line(DOC, "name = 'a'") - 1  # a missing key: the line of its table
    with pytest.raises(ScenarioError, match=rf"^doc\.toml: \[windows\[0\]\] t: is required \(line {header}\)$"):
        top.tables("windows")[0].numbers("t")
    top.raw("title")
    with pytest.raises(ScenarioError, match=r"^doc\.toml: \[top level\] plant: unknown key"):
        top.done()
    named = parse_toml("x = 1\n", "m.toml", MappingError, top_title="(top level)")
    with pytest.raises(MappingError, match=r"^m\.toml: \(top level\) x: unknown key \(this table takes no keys\)"):
        named.done()


def test_types_are_checked_and_defaults_are_kept() -> None:
    top = _top("a = 1\nb = 2.5\nc = true\nd = 'x'\ne = 1979-05-27\nf = [1, 'a']\ng = 2.0\nh = nan\ni = inf\n")
    assert top.integer("a") == 1 and top.number("b") == 2.5 and top.boolean("c") is True
    assert top.count("g") == 2 and top.number("i", allow_inf=True) == float("inf")
    assert top.number("missing", None) is None and top.string("nope", "dflt") == "dflt"
    for call, message in [
        (lambda: top.integer("b"), "b: expected an integer, got a number 2.5"),
        (lambda: top.number("c"), "c: expected a number, got a boolean True"),
        (lambda: top.number("d"), "d: expected a number, got a string 'x'"),
        (lambda: top.number("e"), "e: expected a number, got a TOML date datetime.date(1979, 5, 27)"),
        (lambda: top.string("a"), "a: expected a string, got an integer 1"),
        (lambda: top.boolean("a"), "a: expected true or false, got an integer 1"),
        (lambda: top.numbers("f"), "f[1]: expected a number, got a string 'a'"),
        (lambda: top.strings("f"), "f: expected an array of strings"),
        (lambda: top.number("h"), "h: expected a finite number, got nan"),
        (lambda: top.number("i"), "i: expected a finite number, got inf"),
        (lambda: top.integer("a", minimum=2), "a: must be at least 2, got 1"),
        (lambda: top.count("b"), "b: must be a whole number, got 2.5"),
        (lambda: top.table("a"), "doc.toml: [a]: expected a table, got an integer 1 (line 1)"),
    ]:
        with pytest.raises(ScenarioError) as err:
            call()
        assert message in str(err.value), str(err.value)
    rich = parse_toml("x = true\ny = [1, 2]\n", "m.toml", MappingError, describe=describe_rich)
    with pytest.raises(MappingError, match=r"x: expected a number, got a boolean \(true\) \(line 1\)$"):
        rich.number("x")
    with pytest.raises(MappingError, match=r"y: expected a string, got an array of 2 \(line 2\)$"):
        rich.string("y")


def test_text_is_checked_for_control_characters() -> None:
    top = _top('a = "ok\\u001b[2J"\nb = "two\\nlines"\nc = ["x", "y\\u0007"]\n')
    with pytest.raises(ScenarioError, match=r"a: text 'ok\\x1b\[2J' contains the control character U\+001B"):
        top.string("a")
    with pytest.raises(ScenarioError, match="U\\+000A"):
        top.string("b")
    assert top.string("b", multiline=True) == "two\nlines"
    with pytest.raises(ScenarioError, match=r"c\[1\]: text 'y\\x07' contains the control character"):
        top.strings("c")
    with pytest.raises(ScenarioError, match=r"\[top level\] a: label .* may only contain"):
        top.checked("a", top.data["a"], check_label, "label")


def test_matrices_diagonals_and_spans() -> None:
    top = _top(
        "d = [1.0, 2.0]\nm = [[2.0, 1.0], [1.0, 2.0]]\nasym = [[1.0, 2.0], [0.0, 1.0]]\n"
        "neg = [[1.0, 2.0], [2.0, 1.0]]\n"
        "ragged = [[1.0, 2.0], [1.0]]\nmixed = [1.0, [2.0]]\ns = [[0.0, 1.0], [2.0, 1.5]]\n"
    )
    assert top.diagonal_or_matrix("d") == (1.0, 2.0)
    assert top.matrix("d", 2, positive_definite=True) == ((1.0, 0.0), (0.0, 2.0))
    assert top.matrix("m", positive_definite=True) == ((2.0, 1.0), (1.0, 2.0))
    assert np.linalg.eigvalsh(np.array(top.matrix("m"))).min() > 0
    for key, kwargs, message in [
        ("d", {"size": 3, "order": "(state order: a, b, c)"}, "d: expected 3 diagonal entries (state order: a, b, c)"),
        ("m", {"size": 3}, "m: expected a 3 x 3 matrix, got 2 rows"),
        ("asym", {"symmetric": True}, "asym: the matrix is not symmetric"),
        ("neg", {"positive_definite": True}, "neg: the matrix is not positive definite"),
        ("ragged", {}, "ragged: row 2 has 1 entries; a 2 x 2 matrix needs 2 (square)"),
        ("mixed", {}, "mixed: mixes numbers and rows"),
    ]:
        with pytest.raises(ScenarioError) as err:
            top.matrix(key, **kwargs)  # type: ignore[arg-type]
        assert message in str(err.value), str(err.value)
    with pytest.raises(ScenarioError, match=r"s\[1\]: end 1\.5 s is not after start 2\.0 s \(line 7\)"):
        top.spans("s")


def test_wrap_names_the_key_of_a_library_error() -> None:
    top = _top("model = 'x'\n")

    def build() -> None:
        raise DriveObsError("unknown machine 'x'")

    with pytest.raises(ScenarioError, match=r"^doc\.toml: \[top level\] model: unknown machine 'x' \(line 1\)$"):
        top.wrap("model", build)
    with pytest.raises(ScenarioError, match=r"^own$"):
        top.wrap("model", lambda: (_ for _ in ()).throw(ScenarioError("own")))


def test_read_toml_refuses_missing_large_binary_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(MappingError, match=r"nope\.toml: no such mapping file$"):
        read_toml(tmp_path / "nope.toml", "mapping file", MappingError)
    big = tmp_path / "big.toml"
    big.write_text("a = 1\n" * 100, encoding="utf-8")
    with pytest.raises(MappingError, match=r"big\.toml: the mapping file has 600 bytes, more than 100$"):
        read_toml(big, "mapping file", MappingError, max_bytes=100)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"a = 1\nb = '\xfc'\n")
    with pytest.raises(MappingError) as err:
        read_toml(binary, "mapping file", MappingError)
    assert str(err.value) == f"{binary}: line 2: the mapping file is not UTF-8 text (byte 0xfc); save it as UTF-8"
    bad = tmp_path / "bad.toml"
    bad.write_text("[a\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"bad\.toml: not valid TOML"):
        read_toml(bad, "scenario file", ScenarioError)
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n", encoding="utf-8")
    with pytest.raises(
        ScenarioError, match=r"deep\.toml: not a valid TOML document \(arrays or tables nested too deeply\)"
    ):
        read_toml(deep, "scenario file", ScenarioError)
    good = tmp_path / "good.toml"
    good.write_text("[x]\ny = 2\n", encoding="utf-8")
    tab = read_toml(good, "scenario file", ScenarioError).table("x")
    assert tab.integer("y") == 2
    with pytest.raises(ScenarioError, match=r"good\.toml: \[x\] y: expected a string, got an integer 2 \(line 2\)$"):
        tab.string("y")


def test_a_table_that_is_not_a_table_is_refused() -> None:
    top = _top("plant = 3\nwindows = [1, 2]\n")
    with pytest.raises(ScenarioError, match=r"\[plant\]: expected a table, got an integer 3 \(line 1\)"):
        top.table("plant")
    with pytest.raises(ScenarioError, match=r"\[top level\] windows: expected an array of tables \(\[\[windows\]\]\)"):
        top.tables("windows")


def test_hostile_keys_are_shown_escaped() -> None:
    top = _top('"x\\u001b[2J" = 1\n"../y" = 2\n')
    with pytest.raises(ScenarioError) as err:
        top.done()
    text = str(err.value)
    assert "\x1b" not in text and "'x\\x1b[2J': unknown key (this table takes no keys) (line 1)" in text
    top.raw("x\x1b[2J")
    with pytest.raises(ScenarioError, match=r"\[top level\] \.\./y: unknown key \(allowed: 'x\\x1b\[2J'\)"):
        top.done()


def test_the_line_scanner_survives_nesting_deeper_than_the_recursion_limit() -> None:
    text = "a = 1\nb = " + "[" * 5000 + "]" * 5000 + "\n"
    lines = toml_lines(text)
    assert lines[("a",)] == 1 and lines[("b",)] == 2 and lines[("b", 0, 0)] == 2


def test_a_float_hook_sees_the_literals() -> None:
    class RefusedError(Exception):
        pass

    def strict(text: str) -> float:
        if len(text) > 8:
            raise RefusedError(text)
        return float(text)

    top = parse_toml("a = 1.5\n", "doc.toml", ScenarioError, parse_float=strict)
    assert top.number("a") == 1.5
    with pytest.raises(RefusedError, match=r"1\.00000000001"):
        parse_toml("a = 1.00000000001\n", "doc.toml", ScenarioError, parse_float=strict)
