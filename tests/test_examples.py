"""The gallery: every ``examples/*.py`` runs (with ``--small``) in a fresh process, writes what it says,
and shows what its docstring claims.

Each script is short (about 60 lines), its docstring says what it shows and which section of the paper,
and it writes its figures into the folder given as its argument. The physics each one claims is checked
on what it wrote (``summary.json``, ``map.json``, its printed lines), not on the figures' pixels alone.
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))
MAX_LINES = 65


def _own_machine(out: Path, stdout: str) -> None:
    assert (out / "my_series_dc.toml").is_file()
    assert "generic rank 3 of 3 (observable)" in stdout
    assert re.search(r"observability not guaranteed where: i_a = 0", stdout)


def _wrsm(out: Path, stdout: str) -> None:
    windows = json.loads((out / "summary.json").read_text())["windows"]
    start = [w for w in windows.values() if w["t"][1] <= 1.0]  # standstill before the first injection
    late = [w for w in windows.values() if w["t"][0] >= 1.3 and w["t"][1] <= 1.5]  # 0.3 s into it
    assert start and late
    assert all(w["errors"]["ekf"]["theta"]["rms"] > 0.5 for w in start)
    assert all(w["errors"]["ekf"]["theta"]["rms"] < 1e-3 for w in late)


def _im(out: Path, stdout: str) -> None:
    from driveobs import get_machine

    info = json.loads((out / "map.json").read_text())["info"]
    p = get_machine("im").parameter_values
    expected = -2 * p["R_r"] / (3 * p["p"] * info["psi_rd"] ** 2)
    assert info["unobservability_line"]["slope"] == pytest.approx(expected, rel=1e-12)
    assert "im_paper: omega_e = -R_r/(p*psi_rd**2) * T_m" in stdout


def _estimate(out: Path, stdout: str) -> None:
    filt = json.loads((out / "summary.json").read_text())["metrics"]["filters"]["ekf"]
    cores = filt["unobservable_cores"]
    assert cores
    assert all(c["theta_error_mean_abs"] > 3 * filt["observable"]["theta_error_rms"] for c in cores)


def _monitor(out: Path, stdout: str) -> None:
    found = re.search(r"flag raised during ([\d.]+) s; injection on during ([\d.]+) s; spans \[(.+)\]", stdout)
    assert found, stdout
    raised, injected = float(found.group(1)), float(found.group(2))
    assert 0 < raised < injected  # the injection lowers the flag at once, and runs until the shaft moves


def _sweep(out: Path, stdout: str) -> None:
    summary = json.loads((out / "sweep" / "summary.json").read_text())
    assert summary["runs"] == 6
    assert list((out / "sweep" / "runs").rglob("*.parquet"))


def _codegen(out: Path, stdout: str) -> None:
    assert (out / "wrsm.c").is_file() and (out / "wrsm.h").is_file()
    assert "flag raised at standstill" in stdout or "no C compiler" in stdout


CHECKS: dict[str, Callable[[Path, str], None]] = {
    "own_machine": _own_machine,
    "wrsm_field_injection": _wrsm,
    "im_unobservability_line": _im,
    "estimate_recording": _estimate,
    "monitor_control_loop": _monitor,
    "sweep": _sweep,
    "codegen_c": _codegen,
}


def test_every_example_is_short_documented_and_checked() -> None:
    assert SCRIPTS
    for script in SCRIPTS:
        text = script.read_text()
        doc = ast.get_docstring(ast.parse(text))
        assert doc and re.search(r"\bsections? \d", doc), f"{script.name}: the docstring names no paper section"
        assert "OUT" in doc, f"{script.name}: the docstring does not say where the figures go"
        assert len(text.splitlines()) <= MAX_LINES, f"{script.name}: longer than {MAX_LINES} lines"
        assert script.stem in CHECKS, f"{script.name}: no check of what it shows in tests/test_examples.py"


def _png_ok(path: Path) -> None:
    from PIL import Image

    with Image.open(path) as im:
        pixels = np.asarray(im.convert("L"), dtype=np.float64)
    assert min(pixels.shape) > 100 and pixels.std() > 5.0, f"{path}: blank or tiny"


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS, ids=[s.stem for s in SCRIPTS])
def test_example_runs_and_shows_what_it_says(script: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, str(script), str(out), "--small"], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    for png in out.rglob("*.png"):
        _png_ok(png)
    if script.stem not in ("codegen_c",):
        assert list(out.rglob("*.png")), f"{script.name} wrote no figure"
    CHECKS[script.stem](out, proc.stdout)
