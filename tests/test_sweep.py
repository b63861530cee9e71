"""``driveobs sweep`` in this process: the sweep file's checks, the design, what one run computes (issue 13).

The Dask execution (a real ``LocalCluster``: bit for bit as serial, a killed worker, ``--resume``) is in
``test_sweep_dask.py``.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from driveobs.cli import main
from driveobs.errors import SweepError
from driveobs.studies.sweep.design import design
from driveobs.studies.sweep.execute import read_results, run_sweep
from driveobs.studies.sweep.load import load_sweep
from driveobs.studies.sweep.registry import get_study
from driveobs.studies.sweep.rerun import rerun, rerun_detail

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "im-mismatch.toml"

HEAD = """
[sweep]
scenario = "im-zero-frequency"
ekfs = ["without-speed"]
seed = 11
chunk = 2
{extra}

[sweep.set]
"plant.t_end" = 0.6
"noise.std.i_sa" = 0.5
"noise.std.i_sb" = 0.5
"ekf.without-speed.tunings.paper.Q" = [1e-4, 1e-4, 1e-7, 1e-7, 0.1, 0.01]

[metrics]
errors = ["omega_e", "T_r"]
means = ["omega_e"]
divergence = {{ state = "omega_e", window = "late", rms_above = 30.0 }}
[[metrics.window]]
name = "late"
t = [0.4, 0.6]
"""


def write(tmp_path: Path, axes: str, extra: str = "", name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(HEAD.format(extra=extra) + axes, encoding="utf-8")
    return p


# ---------------------------------------------------------------------------------------------- bad files
BAD = [
    ('[[axis]]\ntarget = "observer.R_r"\nrange = [1.2, 0.8]\n', "runs = 4", r"\[axis\[0\]\] range: empty range"),
    ('[[axis]]\ntarget = "observer.R_r"\nvalues = []\n', "", r"\[axis\[0\]\] values: empty list"),
    ('[[axis]]\ntarget = "plnt.R_r"\nvalues = [1.0]\n', "", r"\[axis\[0\]\] target: unknown axis 'plnt.R_r'"),
    ('[[axis]]\ntarget = "plant.R_x"\nvalues = [1.0]\n', "", r"\[axis\[0\]\] target: 'plant.R_x': the plant model"),
    ('[[axis]]\ntarget = "observer.f_v"\nvalues = [1.0]\n', "", r"no EKF's model has a parameter 'f_v'"),
    ('[[axis]]\ntarget = "ekf.nope.R_s"\nvalues = [1.0]\n', "", r"no EKF 'nope' is run"),
    ('[[axis]]\ntarget = "scenario.drivers[7].profile"\nvalues = [1.0]\n', "", r"has no entry \[7\]"),
    ('[[axis]]\ntarget = "Q_scale"\nvalues = [0.0, 1.0]\n', "", r"a factor must be positive"),
    ('[[axis]]\ntarget = "observer.R_r"\nrange = [0.8, 1.2]\ndraw = "lhs"\n', "", r"\[sweep\] runs: is required"),
    ('[[axis]]\ntarget = "observer.R_r"\nvalues = [1.0]\nstep = 3\n', "", r"\[axis\[0\]\] step: unknown key"),
    ('[[axis]]\ntarget = "seed"\nvalues = [1.5]\n', "", r"seeds must be non-negative integers"),
    (
        '[[axis]]\ntarget = "Q_scale"\nrange = [0.1, 1.0]\n',
        "runs = 1_000_000_000_000",
        r"\[sweep\] runs: the sweep has",
    ),
    ('[[axis]]\ntarget = "Q_scale"\nrange = [0.1, 1.0]\ndraw = "grid"\nsteps = 1\n', "", r"steps: must be at least 2"),
    ('[[axis]]\ntarget = "scenario.plant.t_end"\nvalues = [-1.0]\n', "", r"scenario.plant.t_end' = -1.0: .*t_end"),
]


@pytest.mark.parametrize(("axes", "extra", "pattern"), BAD)
def test_a_bad_sweep_file_gets_one_line_naming_the_field(tmp_path: Path, axes: str, extra: str, pattern: str) -> None:
    path = write(tmp_path, axes, extra)
    with pytest.raises(SweepError, match=pattern) as info:
        load_sweep(path)
    assert "\n" not in str(info.value)
    assert str(path) in str(info.value)


def test_the_cli_prints_one_line_and_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, '[[axis]]\ntarget = "plant.R_x"\nvalues = [1.0]\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("driveobs: error: ") and "R_x" in err[0]
    assert not (tmp_path / "o").exists()


def test_unknown_metric_names_are_refused(tmp_path: Path) -> None:
    path = write(tmp_path, '[[axis]]\ntarget = "observer.R_r"\nvalues = [1.0]\n')
    path.write_text(path.read_text().replace('means = ["omega_e"]', 'means = ["no_such_channel"]'))
    with pytest.raises(SweepError, match=r"\[metrics\] means: the recording has no channel 'no_such_channel'"):
        load_sweep(path)


# ---------------------------------------------------------------------------------------------- design
def test_design_grid_times_latin_hypercube(tmp_path: Path) -> None:
    axes = """
