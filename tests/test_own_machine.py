"""The README's "your own machine" walk-through, run as written: export a library model, give the user's
parameters in a file, analyse the model file, and run the EKF on a recording with those parameters.

The shipped WRSM bench log was made by a "machine" whose parameters differ from the appendix values
(``driveobs.studies.benchlike.WRSM_SPEC.mismatch``); with those values given through ``--params`` the filter's
model is the machine's, and where the drive is observable its speed and position errors must fall.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from driveobs.cli import main
from driveobs.machines import get_machine
from driveobs.studies.benchlike import WRSM_SPEC

ROOT = Path(__file__).resolve().parents[1]
REC = ROOT / "examples" / "recordings"
CFG = ROOT / "examples" / "configs"


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _speed_error(folder: Path, t0: float, t1: float) -> float:
    est = pd.read_parquet(folder / "ekf" / "estimates.parquet")
    rec = pd.read_parquet(folder / "recording.parquet")
    m = (est.t >= t0) & (est.t < t1)
    true = np.interp(est.t[m], rec.t, rec.omega)
    return float(np.sqrt(np.mean((est.omega[m] - true) ** 2)))


def test_export_params_analyze_estimate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model_file = tmp_path / "my_wrsm.toml"
    assert _run(["export", "wrsm", "--out", model_file], capsys)[0] == 0
    library = get_machine("wrsm").parameter_values
    mine = {k: v * (1.0 + WRSM_SPEC.mismatch.get(k, 0.0)) for k, v in library.items()}
    params = tmp_path / "my_params.toml"
    params.write_text("[parameters]\n" + "".join(f"{k} = {v!r}\n" for k, v in mine.items()), encoding="utf-8")

    code, out, err = _run(["analyze", "--model-file", model_file, "--params", params], capsys)
    assert code == 0, err
    assert "generic rank 5 of 5 (observable)" in out
    assert "omega_O" in out  # the machine condition, derived from the file's [flux] table

    common = [
        REC / "wrsm_bench.parquet",
        "--mapping",
        REC / "wrsm_bench.toml",
        "--model-file",
        model_file,
        "--config",
        CFG / "wrsm-6.1.toml",
        "--no-figures",
    ]
    assert _run(["estimate", *common, "--out", tmp_path / "library"], capsys)[0] == 0
    code, _, err = _run(["estimate", *common, "--params", params, "--out", tmp_path / "mine"], capsys)
    assert code == 0, err
    summary = json.loads((tmp_path / "mine" / "summary.json").read_text())
    used = {p["name"]: p for p in summary["parameters"]}
    for k, v in mine.items():
        assert used[k]["value"] == pytest.approx(v, rel=1e-12)
        assert used[k]["source"] == "--params"
    # the machine's own parameters remove the speed bias of the mismatched model where it is observable
    assert _speed_error(tmp_path / "mine", 0.0, 2.5) < 0.2 * _speed_error(tmp_path / "library", 0.0, 2.5)
