"""The closed-loop scenarios of the synchronous machines (driveobs.studies.closedloop): the IPMSM through
standstill under load (pmsm-sensorless-standstill) and the WRSM's sensorless start with field-current
injection (wrsm-sensorless-start); the summary's metrics per observer and window, the generalised scenario
format ([load] torque on a constant state, [closed_loop] i_d and field, [[injections]] runs, [noise]) and its
refusals."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from driveobs.errors import ScenarioError
from driveobs.flux import SynchronousFlux
from driveobs.machines import get_machine
from driveobs.recording import Recording
from driveobs.studies.closedloop import load_closed_loop, run_closed_loop
from driveobs.studies.closedloop.run import held_rotor, reproduce_closed_loop
from driveobs.studies.reproduce import reproduce
from driveobs.studies.scenario import find_scenario

PMSM = "pmsm-sensorless-standstill"
WRSM = "wrsm-sensorless-start"
PMSM_END = 3.6  # shortened: at speed, standstill, through the reversal (the -60 rad/s window is left out)
WRSM_END = 2.0  # shortened: standstill, start, 0.3 s of moving
W_PMSM = 60.0  # rad/s: the PMSM's speed reference
W_WRSM = 100.0  # rad/s: the WRSM's


def _run(tmp: pytest.TempPathFactory, name: str, t_end: float) -> tuple[Path, dict[str, Any]]:
    out = tmp.mktemp(name) / "run"
    assert reproduce_closed_loop(name, out, progress=False, t_end=t_end) == 0
    return out, json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def pmsm(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    return _run(tmp_path_factory, PMSM, PMSM_END)


@pytest.fixture(scope="module")
def wrsm(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    return _run(tmp_path_factory, WRSM, WRSM_END)


def _w(summary: dict[str, Any], run: str, window: str) -> dict[str, Any]:
    return summary["runs"][run]["windows"][window]


def _deg(rad: float) -> float:
    return math.degrees(rad)


# ---------------------------------------------------------------------------------------------- the IPMSM
def test_pmsm_files_and_layout(pmsm: tuple[Path, dict[str, Any]]) -> None:
    out, s = pmsm
    assert list(s["runs"]) == ["sensored", "active_flux", "ekf", "hf_injection"]
    assert list(s["runs"]["ekf"]["windows"]) == ["at speed", "standstill", "through reversal"]
    assert s["line"] is None  # a synchronous machine has no unobservability line
    assert s["load"]["kind"] == "state" and s["load"]["unit"] == "N m"  # T_l of ipmsm_mech: a constant state
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["angle_error.png", "speed.png"]
    for label in ("active_flux", "ekf", "hf_injection"):
        rec = Recording.load_parquet(out / label / "estimates.parquet")
        for name in ("omega", "theta", "T_l", "theta_hat", "omega_hat", "angle_error", "omega_ref", "i_q_ref"):
            assert name in rec, (label, name)
        assert rec["T_l"][-1] == pytest.approx(5.0)  # the load state imposed from [load] torque
    ekf = Recording.load_parquet(out / "ekf" / "estimates.parquet")
    assert "omega_state_hat" in ekf and "theta_state_hat" in ekf  # the EKF's state estimates, renamed
    assert s["controller"]["i_d_ref"] == 0.0 and s["controller"]["field_controller"] is None


def test_pmsm_sensored_drive_and_monitor(pmsm: tuple[Path, dict[str, Any]]) -> None:
    """The sensored drive holds the speed through standstill under the load; the monitor (true signals) flags
    the standstill, where omega = omega_O = 0, and not the run at speed."""
    _, s = pmsm
    assert not s["runs"]["sensored"]["lost_control"]
    for window in ("at speed", "standstill"):
        m = _w(s, "sensored", window)
        assert m["angle_error_max"] == 0.0
        assert m["speed_error_max"] < 0.04 * W_PMSM, window  # measured 0.95 and 1.02 rad/s
    flagged = sum(b - a for a, b in _w(s, "sensored", "standstill")["monitor_flag"]["true"])
    assert flagged > 0.5  # of the 0.8 s window (measured 0.64 s: the flag's RMS filter and hysteresis)
    assert _w(s, "sensored", "at speed")["monitor_flag"]["true"] == []


def test_pmsm_injection_holds_through_standstill(pmsm: tuple[Path, dict[str, Any]]) -> None:
    """The HF injection sees the saliency at any speed: control holds (measured angle error at most 0.6, 0.03
    and 1.0 degrees at speed, at standstill and through the reversal)."""
    _, s = pmsm
    assert not s["runs"]["hf_injection"]["lost_control"]
    for window, angle, speed in (("at speed", 2.0, 0.04), ("standstill", 1.0, 0.04), ("through reversal", 2.0, 0.1)):
        m = _w(s, "hf_injection", window)
        assert _deg(m["angle_error_max"]) < angle, window
        assert m["speed_error_max"] < speed * W_PMSM, window
        assert not m["lost_control"]


@pytest.mark.parametrize("label", ["active_flux", "ekf"])
def test_pmsm_back_emf_and_ekf_lose_control_at_standstill(pmsm: tuple[Path, dict[str, Any]], label: str) -> None:
    """The expected physics (section 3.4): at speed both hold the angle within a degree or two although their
    R_s is 40 % high; at standstill the back-EMF vanishes and the angle is not observable, the error the
    resistance mismatch drives is no longer corrected and grows past 45 degrees (measured maximum: active flux
    61 degrees, EKF 55 degrees): lost control, during the standstill."""
    _, s = pmsm
    at_speed, still = _w(s, label, "at speed"), _w(s, label, "standstill")
    assert not at_speed["lost_control"] and _deg(at_speed["angle_error_max"]) < 2.0
    assert still["lost_control"] and _deg(still["angle_error_max"]) > 45.0
    run = s["runs"][label]
    assert run["lost_control"] and 2.0 < run["lost_control_at"] < 3.0
    assert _w(s, label, "through reversal")["lost_control"]


def test_pmsm_with_measurement_noise(tmp_path: Path) -> None:
    """[noise]: white noise on the measured currents, seen by the controller and the observer; the injection
    still holds the standstill (shortened run, the HF observer alone)."""
    text = find_scenario(PMSM).read_text(encoding="utf-8")
    text = text.replace("[lost_control]", "[noise]\nstd = { i_sa = 0.05, i_sb = 0.05 }\nseed = 7\n\n[lost_control]", 1)
    path = tmp_path / "noisy.toml"
    path.write_text(text, encoding="utf-8")
    sc = load_closed_loop(path).shortened(3.0)
    sc = dataclasses.replace(sc, observers=tuple(o for o in sc.observers if o.label == "hf_injection"))
    run = run_closed_loop(sc, progress=False)
    rec = run.recordings["hf_injection"]
    err = rec["i_sa_meas"] - rec["i_sa"]
    assert float(np.std(err)) == pytest.approx(0.05, rel=0.05)
    m = run.summary.runs["hf_injection"].windows["standstill"]
    assert not m.lost_control and m.angle_error_max is not None and _deg(m.angle_error_max) < 2.0
    assert run.summary.noise == {"std": {"i_sa": 0.05, "i_sb": 0.05}, "quantum": {}, "in_feedback": True, "seed": 7}


# ---------------------------------------------------------------------------------------------- the WRSM
def test_wrsm_field_controller_and_tuning_from_the_equations(wrsm: tuple[Path, dict[str, Any]]) -> None:
    """The field PI acts on the declared rotor current with the input found from the equations; its IMC gains
    and the speed loop's torque constant come from the model with the field held at 4 A."""
    _, s = wrsm
    v = get_machine("wrsm_mech").parameter_values
    fc = s["controller"]["field_controller"]
    assert (fc["current"], fc["voltage"]) == ("i_f", "v_f")
    L_f = v["L_f"] - v["M_f"] ** 2 / v["L_d"]  # d f[i_f]/d v_f = L_d / (L_d L_f - M_f^2)
    assert fc["L"] == pytest.approx(L_f, rel=1e-12) and fc["R"] == pytest.approx(v["R_f"], rel=1e-12)
    assert fc["kp"] == pytest.approx(L_f * 5000.0, rel=1e-12) and fc["ki"] == pytest.approx(v["R_f"] * 5000.0)
    derived = s["controller"]["derived"]
    k = v["p"] / v["J"] * 1.5 * v["p"] * v["M_f"] * 4.0  # d(domega/dt)/d i_q = p/J 3/2 p M_f i_f
    assert derived["speed_gain"] == pytest.approx(k, rel=1e-9)
    assert derived["L_d"] == pytest.approx(v["L_d"], rel=1e-9)  # the field held: the full d inductance
    assert s["controller"]["gains"]["psi_r"] == pytest.approx(v["M_f"] * 4.0, rel=1e-9)
    assert s["injections"][0]["target"] == "i_f_ref" and s["injections"][0]["runs"] == ["ekf_field_hf"]


