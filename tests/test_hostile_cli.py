"""Hostile and broken input at the command line (issue 8) and the user's parameters (issue 9).

Labels that become files or folders, configuration values of the wrong type, output folders that are files
or hold the inputs, Ctrl-C, argparse's usage text, a math domain error at an ``--at`` point, and
``--param``/``--params``: each is refused with one line ``driveobs: error: ...`` (exit 2) naming the file,
the table and the text, *before* anything is written.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from driveobs.atomic import OutputError, atomic_path, write_text
from driveobs.cli import main
from driveobs.errors import DriveObsError
from driveobs.io import read_recording_report
from driveobs.machines import get_machine
from driveobs.model import Model
from driveobs.modelfile import model_from_toml
from driveobs.outdir import check_output_folder
from driveobs.params import ParameterError, apply_parameters, read_parameter_options
from driveobs.studies.estimate import EstimateConfig, EstimateError, builtin_machines, config_template, default_config
from driveobs.studies.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
REC = ROOT / "examples" / "recordings"
SCENARIOS = ROOT / "src" / "driveobs" / "scenarios"

HOSTILE_LABELS = ["../../x", "/tmp/abs", "summary.json", "recording.parquet", "x" * 300, "a\x00b", "a\x1b[31mb", ""]


def _cli(capsys: pytest.CaptureFixture[str], *args: Any) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _one_line_error(code: int, err: str) -> None:
    assert code == 2, err
    assert err.startswith("driveobs: error: ") and err.count("\n") == 1, err


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.exists() else []


@pytest.fixture(scope="module")
def small_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first 0.6 s of the WRSM bench recording, as a native Parquet file (no mapping needed)."""
    rec, _ = read_recording_report(REC / "wrsm_bench.parquet", REC / "wrsm_bench.toml")
    path = tmp_path_factory.mktemp("rec") / "small.parquet"
    rec.window(float(rec.t[0]), float(rec.t[0]) + 0.6).save_parquet(path)
    return path


def _wrsm_config(**filter_keys: str) -> str:
    lines = [
        "[analysis]",
        'machine = "wrsm"',
        "[monitor]",
        'derivatives = "filter"',
        "[[filter]]",
        'label = "ekf"',
        "Ts = 1e-4",
        "Q = [1.0, 1.0, 1.0, 200.0, 5.0]",
        "R = [1.0, 1.0, 1.0]",
        "P0 = [1.0, 1.0, 1.0, 100.0, 10.0]",
        'x0 = { i_sa = "measured", i_sb = "measured", i_f = "measured", omega = 0.0, theta = 0.0 }',
    ]
    for key, value in filter_keys.items():
        lines = [ln for ln in lines if not ln.startswith(f"{key} =")] + [f"{key} = {value}"]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------- labels
@pytest.mark.parametrize("label", HOSTILE_LABELS)
def test_estimate_filter_labels_are_refused_where_read(label: str) -> None:
    toml_label = json.dumps(label)  # a TOML basic string (escapes for NUL and ESC)
    with pytest.raises(DriveObsError) as info:
        EstimateConfig.from_toml(_wrsm_config(label=toml_label), source="cfg.toml")
    msg = str(info.value)
    assert msg.startswith("cfg.toml: [[filter]] #1 label") and "\n" not in msg and "\x1b" not in msg
    assert "\x00" not in msg


