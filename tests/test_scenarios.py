"""The paper's simulation studies (section 5) reproduced: the physics the paper reports, asserted on the
metrics ``driveobs reproduce`` writes into ``summary.json`` (computed by :mod:`driveobs.report.metrics`).

Each scenario is run once per test session (module-scoped fixtures, into a temporary folder, progress bar
off); the tests then read its ``summary.json`` and, for the consistency checks, its Parquet files.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from driveobs.cli import main
from driveobs.errors import DriveObsError
from driveobs.machines import get_machine
from driveobs.report.metrics import Window, error_metrics, indicator_metrics
from driveobs.studies.reproduce import reproduce, run_scenario, write_run
from driveobs.studies.scenario import ScenarioError, list_scenarios, load_scenario

Run = tuple[dict[str, Any], Path]


def _run(name: str, tuning: str, tmp_path_factory: pytest.TempPathFactory) -> Run:
    """Run a scenario with a tuning: the file's own ("paper") through ``reproduce`` as the CLI does, the
    other Q convention ("paper-continuous") through the same steps of the API."""
    out = tmp_path_factory.mktemp(f"{name}-{tuning}")
    if tuning == "paper":
        assert reproduce(name, out, progress=False) == 0
    else:
        write_run(run_scenario(load_scenario(name, tuning=tuning), progress=False), out)
    return json.loads((out / "summary.json").read_text(encoding="utf-8")), out


#: the paper's Q per sample (figure ekf) and the same numbers as a spectral density: both must show the
#: paper's behaviour (the scenario files say so)
TUNINGS = ["paper", "paper-continuous"]


@pytest.fixture(scope="module", params=TUNINGS)
def wrsm(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _run("wrsm-standstill-hf", request.param, tmp_path_factory)


@pytest.fixture(scope="module", params=TUNINGS)
def im(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _run("im-zero-frequency", request.param, tmp_path_factory)


def err(summary: dict[str, Any], window: str, ekf: str, state: str, stat: str = "rms") -> float:
    return float(summary["windows"][window]["errors"][ekf][state][stat])


def ind(summary: dict[str, Any], window: str, source: str, name: str, stat: str = "rms") -> float:
    return float(summary["windows"][window]["indicators"][source][name][stat])


# ---------------------------------------------------------------------------------------------- WRSM, 5.1
def test_wrsm_position_is_not_observable_at_standstill_without_injection(wrsm: Run) -> None:
    """Before the first injection the machine stands still with constant currents: every position gives the
    same currents (V = R I holds for any theta at omega = 0), so the EKF cannot correct its initial 1 rad
    error. Threshold: the RMS error over [0.2, 1) s stays above 0.9 rad (90 % of the initial error) and the
    maximum does not exceed it, i.e. the estimate has not moved towards the truth."""
    s, _ = wrsm
    for window in ("start", "standstill, no injection"):
        assert err(s, window, "ekf", "theta") > 0.9
        assert err(s, window, "ekf", "theta", "max") <= 1.0 + 1e-9


def test_wrsm_position_converges_with_injection_and_stays_while_moving(wrsm: Run) -> None:
    """The 1 kHz field-current injection turns the observability vector (omega_O != omega = 0): within
    0.3 s of its start the position error is below 0.05 rad (about 3 electrical degrees) and stays below it
    after the injection, through the acceleration, the 100 rad/s run and the deceleration (where omega != 0
    makes the machine observable without injection)."""
    s, _ = wrsm
    for window in ("injection, after 0.3 s", "standstill after injection", "acceleration", "moving", "deceleration"):
        assert err(s, window, "ekf", "theta", "max") < 0.05, window
    # the speed estimate follows too; its error "slightly increases with the HF injection" but stays small
    assert err(s, "moving", "ekf", "omega") < 0.5
    assert err(s, "second injection", "ekf", "omega") < 0.05


def test_wrsm_observability_vector_turns_only_with_injection(wrsm: Run) -> None:
    """omega_O - omega (section 3.4) from the true signals: zero at standstill with constant currents (the
    condition of observability fails), oscillating with tens of rad/s under the injection (the RMS shows
    it; the mean of an oscillation is near zero). Thresholds: below 1e-3 rad/s without injection, above
    5 rad/s with it; the same from the EKF's estimates once it has converged."""
    s, _ = wrsm
    for source in ("true", "ekf"):
        assert ind(s, "standstill, no injection", source, "omega_minus_omega_O") < 1e-3
        assert ind(s, "injection, after 0.3 s", source, "omega_minus_omega_O") > 5.0
        assert ind(s, "second injection", source, "omega_minus_omega_O") > 5.0
    assert ind(s, "moving", "true", "omega", "mean") == pytest.approx(100.0)


