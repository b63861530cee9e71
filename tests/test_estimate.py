"""``driveobs estimate`` (section 6 of the paper) on the shipped bench-like recordings: the paper's conclusions
(WRSM: the position error follows omega - omega_O and is not corrected while it is zero; IM: without the
speed the estimates part from the with-speed ones only while the stator frequency is zero), the outputs,
and every refused input with its one-line message."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from driveobs.cli import main
from driveobs.errors import DriveObsError
from driveobs.io import write_recording
from driveobs.machines import get_machine
from driveobs.recording import Recording
from driveobs.studies.estimate import EstimateConfig, EstimateError, default_config, estimate

ROOT = Path(__file__).resolve().parent.parent
REC = ROOT / "examples" / "recordings"
CFG = ROOT / "examples" / "configs"


@pytest.fixture(scope="module")
def wrsm_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    out = tmp_path_factory.mktemp("wrsm")
    s = estimate(
        REC / "wrsm_bench.parquet",
        mapping=REC / "wrsm_bench.toml",
        model=get_machine("wrsm"),
        config=EstimateConfig.load(CFG / "wrsm-6.1.toml"),
        out=out,
    ).to_json()
    return s, out


@pytest.fixture(scope="module")
def im_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    out = tmp_path_factory.mktemp("im")
    # the shipped IM log was simulated with the paper's torque convention (driveobs.studies.benchlike): im_paper
    s = estimate(
        REC / "im_bench.csv.gz",
        mapping=REC / "im_bench.toml",
        model=get_machine("im", torque="paper"),
        config=EstimateConfig.load(CFG / "im-6.2.toml"),
        out=out,
    ).to_json()
    return s, out


# ---------------------------------------------------------------------------------------------- WRSM
def test_wrsm_position_error_is_not_corrected_while_omega_equals_omega_O(wrsm_run: tuple[dict[str, Any], Path]) -> None:
    s, out = wrsm_run
    m = s["metrics"]
    f = m["filters"]["ekf"]
    # the paper's instant: around t = 6 s (standstill, constant currents) omega - omega_O is zero
    cores = f["unobservable_cores"]
    assert len(cores) == 1
    core = cores[0]
    assert core["t"][0] < 5.6 and core["t"][1] > 6.4
    observable = f["observable"]["theta_error_rms"]
    assert observable < 0.1  # where omega != omega_O the position is estimated
    # while omega = omega_O the error stays away from zero: several times the observable error ...
    assert core["theta_error_mean_abs"] > 4 * observable
    assert abs(core["theta_error_end"]) > 2 * observable
    # ... and the speed stays estimated (the paper: "whereas the speed estimation error is zero")
    assert core["omega_error_rms"] < f["observable"]["omega_error_rms"]
    # once omega - omega_O is non-zero again the error is corrected within 0.3 s
    est = Recording.load_parquet(out / "ekf" / "estimates.parquet")
    rec = Recording.load_parquet(out / "recording.parquet")
    t = est.t
    err = np.angle(np.exp(1j * (est["theta"] - rec["theta"])))
    after = (t > core["t"][1] + 0.3) & (t < core["t"][1] + 1.3)
    assert np.sqrt(np.mean(err[after] ** 2)) < 0.1


def test_wrsm_position_error_follows_omega_minus_omega_O(wrsm_run: tuple[dict[str, Any], Path]) -> None:
    bins = wrsm_run[0]["metrics"]["filters"]["ekf"]["theta_error_by_relative_speed"]
    rms = [b["theta_error_rms"] for b in bins]
    assert all(b["samples"] > 1000 for b in bins)
    # the smaller |omega - omega_O|, the larger the position error
    assert all(a > 0.9 * b for a, b in itertools.pairwise(rms))
    assert rms[0] > 4 * rms[-1]


def test_wrsm_outputs(wrsm_run: tuple[dict[str, Any], Path]) -> None:
    _s, out = wrsm_run
    figures = {p.stem for p in (out / "figures").glob("*.png")}
    assert figures == {
        "currents_dq",
        "speed",
        "position",
        "position_error",
        "omega_minus_omega_O",
        "zoom",
        "zoom_speed_error",
        "zoom_position_error",
        "zoom_omega_minus_omega_O",
        "truth_errors",
    }
    est = Recording.load_parquet(out / "ekf" / "estimates.parquet")
    assert est.names == (
        "i_sa",
        "i_sb",
        "i_f",
        "omega",
        "theta",
        "P_i_sa",
        "P_i_sb",
        "P_i_f",
        "P_omega",
        "P_theta",
        "nis",
    )
    assert est.unit("theta") == "rad" and est.unit("P_omega") == "(rad/s)^2"
    assert len(est) == 80001
    rec = Recording.load_parquet(out / "recording.parquet")
    assert rec.names == ("i_sa", "i_sb", "i_f", "v_sa", "v_sb", "v_f", "theta", "omega")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["Ts"] == 1e-4 and summary["zoom"] == [5.0, 7.0]
    assert summary["filters"]["ekf"]["Q"] == [1.0, 1.0, 1.0, 200.0, 5.0]
    assert summary["paper"]["Q"] == [1e10, 1e10, 0.02, 2.0, 1e-8] and summary["paper"]["R"] == [1e8, 1e8, 1.0]
    assert summary["recording"]["max_step_deviation"] > 0.01  # the jittered time stamps ...
    assert any("regular grid" in n for n in summary["notes"])  # ... and the filters' regular grid
    stages = [st["stage"] for st in summary["stages"]]
    assert stages == ["read", "setup", "ekf:ekf", "indicators", "self-checks", "write"]
    assert (out / "indicators.parquet").is_file() and (out / "ekf" / "indicators.parquet").is_file()
    assert not list(out.rglob("*.tmp"))


def test_wrsm_paper_tuning_runs_and_is_reported(tmp_path: Path) -> None:
    """The section-6.1 matrices, verbatim, in SI units: the filter runs but hardly corrects the speed (the
    finding that wrsm-6.1.toml documents)."""
    s = estimate(
        REC / "wrsm_bench.parquet",
        mapping=REC / "wrsm_bench.toml",
        model=get_machine("wrsm"),
        config=EstimateConfig.load(CFG / "wrsm-6.1-paper.toml"),
        out=tmp_path,
        figures=False,
    ).to_json()
    assert s["filters"]["ekf"]["Q"] == [1e10, 1e10, 0.02, 2.0, 1e-8]
    assert s["metrics"]["filters"]["ekf"]["observable"]["omega_error_rms"] > 30.0


# ---------------------------------------------------------------------------------------------- IM
def test_im_without_speed_departs_only_at_zero_stator_frequency(im_run: tuple[dict[str, Any], Path]) -> None:
    s, _ = im_run
    m = s["metrics"]
    assert m["reference"] == "with-speed"
    cores = m["zero_frequency_cores"]
    assert len(cores) == 1 and 6.4 < cores[0][0] < 6.7 and 7.9 < cores[0][1] < 8.1  # the DC window [6.5, 8] s
    diff = m["difference_to_reference"]["without-speed"]
    core = diff["zero_frequency_cores"][0]
    obs = diff["observable"]
    # at zero stator frequency the flux, the speed and the torque without the speed measurement part from the
    # reference; where the machine is observable they stay with it
    assert core["psi_r_vector"] > 3 * obs["psi_r_vector"]
    assert core["T_r"] > 3 * obs["T_r"]
    assert core["omega_e"] > 2.5 * obs["omega_e"]
    assert core["T_r"] > 2.0 and obs["T_r"] < 1.0
    # the reference follows the measured speed everywhere
    assert m["difference_to_reference"]["with-speed"]["omega_e_error_vs_measured"]["window"] < 0.15


def test_im_outputs_and_window(im_run: tuple[dict[str, Any], Path]) -> None:
    s, out = im_run
    assert s["window"] == [5.0, pytest.approx(12.0)]
    assert any("clipped to the recording" in n for n in s["notes"])
    figures = {p.stem for p in (out / "figures").glob("*.png")}
    # the bench recording carries the speed (and the measured currents): compared with the estimates
    assert figures == {"voltages", "psi_ra", "psi_rb", "load_torque", "speed", "omega_s", "truth_errors"}
    assert set(s["truth"]["without-speed"]) == {"i_sa", "i_sb", "omega_e"}
    for label, outputs in (("with-speed", ["i_sa", "i_sb", "omega_e"]), ("without-speed", ["i_sa", "i_sb"])):
        est = Recording.load_parquet(out / label / "estimates.parquet")
        assert est.names[:6] == ("i_sa", "i_sb", "psi_ra", "psi_rb", "omega_e", "T_r")
        assert s["filters"][label]["outputs"] == outputs
    assert s["filters"]["with-speed"]["R"] == [1e10, 1e10, 1e5] and s["filters"]["without-speed"]["R"] == [1e10, 1e10]
    assert s["filters"]["with-speed"]["Q"] == [1e5, 1e5, 1e-3, 1e-3, 1e4, 1e4] and s["Ts"] == 5e-5


def test_default_configs_are_the_example_files() -> None:
    for machine, name in (("wrsm", "wrsm-6.1.toml"), ("im", "im-6.2.toml")):
        a, b = default_config(machine), EstimateConfig.load(CFG / name)
        assert [f.describe() | {"note": ""} for f in a.filters] == [f.describe() | {"note": ""} for f in b.filters]
        assert a.analysis == b.analysis
    with pytest.raises(EstimateError, match="no built-in configuration for the machine 'pm_dc'"):
        default_config("pm_dc")


# ---------------------------------------------------------------------------------------------- CLI
def _cli(args: list[Any], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["estimate", *[str(a) for a in args]])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_cli_runs_with_the_built_in_configuration(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _cli(
        [
            REC / "wrsm_bench.parquet",
            "--mapping",
            REC / "wrsm_bench.toml",
            "--machine",
            "wrsm",
            "--out",
            tmp_path / "o",
            "--no-figures",
            "--zoom",
            "5.5",
            "6.5",
        ],
        capsys,
    )
    assert code == 0, err
    # the note that the library's (paper appendix) values are used, once
    notes = [ln for ln in err.splitlines() if "library's values" in ln]
    assert len(notes) == 1 and notes[0].startswith("driveobs: note: the library's values of every parameter of 'wrsm'")
    assert "80001 samples, 1 EKF(s), 0 figures" in out
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["zoom"] == [5.5, 6.5]


def test_cli_model_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / "wrsm.toml"
    assert main(["export", "wrsm", "--out", str(model)]) == 0
    common = [REC / "wrsm_bench.parquet", "--mapping", REC / "wrsm_bench.toml", "--model-file", model]
    code, _, err = _cli([*common, "--config", CFG / "wrsm-6.1.toml", "--out", tmp_path / "o", "--no-figures"], capsys)
    assert code == 0, err
    code, _, err = _cli(
        [
            REC / "wrsm_bench.parquet",
            "--mapping",
            REC / "wrsm_bench.toml",
            "--model-file",
            model,
            "--out",
            tmp_path / "p",
        ],
        capsys,
    )
    assert code == 2 and "--model-file needs --config" in err


def _write_config(tmp_path: Path, base: str, old: str, new: str) -> Path:
    text = (CFG / base).read_text()
    assert old in text
    path = tmp_path / f"cfg_{abs(hash(new))}.toml"
    path.write_text(text.replace(old, new))
    return path


def _mapping(tmp_path: Path, base: str, old: str, new: str) -> Path:
    text = (REC / base).read_text()
    assert old in text
    path = tmp_path / f"map_{abs(hash(new))}.toml"
    path.write_text(text.replace(old, new))
    return path


def test_cli_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    wrsm = [REC / "wrsm_bench.parquet", "--machine", "wrsm"]
    wmap = ["--mapping", REC / "wrsm_bench.toml"]
    cases: list[tuple[list[Any], str]] = [
        # a recording whose sample time is not the configuration's
        (
            [*wrsm, *wmap, "--config", _write_config(tmp_path, "wrsm-6.1.toml", "Ts = 1e-4", "Ts = 5e-5")],
            "wrsm_bench.parquet: the sample time is 0.0001 s, but the filter 'ekf' of",
        ),
        # a file with a wrong mapping (the IM's)
        ([*wrsm, "--mapping", REC / "im_bench.toml"], "wrsm_bench.parquet: no column 'ia_adc' (mapping"),
        # a mapping with a wrong unit for a model variable
        (
            [
                *wrsm,
                "--mapping",
                _mapping(tmp_path, "wrsm_bench.toml", 'column = "if_mA"\nunit = "mA"', 'column = "if_mA"\nunit = "mV"'),
            ],
            "[signals.i_f] unit: 'mV' is a voltage (V), but channel 'i_f' is a current (A) in the model",
        ),
        # a mapping that leaves out an input of the model
        (
            [
                *wrsm,
                "--mapping",
                _mapping(tmp_path, "wrsm_bench.toml", '[signals.v_f]\ncolumn = "vf_mV"\nunit = "mV"\n', ""),
            ],
            "no channel 'v_f' (input of the model 'wrsm' used by filter 'ekf')",
        ),
        # configurations
        (
            [*wrsm, *wmap, "--config", _write_config(tmp_path, "wrsm-6.1.toml", "settle = 0.5", "setle = 0.5")],
            "[analysis] setle: unknown key",
        ),
        (
            [
                *wrsm,
                *wmap,
                "--config",
                _write_config(tmp_path, "wrsm-6.1.toml", "R = [1.0, 1.0, 1.0]", "R = [1.0, 1.0]"),
            ],
            "Q and P0 must be 5 x 5 and x0 5 long",
        ),
        (
            [
                *wrsm,
                *wmap,
                "--config",
                _write_config(tmp_path, "wrsm-6.1.toml", "theta = 0.0 }", "theta = 0.0, psi = 1.0 }"),
            ],
            "x0: 'psi' is not a state of",
        ),
        (
            [REC / "im_bench.csv.gz", "--machine", "wrsm", "--mapping", REC / "im_bench.toml"],
            "no channel 'v_f' (input of the model 'wrsm' used by filter 'ekf')",
        ),
        ([*wrsm, *wmap, "--config", CFG / "im-6.2.toml"], "im-6.2.toml is written for the machine 'im', not 'wrsm'"),
        ([*wrsm, *wmap, "--window", "20", "30"], "the window [20, 30] s does not meet the recording"),
        ([*wrsm, *wmap, "--window", "3", "2"], "--window 3 2: expected T0 < T1"),
        ([REC / "wrsm_bench.parquet", *wmap], "give the filters' model: --machine NAME"),
        ([*wrsm, *wmap, "--model-file", CFG / "wrsm-6.1.toml"], "give the filters' model"),
        ([REC / "missing.parquet", "--machine", "wrsm", *wmap], "missing.parquet: no such file"),
        ([*wrsm, *wmap, "--config", tmp_path / "nope.toml"], "nope.toml: no such configuration file"),
        ([*wrsm, *wmap, "--machine", "nope"], "unknown machine 'nope'"),
    ]
    for k, (args, message) in enumerate(cases):
        out = tmp_path / f"out{k}"
        code, _, err = _cli([*args, "--out", out], capsys)
        assert code == 2, (message, err)
        assert err.startswith("driveobs: error: ") and err.count("\n") == 1, err
        assert message in err, (message, err)
        assert "Traceback" not in err
        assert not out.exists() or not any(out.iterdir()), "nothing is written when a run is refused"


def test_divergence_is_one_line_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    n = 2000
    t = np.arange(n, dtype=np.float64) * 1e-4
    huge = np.full(n, 1e200)
    channels = {
        "i_sa": np.zeros(n),
        "i_sb": np.zeros(n),
        "i_f": np.full(n, 4.0),
        "omega": np.zeros(n),
        "v_sa": huge,
        "v_sb": huge,
        "v_f": huge,
    }
    units = {"i_sa": "A", "i_sb": "A", "i_f": "A", "omega": "rad/s", "v_sa": "V", "v_sb": "V", "v_f": "V"}
    rec = Recording(t, channels, units)
    path = write_recording(rec, tmp_path / "bad.parquet")
    code, _, err = _cli([path, "--machine", "wrsm", "--out", tmp_path / "o"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "EKF 'ekf' diverged at step" in err and "(t = " in err
    assert not (tmp_path / "o").exists()


def test_estimate_api_accepts_a_recording_and_reports_errors(tmp_path: Path) -> None:
    n = 200
    t = np.arange(n, dtype=np.float64) * 1e-4
    rec = Recording(t, {"i_sa": np.zeros(n), "i_sb": np.zeros(n)}, {"i_sa": "A", "i_sb": "A"})
    with pytest.raises(DriveObsError, match="the recording: no channel 'v_sa' \\(input of the model 'wrsm'"):
        estimate(rec, model=get_machine("wrsm"), config=default_config("wrsm"), out=tmp_path / "o")
    with pytest.raises(EstimateError, match=r"no \[\[filter\]\] table"):
        EstimateConfig.from_toml("[analysis]\n", source="c.toml")
    with pytest.raises(EstimateError, match=r"c\.toml: not valid TOML"):
        EstimateConfig.from_toml("[analysis\n", source="c.toml")


def test_im_indicators_are_the_monitors(im_run: tuple[dict[str, Any], Path]) -> None:
    """driveobs.studies.estimate evaluates the IM indicators itself (five times faster than the monitor, which also
    evaluates Delta_y2): the same numbers and the same flag as driveobs.monitor.monitor_recording."""
    from driveobs.estimation import Estimate
    from driveobs.monitor import MonitorConfig, monitor_recording

    _, out = im_run
    rec = Recording.load_parquet(out / "recording.parquet")
    est = Recording.load_parquet(out / "with-speed" / "estimates.parquet")
    model = get_machine("im", torque="paper")  # the model of im_run
    x = np.column_stack([est[s] for s in model.state_names])
    e = Estimate(est.t, x, np.ones_like(x), model.state_names)
    ref = monitor_recording(rec, model, MonitorConfig(Ts=5e-5, derivatives="model"), estimate=e, determinant=False)
    ours = Recording.load_parquet(out / "with-speed" / "indicators.parquet")
    for name in ("omega_s", "darctan", "condition", "omega_s_v", "indicator"):
        assert np.allclose(ours[name], ref.indicators[name], rtol=1e-9, atol=1e-9), name
    assert np.array_equal(ours["flag"], ref.indicators["flag"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["observability_flag"]["with-speed"]["spans"] == [list(s) for s in ref.spans]


# ---------------------------------------------------------------------------------------------- self-checks
def _im_recording(tmp: Path, scale: float) -> Path:
    """The library IM on V/f at 5 Hz, 0.6 s at 5e-5 s, with its resistances and inductances times ``scale``
    (``scale = 1``: the filters' own machine), saved as a driveobs Parquet file (it carries the true states)."""
    from driveobs.simulation import PiecewiseLinear, simulate, v_over_f

    m = get_machine("im")
    names = list(m.parameter_names)
    p = m.parameter_array().copy()
    for n in ("R_s", "R_r", "L_s", "L_r", "M"):
        p[names.index(n)] *= scale
    rec = simulate(
        m,
        t_end=0.6,
        Ts=5e-5,
        x0={"T_r": 2.0},
        params=p,
        drivers=[v_over_f(PiecewiseLinear((0.0, 0.6), (5.0, 5.0)), v_per_hz=0.2, v_boost=0.9)],
    )
    return write_recording(rec, tmp / f"im_x{scale:g}.parquet")


@pytest.fixture(scope="module")
def im_fits(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    tmp = tmp_path_factory.mktemp("im_fits")
    out = tmp / "out"
    s = estimate(
        _im_recording(tmp, 1.0), model=get_machine("im"), config=default_config("im"), out=out, window=(0.0, 0.6)
    ).to_json()
    return s, out


def test_a_machine_the_filter_does_not_fit_is_flagged(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A recording of a machine 20 times the library's resistances and inductances, estimated with the
    library's (appendix) parameters: warned on stderr and in summary.json, exit 1, not a silent answer."""
    path = _im_recording(tmp_path, 20.0)
    out = tmp_path / "out"
    rc = main(["estimate", str(path), "--machine", "im", "--out", str(out), "--window", "0", "0.6", "--no-figures"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "do not reproduce the measurements" in err and "not to be trusted" in err
    s = json.loads((out / "summary.json").read_text())
    assert set(s["untrusted_filters"]) == {"with-speed", "without-speed"}
    assert any("do not reproduce the measurements" in w for w in s["warnings"])
    fit = s["consistency"]["without-speed"]["output_fit"]
    assert fit["verdict"] == "does not reproduce" and fit["median"] > 1.0
    # and the truth comparison is there, for every state the recording carries
    assert set(s["truth"]["without-speed"]) == {"i_sa", "i_sb", "psi_ra", "psi_rb", "omega_e", "T_r"}


def test_the_filters_own_machine_is_not_flagged(im_fits: tuple[dict[str, Any], Path]) -> None:
    s, out = im_fits
    assert s["untrusted_filters"] == []
    est = Recording.load_parquet(out / "without-speed" / "estimates.parquet")
    assert est.unit("nis") == "1" and np.all(est["nis"] >= 0)  # the NIS of every correction is written
    for row in s["consistency"].values():
        assert row["output_fit"]["verdict"] == "reproduces" and row["output_fit"]["median"] < 0.01
        assert row["output_residual"]["verdict"] == "within R"
        # the paper's R = 1e10 is a tuning weight: the NIS is far below its chi-square bounds, said in a note
        assert row["verdict"] == "too small" and row["mean"] < 1e-3 * row["expected_mean"]
    assert any("conservative tuning weight" in n for n in s["notes"])


def test_euler_bias_is_warned_with_what_rk4_changes(im_fits: tuple[dict[str, Any], Path]) -> None:
    """At Ts = 5e-5 s the IM's fastest mode (several hundred rad/s) makes forward Euler about 1 % off per time
    constant: warned, with RK4's figure (orders of magnitude smaller)."""
    s, _ = im_fits
    pred = s["prediction"]["without-speed"]
    assert pred["method"] == "euler"
    h = pred["rho_Ts"]
    assert pred["euler_error_per_time_constant"] == pytest.approx(h / 2)
    assert pred["rk4_error_per_time_constant"] < 1e-5 * pred["euler_error_per_time_constant"]
    assert h / 2 > 0.01  # above the 1 % per time constant the warning is given at
    warned = [w for w in s["warnings"] if "forward-Euler prediction is biased" in w]
    assert len(warned) == 2 and all("RK4" in w and f"{pred['rho']:.4g} rad/s" in w for w in warned[1:])


def test_an_rk4_filter_is_not_warned_for_euler(tmp_path: Path) -> None:
    cfg = default_config("im")
    rk4 = dataclasses.replace(cfg, filters=tuple(dataclasses.replace(f, method="rk4") for f in cfg.filters))
    s = estimate(
        _im_recording(tmp_path, 1.0),
        model=get_machine("im"),
        config=rk4,
        out=tmp_path / "out",
        window=(0.0, 0.6),
        figures=False,
    ).to_json()
    assert not any("forward-Euler" in w for w in s["warnings"])
    assert all(p["method"] == "rk4" for p in s["prediction"].values())


def test_truth_is_compared_and_drawn_and_im_indicators_come_from_the_measured_signals(
    im_fits: tuple[dict[str, Any], Path],
) -> None:
    s, out = im_fits
    truth = s["truth"]["without-speed"]
    assert set(truth) == {"i_sa", "i_sb", "psi_ra", "psi_rb", "omega_e", "T_r"}
    assert truth["i_sa"]["reference"] == "the recorded (measured) output"
    assert "reference" not in truth["psi_ra"]  # a true state, not a measurement
    # the reference filter (speed measured) follows the true speed
    assert s["truth"]["with-speed"]["omega_e"]["window"]["rms"] < 1.0
    assert (out / "figures" / "truth_errors.png").is_file()
    assert "measured" in s["observability_flag"]
    import pyarrow.parquet as pq

    ind = pq.read_table(out / "indicators.parquet").to_pandas()  # NaN where undefined (zero flux at the start)
    assert "condition" in ind and "omega_s" in ind
    assert np.isnan(ind["omega_s"].iloc[0])  # the flux starts at zero: omega_s undefined, not 0
    assert any(r["source"] == "measured" and r["indicator"] == "omega_s" for r in s["undefined_indicators"])
    # the recording's states: omega_s at 5 Hz (steady state, the last 0.2 s)
    late = ind["t"].to_numpy() > 0.4
    assert np.median(ind["omega_s"].to_numpy()[late]) == pytest.approx(2 * np.pi * 5, rel=0.05)