[[axis]]
name = "load"
target = "scenario.drivers[1].profile"
values = [0.0, 1.0, 2.0]
[[axis]]
target = "observer.R_r"
range = [0.8, 1.2]
draw = "lhs"
[[axis]]
target = "observer.L_s"
range = [0.5, 2.0]
draw = "lhs"
[[axis]]
target = "R_scale"
range = [0.1, 10.0]
draw = "loguniform"
"""
    spec = load_sweep(write(tmp_path, axes, "runs = 50"))
    d = design(spec)
    assert d.n_runs == 150 and d.n_chunks == 75
    again = design(load_sweep(write(tmp_path, axes, "runs = 50", name="t.toml")))
    for name in d.values:
        np.testing.assert_array_equal(d.values[name], again.values[name])
    np.testing.assert_array_equal(d.seeds, again.seeds)
    # grid-major: each load level carries the same 50 samples
    np.testing.assert_array_equal(d.values["load"], np.repeat([0.0, 1.0, 2.0], 50))
    for name, (lo, hi) in (("observer.R_r", (0.8, 1.2)), ("observer.L_s", (0.5, 2.0))):
        u = (d.values[name][:50] - lo) / (hi - lo)
        # a Latin hypercube: exactly one sample in each of the 50 strata of every axis
        np.testing.assert_array_equal(np.sort(np.floor(u * 50).astype(int)), np.arange(50))
        np.testing.assert_array_equal(d.values[name][:50], d.values[name][100:])
    r = d.values["R_scale"]
    assert r.min() >= 0.1 and r.max() <= 10.0 and (r < 1.0).mean() == pytest.approx(0.5, abs=0.2)
    assert len(set(d.seeds.tolist())) == d.n_runs and d.seeds.min() >= 0


# ---------------------------------------------------------------------------------------------- one run
def test_mismatch_raises_the_error_and_the_truth_follows_the_plant(tmp_path: Path) -> None:
    axes = """
[[axis]]
target = "observer.R_r"
values = [1.0, 2.0]
[[axis]]
target = "plant.f_v"
values = [0.0, 0.05]
[[axis]]
name = "load"
target = "scenario.drivers[1].profile"
values = [4.0]
"""
    spec = load_sweep(write(tmp_path, axes))
    d = design(spec)
    table = get_study(spec).run_chunk(d.rows(range(d.n_runs)), 0).to_pylist()
    by = {(r["observer.R_r"], r["plant.f_v"]): r for r in table}
    assert all(r["error"] is None and not r["without-speed/failed"] for r in table)
    for f_v in (0.0, 0.05):  # the observer's R_r twice the plant's: the slip, hence the speed, is off under load
        assert by[(2.0, f_v)]["without-speed/late/omega_e/rms"] > 2 * by[(1.0, f_v)]["without-speed/late/omega_e/rms"]
    # the true T_r is the plant's: T_l + f_v omega_e / p with the run's f_v (eq. ss_IM:4 against the plant)
    plant = get_study(spec).base.plant.model
    p = plant.parameter_values["p"]
    for f_v in (0.0, 0.05):
        det = rerun_detail(spec, next(r["run"] for r in table if r["plant.f_v"] == f_v and r["observer.R_r"] == 1.0))
        rec = det.recording
        assert rec is not None
        from driveobs.studies.sweep.truth import true_states

        values = {**plant.parameter_values, "f_v": f_v}
        truth = true_states(get_study(spec).base.ekf("without-speed").model, plant, rec, values)
        np.testing.assert_allclose(truth["T_r"], rec["T_l"] + f_v * rec["omega_e"] / p, rtol=1e-12, atol=1e-12)
    # the friction slows the plant down: the operating point moves
    assert by[(1.0, 0.05)]["op/late/omega_e"] < by[(1.0, 0.0)]["op/late/omega_e"]


def test_noise_seeds_change_the_noise_and_nis_follows_r(tmp_path: Path) -> None:
    axes = '[[axis]]\ntarget = "seed"\nvalues = [1, 2, 1]\n[[axis]]\ntarget = "R_scale"\nvalues = [1.0, 400.0]\n'
    path = write(tmp_path, axes)
    # the noise is 0.5 A: with R = (0.5 A)^2 the NIS of a filter that fits is near chi-square(2) (mean 2)
    text = path.read_text().replace(
        '"plant.t_end" = 0.6', '"plant.t_end" = 0.6\n"ekf.without-speed.tunings.paper.R" = [0.25, 0.25]'
    )
    path.write_text(text)
    spec = load_sweep(path)
    d = design(spec)
    rows = get_study(spec).run_chunk(d.rows(range(d.n_runs)), 0).to_pylist()
    assert [r["seed"] for r in rows] == [1, 1, 2, 2, 1, 1]
    e = [r["without-speed/late/omega_e/rms"] for r in rows]
    assert e[0] == e[4] and e[1] == e[5] and e[0] != e[2]  # same seed, same run; another seed, another noise
    for r in rows[::2]:
        assert 1.5 < r["without-speed/late/nis_mean"] < 2.5
    for fit, loose in zip(rows[::2], rows[1::2], strict=True):  # S ~ R: the NIS falls as 1/R
        assert loose["without-speed/late/nis_mean"] * 400 == pytest.approx(fit["without-speed/late/nis_mean"], rel=0.3)
        assert not loose["without-speed/late/nis_ok"]


def test_serial_sweep_writes_the_dataset_and_the_analysis(tmp_path: Path) -> None:
    axes = """