def test_wrsm_summary_states_the_tuning_and_the_convention(wrsm: Run) -> None:
    s, out = wrsm
    e = s["ekf"]["ekf"]
    assert (e["tuning"], e["q_kind"]) in {("paper", "discrete"), ("paper-continuous", "continuous")}
    assert e["tunings"]["paper"]["Q"] == e["tunings"]["paper-continuous"]["Q"] == [1.0, 1.0, 1.0, 200.0, 5.0]
    assert e["tunings"]["paper"]["R"] == [1.0, 1.0, 1.0]
    assert e["x0"]["theta"] == 1.0 and s["plant"]["x0"]["theta"] == 0.0
    figures = sorted(p.stem for p in (out / "figures").glob("*.png"))
    assert figures == ["observability_vector", "position_estimation", "speed_estimation_error", "speed_profile"]


# ---------------------------------------------------------------------------------------------- IM, 5.2
AFTER_START = ("5 Hz, load ramp", "5 Hz", "ramp down", "zero frequency", "ramp up", "5 Hz, return", "5 Hz, load step")


def test_im_with_speed_measured_converges_everywhere_after_the_start_up(im: Run) -> None:
    """With the speed measured the IM is observable everywhere (eq. cond_obsv_im_w: Delta = -(p/J)(omega_e^2
    + 1/tau_r^2) != 0). After the 0.5 s start-up transient, in every window, zero frequency included: flux
    errors below 0.5 mWb at every sample (under 2 % of |Psi_r| >= 0.03 Wb), resistant-torque error below
    0.2 N m RMS and 0.3 N m at every sample (the lag of a random-walk T_r behind the 16 N m/s load ramps)."""
    s, _ = im
    for window in AFTER_START:
        for psi in ("psi_ra", "psi_rb"):
            assert err(s, window, "with-speed", psi, "max") < 0.5e-3, (window, psi)
        assert err(s, window, "with-speed", "T_r") < 0.2, window
        assert err(s, window, "with-speed", "T_r", "max") < 0.3, window


def test_im_without_speed_converges_at_5_hz(im: Run) -> None:
    """Without the speed the IM is observable while omega_s + d/dt arctan(tau_r omega_e) != 0, i.e. at 5 Hz
    (31.4 rad/s). Same thresholds as with the speed for flux and torque (RMS below 0.2 mWb and 0.2 N m),
    speed error below 0.5 rad/s RMS, in the 5 Hz windows before and after the zero-frequency interval."""
    s, _ = im
    for window in ("5 Hz", "5 Hz, return"):
        for psi in ("psi_ra", "psi_rb"):
            assert err(s, window, "without-speed", psi) < 0.2e-3, (window, psi)
        assert err(s, window, "without-speed", "T_r") < 0.2, window
        assert err(s, window, "without-speed", "omega_e") < 0.5, window


def test_im_without_speed_fails_at_zero_frequency(im: Run) -> None:
    """At zero stator frequency the machine sits on the unobservability line and the load change there (2 to
    6 N m) moves it along the family of equilibria the currents cannot tell apart. Thresholds: the T_r error
    exceeds 1.5 N m RMS (more than a third of the 4 N m change missed, against under 0.2 N m when
    observable), the speed error 0.5 rad/s RMS (20 % of the true -2.5 rad/s) and the larger flux error
    1.5 mWb RMS (5 % of |Psi_r| = 0.03 Wb, ten times the 5 Hz error) -- while the filter with the speed
    measured stays within its 5 Hz accuracy in the same window."""
    s, _ = im
    w = "zero frequency"
    assert err(s, w, "without-speed", "T_r") > 1.5
    assert err(s, w, "without-speed", "omega_e") > 0.5
    assert max(err(s, w, "without-speed", "psi_ra"), err(s, w, "without-speed", "psi_rb")) > 1.5e-3
    assert err(s, w, "with-speed", "T_r") < 0.2
    # once the frequency is back the sensorless filter recovers (the "5 Hz, return" window of the test above)
    assert err(s, "5 Hz, return", "without-speed", "T_r") < 0.1 * err(s, w, "without-speed", "T_r")


