"""Mapping files: a refusal names the file, the table, the key and the key's line (driveobs.tomltable)."""

from __future__ import annotations

from pathlib import Path

import pytest

from driveobs.errors import MappingError
from driveobs.io import RecordingMapping

MAP = """\
# bench log of 2024-01-02
[file]
format = "csv"

[time]
column = "time_us"
unit = "us"

[signals.i_s]
phases = ["ia", "ib", "ic"]
unit = "mA"

[signals.theta]
column = "enc"
unit = "count"
counts_per_revolution = 4096
mechanical = true
pole_pairs = 2
"""


def _line(text: str, start: str) -> int:
    return next(i + 1 for i, line in enumerate(text.splitlines()) if line.startswith(start))


@pytest.mark.parametrize(
    ("old", "new", "key", "message"),
    [
        ("pole_pairs = 2", "pole_pairs = 2.5", "pole_pairs", "[signals.theta] pole_pairs: must be a whole number"),
        ('unit = "mA"', 'unit = "mA"\nscale = true', "scale", "[signals.i_s] scale: expected a number, got a boolean"),
        ('format = "csv"', 'format = "csv"\ndelimter = ";"', "delimter", "[file] delimter: unknown key (allowed: "),
        ('unit = "us"', 'unit = "us"\ntolerance = 0.7', "tolerance", "[time] tolerance: must be in [0, 0.5)"),
        ('"ic"]', '"ic"]\nto = ["i_sa", "1x"]', "to", "[signals.i_s] to: channel name: name '1x'"),
    ],
)
def test_a_refused_key_is_named_with_its_line(old: str, new: str, key: str, message: str) -> None:
    text = MAP.replace(old, new)
    with pytest.raises(MappingError) as err:
        RecordingMapping.from_toml(text, source="map.toml")
    shown = str(err.value)
    assert shown.startswith(f"map.toml: {message}"), shown
    assert shown.endswith(f"(line {_line(text, key + ' =')})"), shown


def test_a_missing_key_gives_the_line_of_its_table(tmp_path: Path) -> None:
    path = tmp_path / "map.toml"
    path.write_text(MAP.replace("mechanical = true\n", ""), encoding="utf-8")
    with pytest.raises(MappingError) as err:
        RecordingMapping.load(path)
    assert str(err.value).startswith(f"{path}: [signals.theta] mechanical: missing")
    assert str(err.value).endswith(f"(line {_line(MAP, '[signals.theta]')})")
