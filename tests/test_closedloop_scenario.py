"""The closed-loop scenario im-sensorless-regeneration-exact (driveobs.studies.closedloop): sensorless speed control
of the IM motoring, on its unobservability line (omega_s = 0, regenerating), beyond it and motoring again;
the summary's metrics per observer and window with exact observer models (no loss of control: the estimation
error is no longer corrected on the line), the files, and the refusals of bad scenario files."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from driveobs.errors import ScenarioError
from driveobs.recording import Recording
from driveobs.studies.closedloop import LostControlRule, load_closed_loop, lost_control_spans
from driveobs.studies.reproduce import reproduce
from driveobs.studies.scenario import find_scenario

NAME = "im-sensorless-regeneration-exact"
T_END = 5.4  # shortened: motoring, on the line, regenerating beyond it (the return to motoring is left out)
OBSERVERS = ("ekf", "ukf", "mras", "adaptive-hinkkanen", "adaptive-kubota")


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    from driveobs.studies.closedloop.run import reproduce_closed_loop

    out = tmp_path_factory.mktemp("closedloop") / "run"
    assert reproduce_closed_loop(NAME, out, progress=False, t_end=T_END) == 0
    return out, json.loads((out / "summary.json").read_text())


def _w(summary: dict[str, Any], run: str, window: str) -> dict[str, Any]:
    return summary["runs"][run]["windows"][window]


def test_files_and_layout(result: tuple[Path, dict[str, Any]]) -> None:
    out, s = result
    assert (out / "recording.parquet").is_file()
    for label in OBSERVERS:
        rec = Recording.load_parquet(out / label / "estimates.parquet")
        for name in ("omega_e", "psi_ra", "T_r", "theta_hat", "omega_hat", "angle_error", "omega_ref", "i_q_ref"):
            assert name in rec, name
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "angle_error.png",
        "operating_point.png",
        "speed.png",
    ]
    assert list(s["runs"]) == ["sensored", *OBSERVERS]
    assert list(s["runs"]["ekf"]["windows"]) == ["motoring", "on the line", "regenerating"]
    for run in s["runs"].values():
        assert run["timings_s"]["simulated_per_wall_second"] > 1.0


def test_the_load_puts_the_sensored_drive_on_the_line(result: tuple[Path, dict[str, Any]]) -> None:
    _, s = result
    line = s["line"]
    # the line torque at the speed reference: omega_e = slope T_m with slope = -2/3 R_r / (p psi_rd^2)
    slope = -2.0 / 3.0 * 1.5e-3 / (4.0 * line["psi_rd"] ** 2)
    assert line["slope"] == pytest.approx(slope, rel=1e-9)
    assert line["T_line"] == pytest.approx(2 * math.pi / slope, rel=1e-9)
    on = _w(s, "sensored", "on the line")
    assert abs(on["omega_s_mean"]) < 1e-3  # the rotor flux stands still
    assert _w(s, "sensored", "motoring")["omega_s_mean"] > 5.0
    assert _w(s, "sensored", "regenerating")["omega_s_mean"] < -5.0
    crossings = s["runs"]["sensored"]["line_crossings"]
    assert crossings and all(2.0 < t < 4.5 for t in crossings)
    assert on["monitor_flag"]["true"] == [[3.0, 4.0]]  # the monitor flags the whole window
    assert _w(s, "sensored", "motoring")["monitor_flag"]["true"] == []
    assert not s["runs"]["sensored"]["lost_control"]


def test_ekf_holds_control_when_motoring(result: tuple[Path, dict[str, Any]]) -> None:
    _, s = result
    w_ref = s["line"]["speed_ref"]
    for label in OBSERVERS:
        m = _w(s, label, "motoring")
        assert not m["lost_control"]
        assert m["speed_error_max"] < 0.01 * w_ref, label
        assert math.degrees(m["angle_error_max"]) < 5.0, label


@pytest.mark.parametrize(("label", "factor"), [("ekf", 100.0), ("ukf", 2.0), ("adaptive-hinkkanen", 10.0)])
def test_estimation_degrades_on_the_line(result: tuple[Path, dict[str, Any]], label: str, factor: float) -> None:
    """The expected physics: where omega_s = 0 the currents cannot tell the speed, so the filter's speed error
    is no longer corrected: the error it had when reaching the line stays (measured, rms speed-estimation
    error motoring / on the line / beyond it: EKF 1e-4 / 0.098 / 3e-4 rad/s, UKF 0.0025 / 0.0088 / 0.0016,
    Hinkkanen 4e-4 / 0.012 / 5e-4) and falls again beyond the line. The MRAS (4e-4 / 9e-4 / 7e-3) and the
    Kubota gain (0.023 / 0.012 / 2e-4) show no such step in these windows. With this noise-free plant and
    exact parameters the errors stay below the lost-control limits: the drive degrades on the line without
    losing control (reported, not hidden)."""
    _, s = result
    mot, on, reg = (_w(s, label, w) for w in ("motoring", "on the line", "regenerating"))
    assert on["speed_estimation_error_rms"] > factor * mot["speed_estimation_error_rms"]
    assert on["angle_error_rms"] > factor * mot["angle_error_rms"]
    assert reg["speed_estimation_error_rms"] < 0.5 * on["speed_estimation_error_rms"]
    if label in ("ekf", "ukf"):  # the Kalman filters estimate the monitor's whole state: its flag from them
        assert on["monitor_flag"]["estimated"] == [[3.0, 4.0]]
    assert on["lost_control"] is False and math.degrees(on["angle_error_max"]) < 45.0


def test_lost_control_needs_a_sustained_violation() -> None:
    t = np.arange(1001, dtype=np.float64) * 1e-3
    rule = LostControlRule(angle=math.pi / 4, speed_fraction=0.2, rated_speed=100.0, min_duration=0.05)
    angle = np.zeros(t.shape)
    speed = np.zeros(t.shape)
    angle[100:130] = 1.0  # 30 ms above 45 degrees: not lost
    speed[500:600] = -25.0  # 100 ms above 20 % of the rated speed: lost
    assert lost_control_spans(t, angle, speed, rule) == [(0.5, 0.6)]
    with pytest.raises(ScenarioError, match=r"LostControlRule\.angle: at most pi"):
        LostControlRule(angle=4.0, speed_fraction=0.2, rated_speed=1.0, min_duration=1.0)


def _edited(tmp_path: Path, old: str, new: str) -> Path:
    text = find_scenario(NAME).read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "mine.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            'kind = "ukf"',
            'kind = "mystery"',
            r"\[observers\.ukf\] kind: unknown observer kind 'mystery'; the registry has: ekf, ukf, mras, adaptive",
        ),
        ("min_duration = 0.05", "min_duration = 0.05\nwhatever = 1", r"\[lost_control\] whatever: unknown key"),
        ('input = "T_l"', 'input = "T_x"', r"\[load\] input: 'T_x' is not an input of model 'im_plant'"),
        ("R = [1e-3, 1e-3]", "R = [1e-3]", r"\[observers\.ekf\] R: expected 2 diagonal entries"),
        ("i_max = 600.0", "i_max = -1.0", r"\[closed_loop\] i_max: .*positive"),
    ],
)
def test_bad_files_are_refused_with_the_key(tmp_path: Path, old: str, new: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        load_closed_loop(_edited(tmp_path, old, new))


def test_reproduce_dispatches_and_refuses_parameters(tmp_path: Path) -> None:
    from driveobs.params import ParameterValues

    given = ParameterValues((("R_r", 2e-3, "--param", "ohm"),))
    with pytest.raises(ScenarioError, match=r"--param/--params are not supported for closed-loop scenarios"):
        reproduce(NAME, tmp_path / "out", progress=False, parameters=given)
    assert not (tmp_path / "out").exists()  # refused before anything runs