[[axis]]
target = "observer.R_r"
range = [0.7, 1.3]
draw = "lhs"
[[axis]]
name = "load"
target = "scenario.drivers[1].profile"
values = [0.0, 4.0]
"""
    spec = load_sweep(write(tmp_path, axes, "runs = 5"))
    out = tmp_path / "out"
    res = run_sweep(spec, out, workers=0, progress=False)
    assert res.n_runs == 10 and res.chunks_run == 5
    table = read_results(out)
    assert table.column("run").to_pylist() == list(range(10))
    from driveobs.studies.sweep.analysis import write_analysis

    summary = write_analysis(spec, out)
    assert summary["runs"] == 10
    assert summary["sensitivity"]["observer.R_r"]["spearman"] is not None
    assert (out / "figures" / "sensitivity.png").stat().st_size > 1000
    assert (out / "figures" / "divergence_plane.png").stat().st_size > 1000
    worst = (out / "worst.csv").read_text().splitlines()
    assert len(worst) == 11 and "--rerun" in worst[1]
    # the worst run is the one with the largest error, and its rerun alone gives the same row
    errs = table.column("without-speed/late/omega_e/rms").to_pylist()
    first = summary["worst"][0]
    assert first["error"] == max(errs)
    folder = rerun(spec, tmp_path / "again", first["run"])
    row = json.loads((folder / "row.json").read_text())
    ref = table.slice(first["run"], 1).to_pylist()[0]
    for k, v in row.items():
        if k != "chunk":
            assert v == ref[k] or (isinstance(v, float) and math.isnan(v) and ref[k] is None), k
    assert (folder / "without-speed" / "estimates.parquet").is_file()
    # a second sweep into the same folder is refused, --resume with the same files has nothing left to do
    with pytest.raises(SweepError, match="holds a sweep already"):
        run_sweep(spec, out, workers=0, progress=False)
    again = run_sweep(spec, out, workers=0, progress=False, resume=True)
    assert again.chunks_run == 0 and again.chunks_skipped == 5


def test_the_shipped_example_is_the_10000_run_im_sweep() -> None:
    spec = load_sweep(EXAMPLE)
    d = design(spec)
    assert d.n_runs == 10_000
    targets = {t.text for a in spec.axes for t in a.targets}
    assert {f"observer.{p}" for p in ("R_s", "R_r", "L_s", "L_r", "M")} <= targets
    for p in ("R_s", "R_r", "L_s", "L_r", "M"):
        v = d.values[f"observer.{p}"]
        assert v.min() >= 0.8 and v.max() <= 1.2 and np.ptp(v) > 0.39


def test_the_command_resumes_after_ctrl_c_exactly(tmp_path: Path) -> None:
    axes = '[[axis]]\ntarget = "observer.R_r"\nrange = [0.9, 1.1]\ndraw = "uniform"\n'
    path = write(tmp_path, axes, "runs = 30")
    path.write_text(
        path.read_text().replace("chunk = 2", "chunk = 1").replace('"plant.t_end" = 0.6', '"plant.t_end" = 2.0')
    )
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "driveobs.cli", "sweep", str(path), "--out", str(out), "--workers", "0"]
    proc = subprocess.Popen([*cmd, "--quiet", "--no-analysis"], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while len(list(out.glob("runs/chunk=*/part-0.parquet"))) < 3 and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err.strip().splitlines()[-1] == "driveobs: interrupted"
    assert 3 <= len(list(out.glob("runs/chunk=*/part-0.parquet"))) < 30
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0", "--resume", "--quiet", "--no-analysis"]) == 0
    ref = tmp_path / "ref"
    run_sweep(load_sweep(path), ref, workers=0, progress=False)
    assert read_results(out).equals(read_results(ref))


def test_the_monitor_flags_zero_stator_frequency_only(tmp_path: Path) -> None:
    axes = '[[axis]]\nname = "frequency"\ntarget = "scenario.drivers[0].frequency"\nvalues = [0.0, 5.0]\n'
    path = write(tmp_path, axes)
    text = path.read_text().replace("nis = true", "").replace("[metrics]\n", "[metrics]\nmonitor = true\n")
    text = text.replace('"plant.t_end" = 0.6', '"plant.t_end" = 0.6\n"drivers[1].profile" = 2.0')
    path.write_text(
        text.replace('"noise.std.i_sa" = 0.5', '"noise.std.i_sa" = 0.0').replace('"noise.std.i_sb" = 0.5', "")
    )
    spec = load_sweep(path)
    rows = get_study(spec).run_chunk(design(spec).rows(range(2)), 0).to_pylist()
    at = {r["frequency"]: r for r in rows}
    # noise-free currents: at 0 Hz (a DC voltage) the IM sits on its unobservability line (section 4.4)
    assert at[0.0]["without-speed/late/monitor_flagged"] > 0.95
    assert at[5.0]["without-speed/late/monitor_flagged"] == 0.0
    assert at[0.0]["without-speed/late/monitor_spans"] == 1 and at[5.0]["without-speed/late/monitor_spans"] == 0
    # the operating point lies on the line at 0 Hz (omega_e = omega_e_line), well above it at 5 Hz
    assert at[0.0]["op/late/omega_e"] == pytest.approx(at[0.0]["op/late/omega_e_line"], abs=0.05)
    assert at[5.0]["op/late/omega_e"] - at[5.0]["op/late/omega_e_line"] > 25.0


def test_a_run_the_library_refuses_is_kept_with_its_message(tmp_path: Path) -> None:
    # a rotor inertia of 1e-12 kg m^2 makes the explicit integration blow up: that run is a row with an error
    axes = '[[axis]]\ntarget = "plant.J"\nvalues = [0.01, 1e-12]\n'
    spec = load_sweep(write(tmp_path, axes))
    out = tmp_path / "out"
    run_sweep(spec, out, workers=0, progress=False)
    rows = read_results(out).to_pylist()
    assert rows[0]["error"] is None and rows[0]["without-speed/late/omega_e/rms"] is not None
    assert rows[1]["error"].startswith("simulation: ") and "\n" not in rows[1]["error"]
    assert rows[1]["without-speed/late/omega_e/rms"] is None and rows[1]["without-speed/diverged"] is None
    from driveobs.studies.sweep.analysis import write_analysis

    summary = write_analysis(spec, out)
    assert summary["runs"] == 2 and summary["runs_refused"] == 1
    assert summary["diverged"]["without-speed"]["runs"] == 0


# ---------------------------------------------------------------------------------------------- a user's model
USER_MODEL = """
[model]
name = "my_series_dc"
states = ["i_a", "Omega"]
inputs = ["v", "T_l"]
[dynamics]
i_a = "(v - R*i_a - K*i_a*Omega)/L"
Omega = "(K*i_a**2 - T_l - f_v*Omega)/J"
[outputs]
i_a = "i_a"
[parameters]
R = 0.5
L = 0.01
K = 0.05
J = 1e-3
f_v = 0.01
"""
USER_SCENARIO = """
[scenario]
title = "a series DC machine nobody here has seen"
[plant]
model_file = "my_series_dc.toml"
t_end = 1.0
Ts = 1e-4
seed = 5
[[drivers]]
type = "input"
input = "v"
profile = 24.0
[[drivers]]
type = "input"
input = "T_l"
profile = 0.5
[noise]
std = { i_a = 0.05 }
[ekf.obs]
model_file = "my_series_dc.toml"
method = "rk4"
tuning = "t"
x0 = { i_a = 0.0, Omega = 0.0 }
[ekf.obs.tunings.t]
q_kind = "continuous"
Q = [1e-2, 1e2]
R = [0.0025]
P0 = [1.0, 100.0]
[[windows]]
name = "w"
t = [0.5, 1.0]
"""


def test_a_user_model_sweeps_with_nothing_keyed_on_names(tmp_path: Path) -> None:
    (tmp_path / "my_series_dc.toml").write_text(USER_MODEL)
    (tmp_path / "mine.toml").write_text(USER_SCENARIO)
    sweep = """