def test_wrsm_field_injection_makes_the_start_observable(wrsm: tuple[Path, dict[str, Any]]) -> None:
    """Section 5.1 in closed loop: with the 1 kHz field-current injection the EKF finds the rotor angle at
    standstill within milliseconds of the 1 rad initial error and the drive starts (measured angle error at
    most 0.0007, 0.04 and 0.7 degrees); the monitor on that run's signals sees the observability."""
    out, s = wrsm
    assert not s["runs"]["ekf_field_hf"]["lost_control"]
    for window, angle in (("standstill, unloaded", 0.1), ("standstill, loaded", 0.5), ("start", 2.0)):
        m = _w(s, "ekf_field_hf", window)
        assert _deg(m["angle_error_max"]) < angle, window
        assert m["speed_error_max"] < 0.06 * W_WRSM, window
    assert _w(s, "ekf_field_hf", "standstill, unloaded")["monitor_flag"]["true"] == []
    rec = Recording.load_parquet(out / "ekf_field_hf" / "estimates.parquet")
    i_f = rec["i_f"][(rec.t > 0.1) & (rec.t < 0.3)]
    # the field current carries the injection: 0.5 A on the set-point, measured 0.37 A peak in the samples (the
    # field loop's gain at 1 kHz with a 5000 rad/s bandwidth)
    assert 0.3 < 0.5 * (np.max(i_f) - np.min(i_f)) < 0.6