def test_estimate_bad_label_writes_nothing(
    tmp_path: Path, small_recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(_wrsm_config(label='"../../escape"'))
    out = tmp_path / "out"
    code, _, err = _cli(capsys, "estimate", small_recording, "--machine", "wrsm", "--config", cfg, "--out", out)
    _one_line_error(code, err)
    assert "[[filter]] #1 label" in err and "'../../escape'" in err
    assert not out.exists() and not (tmp_path.parent / "escape").exists()


def _scenario_copy(tmp_path: Path, name: str, edit: tuple[str, str]) -> Path:
    text = (SCENARIOS / "wrsm-standstill-hf.toml").read_text()
    assert edit[0] in text
    path = tmp_path / name
    path.write_text(text.replace(edit[0], edit[1], 1))
    return path


def test_scenario_labels_and_figure_files_are_refused(tmp_path: Path) -> None:
    text = (SCENARIOS / "wrsm-standstill-hf.toml").read_text()
    fig = next(ln for ln in text.splitlines() if ln.startswith("file = "))
    for hostile in ("../../x", "summary.json", "a" * 300):
        path = _scenario_copy(tmp_path, "s.toml", (fig, f"file = {json.dumps(hostile)}"))
        with pytest.raises(ScenarioError, match=r"s\.toml: \[figures\[0\]\] file: "):
            load_scenario(path)
    ekf = next(ln for ln in text.splitlines() if ln.startswith("[ekf."))
    label = ekf.removeprefix("[ekf.").split("]")[0].split(".")[0]
    bad = text.replace(f"[ekf.{label}", '[ekf."../x"')
    path = tmp_path / "s2.toml"
    path.write_text(bad)
    with pytest.raises(ScenarioError, match=r"s2\.toml: \[ekf\] \.\./x: "):
        load_scenario(path)
    stem = tmp_path / "bad name!.toml"
    stem.write_text(text)
    with pytest.raises(ScenarioError, match="the scenario name"):
        load_scenario(stem)


# ---------------------------------------------------------------------------------------------- config values
@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        ({"Q": "[[1.0, 0.0], [0.0]]"}, "[[filter]] 'ekf' Q: row 2 has 1 entries"),
        ({"Ts": "true"}, "[[filter]] 'ekf' Ts: expected a number, got a boolean"),
        ({"Ts": "1979-05-27T07:32:00Z"}, "[[filter]] 'ekf' Ts: expected a number, got a TOML datetime"),
        ({"note": "1979-05-27"}, "[[filter]] 'ekf' note: expected a string, got a TOML date"),
        ({"x0_offset": '{ nosuch = "measured" }'}, "x0_offset.nosuch: expected a number"),
        ({"method": '"rk5"'}, "[[filter]] 'ekf' method: one of 'euler', 'rk4'"),
        ({"colour": "1"}, "[[filter]] #1] colour: unknown key"),
        ({"outputs": '["i_sa", "i_sa"]'}, "outputs: an output is listed twice"),
    ],
)
def test_config_values_are_checked(edit: dict[str, str], expected: str) -> None:
    with pytest.raises(EstimateError) as info:
        EstimateConfig.from_toml(_wrsm_config(**edit), source="cfg.toml")
    assert str(info.value).startswith("cfg.toml: ") and expected in str(info.value), str(info.value)


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ('machine = "wrsm"', 'machine = "wrsm"\nsettle = -0.5', "[analysis] settle: must not be negative"),
        ('machine = "wrsm"', 'machine = "wrsm"\nstart = true', "[analysis] start: expected a number, got a bool"),
        ('machine = "wrsm"', 'machine = "wrsm"\nreference = 1', "[analysis] reference: expected a string"),
        ('derivatives = "filter"', "tau = 1979-05-27T07:32:00", "[monitor] tau: expected a number, got a TOML date"),
        ('derivatives = "filter"', "derivatives = 3", "[monitor] derivatives: expected a string"),
        ('derivatives = "filter"', "tau = -1.0", "[monitor] tau: must be positive"),
        ("[[filter]]", "[paper]\ndate = 1979-05-27\n[[filter]]", "[paper].date: a TOML date is not allowed here"),
        ("[[filter]]", "[typo]\n[[filter]]", "[top level] typo: unknown key"),
    ],
)
def test_config_tables_are_checked(old: str, new: str, expected: str) -> None:
    base = _wrsm_config()
    assert old in base
    with pytest.raises(EstimateError) as info:
        EstimateConfig.from_toml(base.replace(old, new, 1), source="cfg.toml")
    assert str(info.value).startswith("cfg.toml: ") and expected in str(info.value), str(info.value)


def test_config_file_encoding_and_size(tmp_path: Path) -> None:
    latin = tmp_path / "latin.toml"
    latin.write_bytes(_wrsm_config(note='"r\xe9glage"').encode("latin-1"))
    with pytest.raises(EstimateError, match=r"latin\.toml: not UTF-8 text"):
        EstimateConfig.load(latin)
    big = tmp_path / "big.toml"
    big.write_text(_wrsm_config() + "#" * (2 << 20) + "\n")
    with pytest.raises(EstimateError, match="a configuration is a short file"):
        EstimateConfig.load(big)