[sweep]
scenario = "mine.toml"
[[axis]]
target = "observer.K"
values = [1.0, 1.2]
[[axis]]
name = "supply"
target = "scenario.drivers[0].profile"
values = [12.0, 24.0]
[[axis]]
target = "plant.R"
values = [0.5]
[[axis]]
target = "scenario.plant.substeps"   # an integer field: the axis' 2.0 is written as 2
values = [2.0]
[metrics]
means = ["Omega", "i_a"]
"""
    (tmp_path / "sweep.toml").write_text(sweep)
    spec = load_sweep(tmp_path / "sweep.toml")
    out = tmp_path / "out"
    run_sweep(spec, out, workers=0, progress=False)
    rows = {(r["observer.K"], r["supply"]): r for r in read_results(out).to_pylist()}
    assert all(r["error"] is None for r in rows.values())
    for v in (12.0, 24.0):
        ok, off = rows[(1.0, v)], rows[(1.2, v)]
        # a matched model tracks the speed; a 20 % error on the back-EMF constant biases it
        assert ok["obs/w/Omega/rms"] < 0.1 * ok["op/w/Omega"]
        assert off["obs/w/Omega/rms"] > 3 * ok["obs/w/Omega/rms"]
    # settled (J / f_v = 0.1 s): the steady state of the series machine, K i^2 = T_l + f_v Omega, v = (R + K Omega) i
    r = rows[(1.0, 24.0)]
    i, w = r["op/w/i_a"], r["op/w/Omega"]
    assert 0.05 * i**2 == pytest.approx(0.5 + 0.01 * w, rel=1e-3)
    assert (0.5 + 0.05 * w) * i == pytest.approx(24.0, rel=1e-3)


ESTIMATE_CONFIG = """
[[filter]]
label = "obs"
Ts = 1e-4
q_kind = "continuous"
method = "rk4"
Q = [1e-2, 1e2]
R = [0.0025]
P0 = [1.0, 100.0]
x0 = { i_a = "measured", Omega = 0.0 }
"""


def test_the_estimate_study_runs_a_driveobs_estimate_configuration(tmp_path: Path) -> None:
    (tmp_path / "my_series_dc.toml").write_text(USER_MODEL)
    (tmp_path / "mine.toml").write_text(USER_SCENARIO)
    (tmp_path / "ekf.toml").write_text(ESTIMATE_CONFIG)
    axes = '[[axis]]\ntarget = "observer.K"\nvalues = [1.0, 1.2]\n[[axis]]\ntarget = "R_scale"\nvalues = [1.0, 4.0]\n'
    head = '[sweep]\nscenario = "mine.toml"\nchunk = 3\n'
    (tmp_path / "a.toml").write_text(head + axes)
    (tmp_path / "b.toml").write_text(
        head + 'study = "estimate"\nconfig = "ekf.toml"\nmodel_file = "my_series_dc.toml"\n' + axes
    )
    for name in ("a", "b"):
        run_sweep(load_sweep(tmp_path / f"{name}.toml"), tmp_path / name, workers=0, progress=False)
    # the same filter (the scenario's [ekf.obs] and the configuration's [[filter]] "obs" agree, x0 = i_a(0) = 0)
    # over the same simulated runs: the same numbers
    assert read_results(tmp_path / "b").equals(read_results(tmp_path / "a"))
    bad = tmp_path / "c.toml"
    bad.write_text(head + 'study = "estimate"\nconfig = "ekf.toml"\n' + axes)
    with pytest.raises(SweepError, match=r"\[sweep\] model: give either model"):
        load_sweep(bad)
    (tmp_path / "ekf.toml").write_text(ESTIMATE_CONFIG.replace("Ts = 1e-4", "Ts = 2e-4"))
    (tmp_path / "d.toml").write_text((tmp_path / "b.toml").read_text())
    with pytest.raises(
        SweepError, match=r"\[sweep\] config: \[\[filter\]\] 'obs': Ts = 0.0002 s, but the plant is sampled"
    ):
        load_sweep(tmp_path / "d.toml")