def test_wrsm_without_injection_is_blind_at_standstill(wrsm: tuple[Path, dict[str, Any]]) -> None:
    """The same EKF without the injection: constant currents at standstill, the angle is not observable
    (omega = omega_O = 0, the monitor flags it, from the true signals and from the estimates) and the 1 rad
    error stays: lost control. The load's current build-up turns the observability vector and the filter
    finds the angle (as the open-loop study noted for a start from zero currents); then it starts and moves
    as the injected one does. The active-flux observer never finds the angle at standstill."""
    _, s = wrsm
    blind = _w(s, "ekf", "standstill, unloaded")
    assert blind["lost_control"] and blind["angle_error_rms"] == pytest.approx(1.0, abs=0.01)
    assert blind["monitor_flag"]["true"] == [[0.05, 0.3]] and blind["monitor_flag"]["estimated"] == [[0.05, 0.3]]
    spans = s["runs"]["ekf"]["lost_control_spans"]
    assert spans and spans[0][0] == pytest.approx(0.05) and spans[-1][1] < 0.4
    assert _deg(_w(s, "ekf", "start")["angle_error_max"]) < 2.0
    assert _deg(_w(s, "ekf", "moving")["angle_error_max"]) < 1.0
    af = s["runs"]["active_flux"]
    assert af["lost_control"] and _w(s, "active_flux", "standstill, loaded")["lost_control"]
    assert _deg(_w(s, "active_flux", "moving")["angle_error_max"]) < 1.0