def test_im_zero_frequency_is_on_the_unobservability_line(im: Run) -> None:
    """From the true signals: omega_s (the rotor flux's angular velocity) and the condition of
    eq. cond_obsv_im vanish at zero frequency -- RMS below 2 % of their 5 Hz value of 2 pi 5 = 31.4 rad/s
    (the load transient at 3 s leaves a short non-zero part) -- and the speed lies on the line
    omega_e = -(R_r/p) T_m/psi_rd^2 (RMS distance below 0.5 rad/s, against 31 rad/s at 5 Hz). The machine is in
    generator mode there: T_m > 0 while omega_e < 0."""
    s, _ = im
    at_5hz = ind(s, "5 Hz", "true", "condition", "mean")
    assert at_5hz == pytest.approx(2 * math.pi * 5.0, rel=0.01)
    assert ind(s, "zero frequency", "true", "omega_s") < 0.02 * at_5hz
    assert ind(s, "zero frequency", "true", "condition") < 0.02 * at_5hz
    assert ind(s, "zero frequency", "true", "omega_e_minus_line") < 0.5
    # omega_e - omega_e,line is omega_s exactly: the slip relation of section 4.4 holds at every instant
    for window in s["windows"]:
        assert ind(s, window, "true", "omega_e_minus_line") == pytest.approx(
            ind(s, window, "true", "omega_s"), rel=1e-9, abs=1e-12
        )
    assert ind(s, "5 Hz", "true", "omega_e_minus_line") > 30.0
    assert ind(s, "zero frequency", "true", "T_m", "mean") > 0 > ind(s, "zero frequency", "true", "omega_e", "mean")
    # the determinant of eq. delta_im collapses by orders of magnitude
    assert ind(s, "zero frequency", "true", "delta_y2") < 1e-2 * ind(s, "5 Hz", "true", "delta_y2")


# ---------------------------------------------------------------------------------------------- files
def test_output_layout_and_metrics_recomputed_from_the_files(im: Run) -> None:
    """The fixed layout: recording.parquet starts with t, the states, inputs and outputs under their symbol
    names; <label>/estimates.parquet holds t, the states and P_<state>; the summary's numbers are what
    driveobs.report.metrics gives from those files."""
    s, out = im
    plant = get_machine("im_plant")
    rec = pd.read_parquet(out / "recording.parquet")
    head = ["t", *plant.state_names, *plant.input_names]
    assert list(rec.columns[: len(head)]) == head
    assert "T_r" in rec.columns  # the true resistant torque, derived from the two models
    np.testing.assert_allclose(rec["T_r"], rec["T_l"] + 1e-4 * rec["omega_e"] / 4.0, rtol=1e-12, atol=1e-15)
    windows = [Window(name, *v["t"]) for name, v in s["windows"].items()]
    model = get_machine("im")
    for label in ("with-speed", "without-speed"):
        est = pd.read_parquet(out / label / "estimates.parquet")
        assert list(est.columns) == ["t", *model.state_names, *(f"P_{n}" for n in model.state_names)]
        assert (est[[f"P_{n}" for n in model.state_names]].to_numpy() > 0).all()
        again = error_metrics(
            est["t"].to_numpy(),
            {n: est[n].to_numpy() for n in model.state_names},
            {n: rec[n].to_numpy() for n in model.state_names},
            windows,
        )
        for w in windows:
            for n in model.state_names:
                for stat in ("rms", "max"):
                    assert again[w.name][n][stat] == pytest.approx(err(s, w.name, label, n, stat), rel=1e-12)
    ind_true = pd.read_parquet(out / "indicators.parquet")
    stats = indicator_metrics(ind_true["t"].to_numpy(), {"condition": ind_true["condition"].to_numpy()}, windows)
    assert stats["5 Hz"]["condition"]["mean"] == pytest.approx(ind(s, "5 Hz", "true", "condition", "mean"))
    assert {p.stem for p in (out / "figures").glob("*.png")} >= {
        "stator_voltages",
        "speed_estimation",
        "torque_estimation",
        "rotor_fluxes",
        "flux_estimation",
        "observability_indicators",
    }
    assert not list(out.rglob("*.tmp"))  # atomic writes leave no temporary files


