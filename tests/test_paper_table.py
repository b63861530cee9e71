"""The table of the paper's results (``driveobs.studies.paper.analysis.RESULTS``) and how ``driveobs paper`` counts it:
a result is *derived* only when the engine derives it; checks of definitions are counted apart; a misprint is
only the entries the table declares, and any other difference is a mismatch."""

from __future__ import annotations

import dataclasses

import pytest
import sympy as sp

from driveobs.model import Model
from driveobs.studies.paper import reference
from driveobs.studies.paper.analysis import DC_RESULTS, RESULTS, Counts, evaluate

ROWS = {r.key: r for r in RESULTS}
SYNCHRONOUS = ("wrsm", "hesm", "ipmsm", "spmsm", "syrm")


def test_table_keys_kinds_and_declared_misprints() -> None:
    assert len(ROWS) == len(RESULTS)
    assert all(r.note for r in RESULTS if r.kind == "definition")  # each says what it checks
    for mach in SYNCHRONOUS:
        # the vector against the paper's definition is a check of definitions; the vector is verified by the
        # identity of the engine's determinant of the same machine, a derived result
        assert ROWS[f"{mach}_vector"].kind == "definition"
        ident = ROWS[f"{mach}_identity"]
        assert ident.kind == "derived" and ident.machine == mach
    assert ROWS["im_scaled_model"].kind == "definition"
    assert {k for k, r in ROWS.items() if r.misprint} == {"series_dc_matrix", "im_matrix_y2"}


def test_dc_rows_are_counted_by_kind() -> None:
    results = [evaluate(r) for r in DC_RESULTS]
    counts = Counts.of(results)
    assert counts == Counts(
        derived=5, matched=4, misprints=1, definition_checks=1, definitions_agreeing=1, mismatches=0
    )
    assert counts.summary().startswith("5 results derived: 4 matched, 1 paper misprints; 1 checks of definitions")
    kalman = next(r for r in results if r.row.key == "pm_dc_kalman")
    assert "rank 3 of 3" in kalman.note


def test_a_wrong_print_is_a_mismatch_and_counted() -> None:
    row = dataclasses.replace(ROWS["pm_dc_determinant"], printed=lambda m: 2 * reference.pm_dc_determinant(m))
    r = evaluate(row)
    assert r.status == "MISMATCH" and Counts.of([r]).mismatches == 1 and Counts.of([r]).matched == 0
    check = dataclasses.replace(ROWS["pm_dc_kalman"], printed=lambda m: reference.pm_dc_matrix(m).T)
    assert Counts.of([evaluate(check)]) == Counts(0, 0, 0, 1, 0, 1)


def test_a_misprint_is_exactly_the_declared_entries() -> None:
    row = ROWS["series_dc_matrix"]
    assert evaluate(row).status == "paper misprint"
    assert evaluate(dataclasses.replace(row, misprint=((3, 2),))).status == "MISMATCH"

    def two_wrong(m: Model) -> sp.Matrix:
        out = reference.series_dc_matrix(m).copy()
        out[0, 1] = sp.Integer(1)
        return out

    assert evaluate(dataclasses.replace(row, printed=two_wrong)).status == "MISMATCH"
    # a misprint declared where the print is right is a mismatch too
    assert evaluate(dataclasses.replace(ROWS["pm_dc_matrix"], misprint=((1, 1),))).status == "MISMATCH"


def test_the_declared_comparison_is_checked() -> None:
    with pytest.raises(TypeError, match="pm_dc_determinant"):
        evaluate(dataclasses.replace(ROWS["pm_dc_determinant"], by="entries"))


def test_the_report_is_typed_and_serialised_by_one_path() -> None:
    import json

    from driveobs.studies.paper import PaperReport

    results = tuple(evaluate(r) for r in DC_RESULTS)
    report = PaperReport(results, (), 1.23456)
    assert dataclasses.is_dataclass(report) and report.counts == Counts.of(list(results))
    data = json.loads(json.dumps(report.to_json()))
    assert data["counts"] == dataclasses.asdict(report.counts) and data["summary"] == report.summary
    assert [d["key"] for d in data["results"]] == [r.key for r in DC_RESULTS]
    assert [d["status"] for d in data["results"]] == [r.status for r in results]
    assert data["total_seconds"] == 1.235 and data["generic_ranks"] == []
    md = report.to_markdown()
    assert all(r.equation in md for r in DC_RESULTS)
    with pytest.raises(dataclasses.FrozenInstanceError):
        report.total_seconds = 0.0  # type: ignore[misc]