def test_held_rotor_and_the_kalman_observer_wiring() -> None:
    m = get_machine("wrsm_mech")
    held = held_rotor(m, 4.0)
    assert held.state_names == ("i_sa", "i_sb", "omega", "theta", "T_l") and held.input_names == ("v_sa", "v_sb")
    assert isinstance(held.flux, SynchronousFlux) and held.flux.rotor == ()
    from driveobs.estimation import EKFConfig
    from driveobs.observers.kalman import build_ekf

    model = get_machine("ipmsm")
    cfg = EKFConfig(Q=[1, 1, 1, 1], R=[1, 1], P0=[1, 1, 1, 1], x0=[0, 0, 0, 0], Ts=1e-4, label="e")
    step = build_ekf(model, cfg, 1e-4)
    assert len(set(step.outputs)) == len(step.outputs) and step.outputs[:2] == ("theta_hat", "omega_hat")
    assert step.inputs == ("v_sa", "v_sb")


# ---------------------------------------------------------------------------------------------- the format
def _edited(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = find_scenario(name).read_text(encoding="utf-8")
    assert old in text, old
    path = tmp_path / "mine.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("name", "old", "new", "message"),
    [
        (
            PMSM,
            'name = "T_l"',
            'name = "omega"',
            r"\[load\] name: 'omega' is neither an input nor a constant state \(d/dt = 0\) of model 'ipmsm_mech'",
        ),
        (PMSM, "torque = {", "per_line = {", r"\[load\] per_line: the plant 'ipmsm_mech' is not an induction"),
        (PMSM, "torque = {", "per_line = 1.0\ntorque = {", r"\[load\] torque: give exactly one of torque"),
        (PMSM, "i_d = 0.0", "flux = 0.1", r"\[closed_loop\] flux: only an induction machine has a rotor-flux"),
        (PMSM, 'kind = "ekf"', 'kind = "mystery"', r"the registry has: .*active_flux, injection"),
        (PMSM, "amplitude = 15.0", "", r"\[observers\.hf_injection\] amplitude: is required"),
        (PMSM, 'waveform = "pulsating"', 'waveform = "triangle"', r"InjectionConfig\.kind: expected 'pulsating'"),
        (PMSM, "[observers.ekf]", "[observers.sensored]", r"\[observers\] sensored: the label 'sensored' is"),
        (
            WRSM,
            'runs = ["ekf_field_hf"]',
            'runs = ["nobody"]',
            r"\[injections\[0\]\] runs: 'nobody' is not a run of this scenario \(runs: active_flux, ekf, ekf_field_hf",
        ),
        (
            WRSM,
            "[closed_loop.field]\ni_ref = 4.0",
            "[unused]\ni_ref = 4.0",
            r"\[closed_loop.field\]: the plant 'wrsm_mech' has the rotor circuit 'i_f': a field controller",
        ),
        (WRSM, "[plant.x0]\ni_f = 4.0", "[plant.x0]\ni_x = 4.0", r"\[plant\.x0\] i_x: not a state of model"),
    ],
)
def test_bad_files_are_refused_with_the_key(tmp_path: Path, name: str, old: str, new: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        load_closed_loop(_edited(tmp_path, name, old, new))


def test_noise_needs_a_seed_and_a_field_needs_a_rotor(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"\[noise\] seed: is required"):
        load_closed_loop(_edited(tmp_path, PMSM, "[lost_control]", "[noise]\nstd = { i_sa = 0.05 }\n[lost_control]"))
    with pytest.raises(ScenarioError, match=r"\[closed_loop.field\]: the plant 'ipmsm_mech' declares no rotor"):
        field = "\n[closed_loop.field]\ni_ref = 1.0\nbandwidth = 1.0\n\n[load]\nname"
        load_closed_loop(_edited(tmp_path, PMSM, "\n[load]\nname", field))


def test_reproduce_dispatches_a_synchronous_scenario(tmp_path: Path) -> None:
    from driveobs.params import ParameterValues

    given = ParameterValues((("R_s", 2e-2, "--param", "ohm"),))
    with pytest.raises(ScenarioError, match=r"--param/--params are not supported for closed-loop scenarios"):
        reproduce(WRSM, tmp_path / "out", progress=False, parameters=given)
    assert not (tmp_path / "out").exists()