def test_wrsm_angles_are_wrapped_in_the_metrics(wrsm: Run) -> None:
    """The true position is recorded unwrapped (it reaches 150 rad); the estimation error is wrapped to
    (-pi, pi] before RMS and maximum."""
    s, out = wrsm
    rec = pd.read_parquet(out / "recording.parquet")
    est = pd.read_parquet(out / "ekf" / "estimates.parquet")
    assert rec["theta"].iloc[-1] == pytest.approx(150.0, abs=1e-6)
    w = [Window("end", 5.0, 6.0)]
    raw = error_metrics(rec["t"], {"theta": est["theta"]}, {"theta": rec["theta"] - 4 * math.pi}, w)
    wrapped = error_metrics(
        rec["t"], {"theta": est["theta"]}, {"theta": rec["theta"] - 4 * math.pi}, w, angles=["theta"]
    )
    assert raw["end"]["theta"]["rms"] > 12.0
    assert wrapped["end"]["theta"]["rms"] == pytest.approx(err(s, "end", "ekf", "theta"), abs=1e-9)


# ---------------------------------------------------------------------------------------------- loader
def test_both_scenarios_are_found_and_both_q_conventions_load() -> None:
    assert {"wrsm-standstill-hf", "im-zero-frequency"} <= set(list_scenarios())
    sc = load_scenario("im-zero-frequency", tuning="paper-continuous")
    cfg = sc.ekf("without-speed").config(sc.plant.Ts)
    assert cfg.q_kind == "continuous"
    np.testing.assert_allclose(np.diag(cfg.Q_discrete), np.array([100, 100, 0.1, 0.1, 1e5, 1e4]) * 5e-5)
    assert load_scenario("wrsm-standstill-hf").ekf("ekf").config(1e-4).q_kind == "discrete"


def _write(tmp_path: Path, text: str) -> Path:
    base = (Path(__file__).parents[1] / "scenarios" / "wrsm-standstill-hf.toml").read_text(encoding="utf-8")
    path = tmp_path / "bad.toml"
    path.write_text(base + text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ("\n[plant.oops]\nx = 1\n", r"bad\.toml: \[plant\] oops: unknown key"),
        ("\n[[windows]]\nname = 'w'\nt = [1.0]\n", r"bad\.toml: \[windows\[11\]\] t: expected 2 numbers"),
        ("\n[[windows]]\nname = 'w'\nt = [0.0, 1.0]\nfoo = 1\n", r"\[windows\[11\]\] foo: unknown key"),
        (
            "\n[[drivers]]\ntype = 'input'\ninput = 'T_l'\nprofile = 0.0\n",
            r"\[drivers\[1\]\] input: 'T_l' is not an input of model 'wrsm'",
        ),
        (
            "\n[[figures]]\nfile = 'x'\ntitle = 'x'\n[[figures.panels]]\nstates = ['theta']\nekfs = ['nope']\n",
            r"\[figures\[4\]\.panels\[0\]\] ekfs: no EKF 'nope'",
        ),
    ],
)
def test_bad_scenario_files_name_the_file_and_the_field(tmp_path: Path, extra: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        load_scenario(_write(tmp_path, extra))


def test_bad_values_are_refused_with_the_field_named(tmp_path: Path) -> None:
    base = (Path(__file__).parents[1] / "scenarios" / "wrsm-standstill-hf.toml").read_text(encoding="utf-8")
    cases = [
        (base.replace("t_end = 6.0", "t_end = 'six'"), r"\[plant\] t_end: expected a number, got a string"),
        (base.replace("theta = 1.0 }", "theta = 1.0, psi = 2.0 }"), r"\[ekf\.ekf\.x0\] psi: not a state"),
        (base.replace('tuning = "paper"', 'tuning = "mine"'), r"\[ekf\.ekf\] tuning: no tuning 'mine'"),
        (
            base.replace("Q = [1.0, 1.0, 1.0, 200.0, 5.0]", "Q = [1.0, 2.0]", 1),
            r"\[ekf\.ekf\.tunings\.paper\] Q: expected 5 diagonal entries \(state order: i_sa",
        ),
        (base.replace("R = [1.0, 1.0, 1.0]", "R = [1.0, -1.0, 1.0]", 1), r"R: the matrix is not positive definite"),
        (base.replace('model = "wrsm"', 'model = "wrsm9"', 1), r"\[plant\] model: unknown machine 'wrsm9'"),
        (base + "\n[scenario2]\n", r"\(top level\) scenario2: unknown key"),
        ("[scenario\n", r"bad\.toml: not valid TOML"),
    ]
    for text, match in cases:
        path = tmp_path / "bad.toml"
        path.write_text(text, encoding="utf-8")
        with pytest.raises(ScenarioError, match=match):
            load_scenario(path)


def test_unknown_scenario_is_one_line_and_exit_code_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ScenarioError, match=r"unknown scenario 'nope'; the scenarios are: .*wrsm-standstill-hf"):
        load_scenario("nope")
    assert issubclass(ScenarioError, DriveObsError)
    assert main(["reproduce", "nope", "--out", str(tmp_path), "--quiet"]) == 2
    err_lines = capsys.readouterr().err.strip().splitlines()
    assert len(err_lines) == 1 and err_lines[0].startswith("driveobs: error: unknown scenario 'nope'")
    assert not any(tmp_path.iterdir())


