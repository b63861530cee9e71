"""Typed summaries: frozen dataclasses with one path to JSON (driveobs.jsonfile.json_safe)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from driveobs.jsonfile import OMIT_IF_NONE, json_safe, write_json
from driveobs.studies.scenario import ScenarioSummary, load_scenario, scenario_summary


@dataclass(frozen=True)
class _Inner:
    value: float
    sources: list[str] = field(metadata={"json_name": "from"})


@dataclass(frozen=True)
class _Outer:
    name: str
    inner: dict[str, _Inner]
    optional: int | None = field(default=None, metadata=OMIT_IF_NONE)
    kept: int | None = None


def test_dataclasses_become_objects_in_field_order(tmp_path: Path) -> None:
    s = _Outer("x", {"a": _Inner(np.float64(math.nan), ["true"]), "b": _Inner(2.0, [])})
    assert json_safe(s) == {
        "name": "x",
        "inner": {"a": {"value": None, "from": ["true"]}, "b": {"value": 2.0, "from": []}},
        "kept": None,
    }
    assert list(json_safe(_Outer("y", {}, optional=3))) == ["name", "inner", "optional", "kept"]
    path = write_json(tmp_path / "s.json", s)
    assert json.loads(path.read_text(encoding="utf-8"))["inner"]["b"]["from"] == []


def test_the_scenario_summary_is_typed_and_compacts_diagonal_tunings() -> None:
    sc = load_scenario("im-zero-frequency")
    summary = scenario_summary(sc)
    assert isinstance(summary, ScenarioSummary)
    data = json_safe(summary)
    assert list(data) == ["plant", "ekf"] and data["plant"]["Ts_s"] == sc.plant.Ts
    for e in sc.ekfs:
        js = data["ekf"][e.label]
        assert js["states"] == list(e.model.state_names) and js["tuning"] == e.tuning
        for tu in e.tunings:
            q = js["tunings"][tu.name]["Q"]
            full = np.array(tu.Q)
            if np.count_nonzero(full - np.diag(np.diag(full))) == 0:
                assert q == list(np.diag(full))  # a diagonal matrix is written as its diagonal
            else:
                assert np.array_equal(np.array(q), full)
        assert ("per sample" in js["Q_convention"]) == (e.used.q_kind == "discrete")
