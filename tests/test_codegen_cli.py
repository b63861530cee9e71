"""``driveobs codegen``: the files it writes compile with the strict flags, what it prints, its errors, and the
README's controller example (examples/controller/main.c) compiled and run exactly as shown."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from driveobs.cli import main
from driveobs.codegen.build import CFLAGS, find_compiler

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "controller" / "main.c"
README = ROOT / "README.md"
README_DRAFT = Path("/tmp/helpers/readme_codegen.md")  # until the section is merged into README.md
SECTION = "## Deploying to a controller"

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler (cc or gcc) on the PATH")


def _compile(*args: str | Path, out: Path) -> None:
    cc = find_compiler()
    assert cc is not None
    proc = subprocess.run([cc, *CFLAGS, *map(str, args), "-lm", "-o", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


@needs_cc
def test_codegen_writes_a_library_that_compiles_and_prints_the_budget(tmp_path, capsys) -> None:
    out = tmp_path / "build"
    assert main(["codegen", "wrsm", "--what", "monitor", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    m = re.search(
        r"monitor: per step (\d+) additions, (\d+) multiplications.*\((\d+) flops\); state (\d+) bytes", printed
    )
    assert m and int(m.group(3)) > 0 and int(m.group(4)) > 0, printed
    assert sorted(p.name for p in out.iterdir()) == ["wrsm.c", "wrsm.h"]
    _compile("-c", out / "wrsm.c", out=tmp_path / "wrsm.o")


@needs_cc
def test_the_readme_example_compiles_as_shown_and_runs(tmp_path, capsys) -> None:
    """The README's steps: the built-in EKF configuration of the WRSM as wrsm.toml, ``driveobs codegen wrsm
    --what monitor --config wrsm.toml --out build``, then the example compiled with the strict flags."""
    text = EXAMPLE.read_text()
    docs = [p.read_text() for p in (README, README_DRAFT) if p.exists() and SECTION in p.read_text()]
    if not docs:
        pytest.skip(f"no {SECTION!r} section in README.md yet (nor the draft)")
    assert text.rstrip() in docs[0], "the README's example is examples/controller/main.c exactly"
    assert main(["estimate", "--machine", "wrsm", "--print-config"]) == 0
    config = tmp_path / "wrsm.toml"
    config.write_text(capsys.readouterr().out)
    out = tmp_path / "build"
    assert main(["codegen", "wrsm", "--what", "monitor", "--config", str(config), "--out", str(out)]) == 0
    exe = tmp_path / "example"
    _compile(f"-I{out}", EXAMPLE, out / "wrsm.c", out=exe)
    # one sample at standstill with constant currents: omega = omega_O = 0, the flag is raised
    assert subprocess.run([str(exe)], check=False).returncode == 0


@needs_cc
def test_config_gives_the_default_config_and_params_the_default_parameters(tmp_path) -> None:
    cfg = tmp_path / "ekf.toml"
    cfg.write_text(
        '[monitor]\nthreshold = 3.0\ntau = 0.01\n\n[[filter]]\nlabel = "ekf"\nTs = 1e-4\nmethod = "euler"\n'
        "Q = [1.0, 1.0, 1.0, 200.0, 5.0]\nR = [1.0, 1.0, 1.0]\nP0 = [1.0, 1.0, 1.0, 100.0, 10.0]\n"
        "x0 = { i_sa = 0.0, i_sb = 0.0, i_f = 0.0, omega = 0.0, theta = 0.0 }\n"
    )
    out = tmp_path / "b"
    args = ["codegen", "wrsm", "--what", "monitor", "--out", str(out), "--config", str(cfg), "--param", "R_s=0.5"]
    assert main([*args, "--prefix", "wr"]) == 0
    src = (out / "wr.c").read_text()
    assert "cfg->threshold = (wr_monitor_real)3.0;" in src and "cfg->tau = (wr_monitor_real)0.01;" in src
    assert "param[wr_monitor_param_R_s] = (wr_monitor_real)0.5;" in src
    prog = tmp_path / "p.c"
    prog.write_text(
        '#include "wr.h"\nint main(void)\n{\n    wr_monitor_config cfg;\n'
        "    return wr_monitor_default_config(&cfg) == wr_monitor_ok && cfg.rms_pole > 0.99 ? 0 : 1;\n}\n"
    )
    _compile(f"-I{out}", prog, out / "wr.c", out=tmp_path / "p")
    assert subprocess.run([str(tmp_path / "p")], check=False).returncode == 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["wrsm", "--what", "monitor,gui"], "unknown component 'gui'"),
        (["wrsm", "--what", "monitor,monitor"], "named twice"),
        (["wrsm", "--what", "monitor", "--prefix", "a;b"], "--prefix"),
        (["wrsm", "--what", "monitor", "--prefix", "int"], "C keyword"),
        (["--what", "monitor"], "give the model"),
        (["no_such_machine", "--what", "monitor"], "no_such_machine"),
        (["series_dc", "--what", "monitor"], "series_dc"),
        (["wrsm", "--what", "monitor", "--param", "R_x=1"], "R_x"),
        (["wrsm", "--what", "monitor", "--config", "/nonexistent/ekf.toml"], "ekf.toml"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, args: list[str], message: str) -> None:
    out = tmp_path / "out"
    assert main(["codegen", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("driveobs: error: ") and err.count("\n") == 1, err
    assert message in err, err
    assert not out.exists() or not any(out.iterdir())


def test_out_must_not_be_a_file(tmp_path, capsys) -> None:
    target = tmp_path / "file"
    target.write_text("x")
    assert main(["codegen", "wrsm", "--what", "monitor", "--out", str(target)]) == 2
    assert "driveobs: error: " in capsys.readouterr().err
    assert target.read_text() == "x"


#: one machine of each structure of the library (the *_paper variants differ in the torque's factor only)
LIBRARY = (
    "pm_dc",
    "series_dc",
    "wrsm",
    "wrsm_mech",
    "hesm",
    "ipmsm",
    "spmsm_mech",
    "syrm",
    "im",
    "im_speed",
    "im_plant",
)


@needs_cc
@pytest.mark.parametrize("machine", LIBRARY)
def test_every_library_machine_gives_a_library_that_compiles(tmp_path, capsys, machine: str) -> None:
    """The default components: the EKF, and the monitor where the machine is one it serves (else a note)."""
    out = tmp_path / "build"
    assert main(["codegen", machine, "--out", str(out), "--precision", "float"]) == 0
    printed = capsys.readouterr().out
    assert printed.count("per step") == (2 if machine not in ("pm_dc", "series_dc") else 1), printed
    if machine.endswith("_dc"):
        assert "monitor: not generated:" in printed
    _compile("-c", out / f"{machine}.c", out=tmp_path / "lib.o")


@needs_cc
def test_a_user_model_file(tmp_path, capsys) -> None:
    """A TOML model file (the library's IPMSM written out, renamed) with a parameter given on the command line."""
    from driveobs.machines import get_machine
    from driveobs.modelfile import model_to_toml

    text = model_to_toml(get_machine("ipmsm")).replace('name = "ipmsm"', 'name = "my_motor"', 1)
    path = tmp_path / "motor.toml"
    path.write_text(text)
    out = tmp_path / "build"
    assert main(["codegen", "--model-file", str(path), "--out", str(out), "--param", "R_s=0.25"]) == 0
    src = (out / "my_motor.c").read_text()
    assert "param[my_motor_monitor_param_R_s] = (my_motor_monitor_real)0.25;" in src
    _compile("-c", out / "my_motor.c", out=tmp_path / "m.o")
