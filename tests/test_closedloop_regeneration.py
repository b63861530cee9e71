"""The closed-loop scenario im-sensorless-regeneration: every IM observer, with its model's stator
resistance 8 % low (a warm winding), holds speed control while motoring at 1 Hz and loses it on or near the
unobservability line (omega_s = 0) in regeneration; the sensored drive holds throughout. The same drive with
exact observer models is im-sensorless-regeneration-exact (tests/test_closedloop_scenario.py)."""

from __future__ import annotations

import math
from typing import Any

import pytest

from driveobs.studies.closedloop import load_closed_loop, run_closed_loop

OBSERVERS = ("ekf", "ukf", "mras", "adaptive-hinkkanen", "adaptive-kubota")
T_END = 5.0  # motoring, onto the line, on it, leaving it (the losses happen by 4.5 s)


@pytest.fixture(scope="module")
def summary() -> Any:
    sc = load_closed_loop("im-sensorless-regeneration").shortened(T_END)
    return run_closed_loop(sc, progress=False).summary


def test_the_observer_models_are_the_plant_with_a_low_stator_resistance() -> None:
    sc = load_closed_loop("im-sensorless-regeneration")
    plant = sc.plant.parameter_values
    for o in sc.observers:
        p = o.model.parameter_values
        assert p["R_s"] == pytest.approx(0.92 * plant["R_s"])
        assert all(p[k] == plant[k] for k in ("R_r", "L_s", "L_r", "M"))


def test_the_sensored_drive_holds_everywhere(summary: Any) -> None:
    assert not summary.runs["sensored"].lost_control


@pytest.mark.parametrize("label", OBSERVERS)
def test_each_observer_holds_motoring_and_loses_control_on_or_near_the_line(summary: Any, label: str) -> None:
    run = summary.runs[label]
    motoring = run.windows["motoring"]
    assert not motoring.lost_control
    assert motoring.angle_error_max < math.radians(30)
    assert run.lost_control
    # lost after the load reached the line's neighbourhood (the ramp onto it starts at 2 s), never before
    assert 2.8 <= run.lost_control_at <= 4.9


@pytest.mark.parametrize("label", ["adaptive-hinkkanen", "adaptive-kubota"])
def test_the_adaptive_observers_lose_control_on_the_line_itself(summary: Any, label: str) -> None:
    on = summary.runs[label].windows["on the line"]
    assert on.lost_control
    assert on.angle_error_max > math.pi / 4
