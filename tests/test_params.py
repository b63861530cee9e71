"""``--params FILE.toml`` and ``--param NAME=VALUE``: every refusal names the file (or the item), the table,
the key and its line; the ``[parameters]`` grammar is the model files' (``value``, ``unit``,
``description``, ``constraint``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from driveobs.errors import ParameterError
from driveobs.modelfile import PARAMETER_KEYS, model_from_toml
from driveobs.params import read_parameter_options


def _read(tmp_path: Path, text: str) -> dict[str, tuple[float, str]]:
    path = tmp_path / "p.toml"
    path.write_text(text, encoding="utf-8")
    return {name: (value, unit) for name, value, _, unit in read_parameter_options([], [str(path)]).values}


def test_a_parameter_file_reads_the_model_files_grammar(tmp_path: Path) -> None:
    text = '[parameters]\nR = 0.5\nL = { value = 0.01, unit = "H", constraint = "positive", description = "L" }\n'
    assert _read(tmp_path, text) == {"R": (0.5, ""), "L": (0.01, "H")}
    model = model_from_toml(
        '[model]\nname = "rl"\nstates = ["i"]\ninputs = ["v"]\n[dynamics]\ni = "(v - R*i)/L"\n[outputs]\ni = "i"\n'
        + text
    )
    assert [(p.name, p.value, p.unit) for p in model.parameters] == [("R", 0.5, ""), ("L", 0.01, "H")]
    assert PARAMETER_KEYS == ("value", "unit", "description", "constraint")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[parameters]\nR = 1.0\n\nL = 'x'\n", r"\[parameters\] L: expected a number, got str 'x' \(line 4\)"),
        (
            "[parameters]\nR = { value = 1.0, colour = 2 }\n",
            r"\[parameters.R\] colour: unknown key 'colour'.*\(line 2\)",
        ),
        ("[parameters]\nR = { unit = 'ohm' }\n", r"\[parameters.R\] value: is required \(line 2\)"),
        ("[parameters]\nR = { value = 1, constraint = 'big' }\n", r"constraint: must be one of 'real', 'positive'"),
        ("[parameters]\nR = { value = 1, description = 3 }\n", r"description: expected a string, got int 3"),
        ("[parameters]\nR = nan\n", r"\[parameters\] R: expected a finite number"),
        ("\n[more]\nR = 1.0\n", r"\[more\]: unknown table .* \(line 2\)"),
        ("# nothing\n", r"no \[parameters\] table"),
        ("[parameters]\nR = [1\n", r"not valid TOML"),
    ],
)
def test_a_bad_parameter_file_is_refused_with_its_line(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ParameterError, match=message) as info:
        _read(tmp_path, text)
    assert str(info.value).startswith(str(tmp_path / "p.toml"))


def test_a_missing_file_and_a_bad_item(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="no such parameter file"):
        read_parameter_options([], [str(tmp_path / "none.toml")])
    for item, message in (("R", "expected NAME=VALUE"), ("R=abc", "'abc' is not a number"), ("R=inf", "finite")):
        with pytest.raises(ParameterError, match=message):
            read_parameter_options([item], [])
    given = read_parameter_options([" R = 2 "], [])
    assert given.values == (("R", 2.0, "--param", ""),)
