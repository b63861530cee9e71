"""The command line: JSON contract of ``analyze``, refused input, ``machines``, ``export``, ``paper``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import sympy as sp

from driveobs.cli import main
from driveobs.machines import get_machine


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_analyze_json_contract(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(
        capsys,
        "analyze",
        "series_dc",
        "--format",
        "json",
        "--at",
        "i_a=0",
        "--at",
        "Omega=10",
        "--at",
        "T_l=1",
        "--at",
        "v=5",
    )
    assert code == 0
    data = json.loads(out)
    for key in (
        "model",
        "states",
        "outputs",
        "n",
        "order",
        "rows",
        "rank",
        "observable",
        "determinant",
        "conditions",
        "rank_at",
        "order_at",
        "sigma_min",
        "condition_number",
    ):
        assert key in data
    assert data["rank"] == 3 and data["observable"] is True
    assert data["rank_at"] == 2 and data["sigma_min"] < 1e-12  # i_a = 0: the singular set
    assert data["conditions"][0] == "i_a = 0"
    m = get_machine("series_dc")
    det = sp.sympify(data["determinant"], locals=m.symbol_map)
    i_a, K, J, L = m.syms("i_a K J L")
    assert sp.simplify(det + K**2 * i_a**2 / (J * L**2)) == 0


def test_analyze_partial_rows_gives_rotor_frame_determinant(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(
        capsys, "analyze", "spmsm", "--rows", "i_sa:0", "i_sb:0", "i_sa:1", "i_sb:1", "--format", "json"
    )
    assert code == 0
    data = json.loads(out)
    m = get_machine("spmsm")
    dq = sp.sympify(data["determinant_rotor_frame"], locals=m.symbol_map)
    omega, psi_r, L_0 = m.syms("omega psi_r L_0")
    assert sp.simplify(dq - omega * psi_r**2 / L_0**2) == 0
    assert "omega = 0" in data["conditions"]


def test_analyze_text_and_latex(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "analyze", "im", "--format", "text")
    assert code == 0 and "generic rank 6 of 6" in out and "arctan" in out
    code, out, _ = _run(capsys, "analyze", "pm_dc", "--format", "latex")
    assert code == 0 and "\\Delta" in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["analyze", "nosuch"], "unknown machine 'nosuch'"),
        (["analyze", "series_dc", "--at", "i_a=1", "--at", "Omega=2", "--at", "v=1"], "state 'T_l'"),
        (["analyze", "series_dc", "--at", "i_a"], "expected name=value"),
        (["analyze", "series_dc", "--at", "i_a=abc"], "'abc' is not a number"),
        (["analyze", "series_dc", "--rows", "i_x:1"], "'i_x' is not an output"),
        (["analyze"], "name a library model"),
    ],
)
def test_refused_input_is_one_line_and_exit_2(
    capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    code, out, err = _run(capsys, *args)
    assert code == 2 and out == ""
    assert err.startswith("driveobs: error:") and message in err and err.count("\n") == 1


def test_model_file_and_export_round_trip(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "wrsm.toml"
    assert main(["export", "wrsm", "--out", str(path)]) == 0
    code, out, _ = _run(capsys, "analyze", "--model-file", str(path), "--format", "json")
    assert code == 0 and json.loads(out)["rank"] == 5


def test_machines_lists_parameters_with_units(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "machines", "--format", "json")
    data = {d["name"]: d for d in json.loads(out)}
    assert code == 0 and {"wrsm", "im", "series_dc", "hesm", "syrm"} <= set(data)
    r_s = next(p for p in data["im"]["parameters"] if p["name"] == "R_s")
    assert r_s == {"name": "R_s", "value": 2.8e-3, "unit": "ohm", "description": "stator resistance"}


def test_paper_command_derives_everything(tmp_path: Path) -> None:
    """`driveobs paper` in a fresh process: every result derived; only the two known misprints differ."""
    out = subprocess.run(
        [sys.executable, "-m", "driveobs.cli", "paper", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    data = json.loads((tmp_path / "analysis.json").read_text())
    status = {r["key"]: r["status"] for r in data["results"]}
    assert {k for k, v in status.items() if v != "matched"} == {"series_dc_matrix", "im_matrix_y2"}
    assert all(v in ("matched", "paper misprint") for v in status.values())
    md = (tmp_path / "analysis.md").read_text()
    assert "delta_wrsm" in md and "$$" in md and "paper misprint" in md
    ranks = {r["machine"]: r for r in data["generic_ranks"]}
    assert ranks["im"]["rank"] == 6 and ranks["spmsm"]["rank"] == 4


def test_analyze_arithmetic_and_parameters_options(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(
        capsys, "analyze", "wrsm", "--arithmetic", "rational", "--parameters", "model", "--format", "json"
    )
    data = json.loads(out)
    assert code == 0 and data["rank_method"] == "exact rational" and data["rank"] == 5
    code, _, err = _run(capsys, "analyze", "wrsm", "--tol", "0")
    assert code == 2 and "--tol" in err