def _covered(spans: list[list[float]], t0: float, t1: float) -> bool:
    return any(a <= t0 and t1 <= b for a, b in spans)


def _overlaps(spans: list[list[float]], t0: float, t1: float) -> bool:
    return any(a < t1 and t0 < b for a, b in spans)


def test_monitor_flag_marks_the_unobservable_windows(wrsm: Run, im: Run) -> None:
    """The monitor's flag "observability not guaranteed" (summary.json and obs_* channels): raised at the
    WRSM standstill without injection and around the IM's zero stator frequency; not raised while the
    WRSM turns or is injected, nor at 5 Hz. Margins of 0.05-0.3 s leave room for the hysteresis (tau = 20 ms)
    and for the profile ramps."""
    summary, out = wrsm
    spans = summary["observability_flag"]["true"]["spans"]
    assert _covered(spans, 0.05, 0.95)  # standstill, no injection
    assert not _overlaps(spans, 1.05, 1.45)  # injection
    assert not _overlaps(spans, 2.6, 3.4)  # moving at 100 rad/s
    assert summary["observability_flag"]["ekf"]["spans"]  # from the estimate too
    rec = pd.read_parquet(out / "recording.parquet")
    assert any(c.startswith("obs_") for c in rec.columns)
    summary, _ = im
    spans = summary["observability_flag"]["true"]["spans"]
    zero = summary["windows"]["zero frequency"]["t"]
    assert _covered(spans, zero[0] + 0.3, zero[1] - 0.3)
    five = summary["windows"]["5 Hz"]["t"]
    assert not _overlaps(spans, five[0] + 0.1, five[1])


def test_a_bad_scenario_value_is_named_with_its_line(tmp_path: Path) -> None:
    """The message ends with the line of the key (tomllib gives no positions: driveobs.tomltable finds it)."""
    base = (Path(__file__).parents[1] / "scenarios" / "wrsm-standstill-hf.toml").read_text(encoding="utf-8")
    lines = base.splitlines()
    for old, new, match in [
        ("t_end = 6.0", "t_end = 'six'", r"\[plant\] t_end: expected a number, got a string 'six'"),
        ('tuning = "paper"', 'tuning = "mine"', r"\[ekf\.ekf\] tuning: no tuning 'mine'"),
    ]:
        line = next(i + 1 for i, text in enumerate(lines) if text.startswith(old))
        path = tmp_path / "bad.toml"
        path.write_text(base.replace(old, new, 1), encoding="utf-8")
        with pytest.raises(ScenarioError, match=rf"bad\.toml: {match}.* \(line {line}\)$"):
            load_scenario(path)