def test_bad_config_value_writes_nothing(
    tmp_path: Path, small_recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(_wrsm_config() + "[paper]\nwhen = 1979-05-27T07:32:00Z\n")
    out = tmp_path / "out"
    code, _, err = _cli(capsys, "estimate", small_recording, "--machine", "wrsm", "--config", cfg, "--out", out)
    _one_line_error(code, err)
    assert f"{cfg}: [paper].when" in err
    assert not out.exists()


# ---------------------------------------------------------------------------------------------- output folders
def test_out_that_is_a_file_fails_before_the_run(
    tmp_path: Path, small_recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "a-file"
    out.write_text("mine")
    t0 = time.perf_counter()
    code, _, err = _cli(capsys, "estimate", small_recording, "--machine", "wrsm", "--out", out)
    _one_line_error(code, err)
    assert f"--out {out}: is a file, not a folder" in err
    assert out.read_text() == "mine"
    below = tmp_path / "a-file" / "sub"
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_output_folder(below, files=["summary.json"])
    assert time.perf_counter() - t0 < 60  # no EKF ran (the check comes first; generous bound for a busy CI)


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc")
def test_out_in_a_folder_nobody_can_write_fails_before_the_run(
    tmp_path: Path, small_recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _cli(capsys, "estimate", small_recording, "--machine", "wrsm", "--out", "/proc/driveobs-x/out")
    _one_line_error(code, err)
    assert "--out /proc/driveobs-x/out: cannot write in /proc" in err


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into read-only folders")
def test_out_not_writable_fails_before_the_run(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(OutputError, match="cannot write in"):
            check_output_folder(ro / "out", files=["summary.json"])
    finally:
        ro.chmod(0o700)


def test_the_recording_is_never_overwritten(
    tmp_path: Path, small_recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "d"
    folder.mkdir()
    raw = folder / "recording.parquet"
    raw.write_bytes(small_recording.read_bytes())
    before = raw.read_bytes()
    code, _, err = _cli(capsys, "estimate", raw, "--machine", "wrsm", "--out", folder)
    _one_line_error(code, err)
    assert "the recording" in err and "would be overwritten" in err
    # through a symbolic link and a hard link to the output folder's file
    other = tmp_path / "e"
    other.mkdir()
    (other / "recording.parquet").symlink_to(raw)
    code, _, err = _cli(capsys, "estimate", raw, "--machine", "wrsm", "--out", other)
    _one_line_error(code, err)
    hard = tmp_path / "f"
    hard.mkdir()
    os.link(raw, hard / "summary.json")
    code, _, err = _cli(capsys, "estimate", raw, "--machine", "wrsm", "--out", hard)
    _one_line_error(code, err)
    assert raw.read_bytes() == before
    assert _files(folder) == [raw]


def test_inputs_in_output_folders_are_refused(tmp_path: Path) -> None:
    out = tmp_path / "o"
    (out / "figures").mkdir(parents=True)
    cfg = out / "figures" / "cfg.toml"
    cfg.write_text("x")
    with pytest.raises(OutputError, match="lies in the output folder"):
        check_output_folder(out, files=["summary.json"], folders=["figures"], inputs={"--config": cfg})
    (out / "ekf").write_text("a file where the run writes a folder")
    with pytest.raises(OutputError, match="is a file, but the run writes the folder"):
        check_output_folder(out, files=["ekf/estimates.parquet"])
    # an input next to the outputs is fine
    mine = out / "my-recording.csv"
    mine.write_text("t\n")
    assert check_output_folder(out, files=["summary.json"], inputs={"the recording": mine}) == out


def test_export_to_a_folder_or_onto_its_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    adir = tmp_path / "adir"
    adir.mkdir()
    code, _, err = _cli(capsys, "export", "spmsm", "--out", adir)
    _one_line_error(code, err)
    assert "is a folder" in err
    assert list(tmp_path.iterdir()) == [adir] and not list(adir.iterdir())  # no adir.tmp, nothing inside
    model = tmp_path / "m.toml"
    code, _, _ = _cli(capsys, "export", "spmsm", "--out", model)
    assert code == 0
    text = model.read_text()
    code, _, err = _cli(capsys, "export", "--model-file", model, "--param", "R_s=1", "--out", model)
    _one_line_error(code, err)
    assert "is the model file read" in err and model.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "m.toml"]


# ---------------------------------------------------------------------------------------------- atomic writes
@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError, OSError])
def test_atomic_write_leaves_nothing_on_any_failure(tmp_path: Path, exc: type[BaseException]) -> None:
    target = write_text(tmp_path / "f.json", "old")
    with pytest.raises((exc, OutputError)), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise exc("interrupted while writing")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.json"]


def test_atomic_write_onto_a_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "d").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        write_text(tmp_path / "d", "x")
    assert [p.name for p in tmp_path.iterdir()] == ["d"]


def test_no_copies_of_the_atomic_writer_left() -> None:
    """One atomic writer: no module of driveobs renames a '.tmp' of its own (the kernel cache excepted: its
    modules are written under its own lock and digest rules)."""
    src = ROOT / "src" / "driveobs"
    for path in src.rglob("*.py"):
        if path.name in ("atomic.py", "outdir.py", "kernels.py"):
            continue
        text = path.read_text()
        assert "mkstemp" not in text and "os.replace" not in text, path
        assert 'with_suffix(path.suffix + ".tmp")' not in text, path


def test_ctrl_c_exits_130_and_leaves_no_partial_file(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    proc = subprocess.Popen(
        [sys.executable, "-m", "driveobs.cli", "paper", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    time.sleep(4.0)
    if proc.poll() is not None:
        pytest.fail(f"the command ended before the signal (exit {proc.returncode})")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "driveobs: interrupted" and err.count("\n") == 1, err
    leftovers = [p for p in tmp_path.rglob("*") if p.is_file() and (p.name.endswith(".tmp") or p.name.startswith("."))]
    assert not leftovers


def test_ctrl_c_during_estimate_writes_nothing(tmp_path: Path) -> None:
    """Interrupted before its writing stage (here: while reading or filtering the 80,001-sample bench
    recording), ``estimate`` has created nothing: not even the output folder."""
    out = tmp_path / "o"
    cmd = [
        sys.executable,
        "-m",
        "driveobs.cli",
        "estimate",
        str(REC / "wrsm_bench.parquet"),
        "--mapping",
        str(REC / "wrsm_bench.toml"),
        "--machine",
        "wrsm",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    time.sleep(3.0)
    if proc.poll() is not None:
        pytest.fail(f"the command ended before the signal (exit {proc.returncode})")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err == "driveobs: interrupted\n"
    assert not out.exists() and not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]


# ---------------------------------------------------------------------------------------------- argparse, --at
@pytest.mark.parametrize(
    "args",
    [
        ["analyze", "--bogus"],
        ["estimate", "x.csv", "--window", "1"],
        ["nosuchcommand"],
        ["analyze", "spmsm", "--order", "two"],
        [],
    ],
)
def test_argparse_errors_are_one_line(args: list[str]) -> None:
    proc = subprocess.run([sys.executable, "-m", "driveobs.cli", *args], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.startswith("driveobs: error: ") and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stdout == ""


def test_math_domain_error_at_a_point_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / "m.toml"
    model.write_text(
        '[model]\nname = "m"\nstates = ["x1", "x2"]\ninputs = []\n[dynamics]\n'
        'x1 = "-x1 + log(x2) + 1/x2"\nx2 = "-x2"\n[outputs]\ny = "x1"\n'
    )
    code, _, err = _cli(capsys, "analyze", "--model-file", model, "--at", "x1=1", "--at", "x2=0")
    _one_line_error(code, err)
    assert "x1=1, x2=0" in err  # the point is named (by the engine or by the CLI)
    code, out, err = _cli(capsys, "analyze", "--model-file", model, "--at", "x1=1", "--at", "x2=2")
    assert code == 0 and "at the point: rank 2 of 2" in out, err


# ---------------------------------------------------------------------------------------------- --param / --params
def test_param_names_values_and_constraints(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    m = get_machine("spmsm")
    code, _, err = _cli(capsys, "analyze", "spmsm", "--param", "psi_m=0.1")
    _one_line_error(code, err)
    assert "'psi_m' is not a parameter of the model 'spmsm'" in err and ", ".join(m.parameter_names) in err
    code, _, err = _cli(capsys, "analyze", "spmsm", "--param", "R_s=-1")
    _one_line_error(code, err)
    assert "--param R_s=-1.0" in err and "not positive" in err
    for bad in ("R_s", "R_s=abc", "R_s=inf", "R_s=1e400", "a-b=1"):
        code, _, err = _cli(capsys, "analyze", "spmsm", "--param", bad)
        _one_line_error(code, err)
    code, _, err = _cli(capsys, "analyze", "spmsm", "--param", "R_s=1", "--param", "R_s=2")
    _one_line_error(code, err)
    assert "given twice" in err
    code, out, err = _cli(capsys, "analyze", "spmsm", "--param", "R_s=0.9", "--format", "json")
    assert code == 0, err
    rows = {r["name"]: r for r in json.loads(out)["parameters"]}
    assert rows["R_s"] == {"name": "R_s", "value": 0.9, "unit": m.parameter("R_s").unit, "source": "--param"}
    assert {r["source"] for k, r in rows.items() if k != "R_s"} == {"library"} and set(rows) == set(m.parameter_names)


def test_estimate_help_names_every_builtin_configuration(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["estimate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "wrsm or im" not in text
    assert all(name in text for name in builtin_machines()) and "--print-config" in text


def test_params_file(tmp_path: Path) -> None:
    m = get_machine("spmsm")
    good = tmp_path / "p.toml"
    good.write_text('[parameters]\nR_s = 0.25\npsi_r = { value = 0.2, unit = "Wb" }\n')
    given = read_parameter_options(["R_s=0.5"], [str(good)])
    model = apply_parameters(m, given)
    assert model.parameter("R_s").value == 0.5 and model.parameter("psi_r").value == 0.2  # --param wins
    for text, expected in (
        ('[parameters]\nR_s = { value = 1.0, unit = "mOhm" }\n', "R_s is given in 'mOhm'"),
        ("[parameters]\nR_s = 1979-05-27\n", "expected a number, got date"),
        ("[parameters]\nR_s = true\n", "expected a number, got bool"),
        (f"[parameters]\nR_s = {'9' * 401}\n", "too large"),
        ("[parameters]\nR_s = { value = 1.0, colour = 2 }\n", "unknown key 'colour'"),
        ("[other]\nR_s = 1.0\n", "[other]: unknown table"),
        ('[parameters]\n"a b" = 1.0\n', "not an ASCII identifier"),
    ):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(DriveObsError) as info:
            apply_parameters(m, read_parameter_options([], [str(bad)]))
        assert str(bad) in str(info.value) and expected in str(info.value), str(info.value)
    latin = tmp_path / "latin.toml"
    latin.write_bytes("[parameters]\n# r\xe9sistance\nR_s = 1.0\n".encode("latin-1"))
    with pytest.raises(ParameterError, match="not UTF-8"):
        read_parameter_options([], [str(latin)])


def test_estimate_records_every_parameter_and_says_when_the_library_is_used(
    tmp_path: Path, small_recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    params = tmp_path / "p.toml"
    params.write_text("[parameters]\nR_s = 0.3\n")
    cfg = tmp_path / "cfg.toml"
    text = _wrsm_config(x0_offset="{ theta = 0.5 }")
    cfg.write_text(text.replace('machine = "wrsm"', 'machine = "wrsm"\nstart = 0.2\nsettle = 0.1'))
    out = tmp_path / "o"
    code, stdout, err = _cli(
        capsys,
        "estimate",
        small_recording,
        "--machine",
        "wrsm",
        "--config",
        cfg,
        "--out",
        out,
        "--no-figures",
        "--params",
        params,
        "--param",
        "L_f=0.9",
    )
    assert code == 0, err
    notes = [ln for ln in err.splitlines() if "library's values" in ln]
    assert len(notes) == 1 and notes[0].startswith("driveobs: note: the library's values of 4 parameters")
    assert "undefined" not in stdout
    s = json.loads((out / "summary.json").read_text())
    rows = {r["name"]: r for r in s["parameters"]}
    m = get_machine("wrsm")
    assert set(rows) == set(m.parameter_names)
    assert rows["R_s"] == {
        "name": "R_s",
        "value": 0.3,
        "unit": m.parameter("R_s").unit,
        "source": "--params",
        "file": str(params),
    }
    assert rows["L_f"]["source"] == "--param" and rows["L_f"]["value"] == 0.9
    assert all(r["source"] == "library" for k, r in rows.items() if k not in ("R_s", "L_f"))
    assert any("library's values" in n for n in s["notes"])
    # the filter starts at 0.2 s from the measured currents, and theta at 0 + 0.5 rad
    rec, _ = read_recording_report(small_recording, None)
    k = int(np.searchsorted(rec.t, 0.2 - 1e-12))
    x0 = s["filters"]["ekf"]["x0_used"]
    assert x0[0] == pytest.approx(float(rec["i_sa"][k])) and x0[4] == pytest.approx(0.5)
    assert s["start"] == 0.2
    assert isinstance(s["undefined_indicators"], list)


def test_reproduce_applies_parameters_to_every_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from driveobs.params import ParameterValues
    from driveobs.studies.reproduce import with_parameters

    sc = load_scenario("wrsm-standstill-hf")
    given = read_parameter_options(["R_s=0.7"], [])
    changed = with_parameters(sc, given)
    models: list[Model] = [changed.plant.model, *(e.model for e in changed.ekfs)]
    assert all(m.parameter("R_s").value == 0.7 for m in models if "R_s" in m.parameter_names)
    assert with_parameters(sc, ParameterValues()) is sc
    code, _, err = _cli(capsys, "reproduce", "wrsm-standstill-hf", "--out", tmp_path / "o", "--param", "nosuch=1")
    _one_line_error(code, err)
    assert "'nosuch' is not a parameter of any model of the scenario" in err
    assert not (tmp_path / "o").exists()


def test_map_checks_parameters_and_out_first(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _cli(capsys, "map", "im", "--out", tmp_path / "o", "--param", "R_r=-2")
    _one_line_error(code, err)
    assert "R_r" in err and not (tmp_path / "o").exists()
    f = tmp_path / "file"
    f.write_text("")
    code, _, err = _cli(capsys, "map", "im", "--out", f)
    _one_line_error(code, err)
    assert "is a file, not a folder" in err


# ---------------------------------------------------------------------------------------------- configurations
def test_every_builtin_configuration_fits_its_machine() -> None:
    names = builtin_machines()
    assert {"wrsm", "im", "hesm", "ipmsm", "spmsm", "syrm"} <= set(names)
    for name in names:
        cfg = default_config(name)
        m = get_machine(name)
        assert cfg.machine == name
        for f in cfg.filters:
            n = len(m.state_names)
            outputs = f.outputs or m.output_names
            assert len(f.Q) == n and len(f.P0) == n and len(f.R) == len(outputs), (name, f.label)
            assert set(outputs) <= set(m.output_names) | set(m.state_names)
            assert {k for k, _ in f.x0} in ({f"#{j}" for j in range(n)}, set(m.state_names))
    # a variant uses its machine's file; a machine without one gets a message saying how to write one
    assert default_config("wrsm_mech_paper" if "wrsm_mech_paper" in names else "im_speed").machine in names
    with pytest.raises(EstimateError, match="--print-config"):
        default_config("pm_dc")


def test_config_template_is_derived_from_the_model_and_cannot_run_untuned() -> None:
    m = get_machine("pm_dc")
    text = config_template(m)
    assert all(s in text for s in m.state_names) and "Q = [nan, nan, nan]" in text and "R = [nan]" in text
    with pytest.raises(EstimateError, match="Ts: expected a finite number"):
        EstimateConfig.from_toml(text, source="template")


def test_print_config(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _cli(capsys, "estimate", "--machine", "ipmsm", "--print-config")
    assert code == 0 and EstimateConfig.from_toml(out).machine == "ipmsm"
    code, out, _ = _cli(capsys, "estimate", "--machine", "series_dc", "--print-config")
    assert code == 0 and "states, in the order of Q and P0: i_a" in out


def test_export_nominals_follow_the_users_parameters(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _cli(
        capsys, "export", "spmsm", "--param", "psi_r=0.2", "--nominal", "i_sa=7", "--nominal", "i_sb=7"
    )
    assert code == 0, err
    m = model_from_toml(out)
    nominal = {v.name: v.nominal for v in m.states}
    assert nominal["i_sa"] == 7.0 and nominal["i_sb"] == 7.0
    assert "# nominal (scaling) values from --nominal: i_sa = 7, i_sb = 7" in out
    assert "kept from the model" in out  # the others are named, with how to set them
    code, _, err = _cli(capsys, "export", "spmsm", "--nominal", "i_sa=-1")
    _one_line_error(code, err)
