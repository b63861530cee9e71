"""``driveobs map im --kind closed-loop``: the closed-loop map of sensorless IM speed control."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from driveobs.cli import main
from driveobs.errors import MapError
from driveobs.studies.maps.axis import Axis
from driveobs.studies.maps.closedloop import ClosedLoopMapSettings, closed_loop_map

SHORT = ClosedLoopMapSettings(t_magnetise=0.3, t_ramp=0.3, t_settle=0.4, t_judge=0.2)


def test_a_small_map_holds_in_motoring_and_records_every_run() -> None:
    mp = closed_loop_map(
        "im-sensorless-regeneration",
        Axis("omega_ref", 10.0, 20.0, 2, "rad/s"),
        Axis("T_l", 0.0, 20.0, 2, "N m"),
        observers=["mras"],
        settings=SHORT,
        workers=1,
    )
    assert mp.kind == "im_closed_loop" and len(mp) == 4
    assert mp.info["runs"] == ["sensored", "mras"]
    # motoring points (positive speed, braking load) are far from the line: both hold them
    assert not mp.columns["lost_sensored"].any() and not mp.columns["lost_mras"].any()
    assert np.all(mp.columns["speed_error_rms_sensored"] < 0.05)
    assert np.all(mp.columns["angle_error_rms_sensored"] < 1e-12)  # the sensored run uses the true angle
    # the line torque at each speed comes from the plant's line: T_line = omega / slope, negative at omega > 0
    slope = mp.info["unobservability_line"]["slope"]
    assert slope < 0
    np.testing.assert_allclose(mp.columns["T_line"], mp.columns["omega_ref"] / slope)


def test_the_command_writes_the_map_and_refuses_what_does_not_apply(tmp_path, capsys) -> None:
    out = tmp_path / "m"
    args = ["map", "im", "--kind", "closed-loop", "--observers", "mras", "--workers", "1"]
    assert main([*args, "--envelope", "omega_ref=5:10:2", "T_l=0:5:2", "--out", str(out)]) == 0
    summary = json.loads((out / "map.json").read_text())
    assert summary["kind"] == "im_closed_loop" and summary["points"] == 4
    assert set(pd.read_parquet(out / "map.parquet").columns) >= {"lost_mras", "lost_sensored", "load_per_line"}
    assert (out / "map.png").stat().st_size > 10_000
    assert main(["map", "ipmsm", "--kind", "closed-loop", "--out", str(tmp_path / "x")]) != 0
    assert "not an induction machine" in capsys.readouterr().err
    assert main([*args[:4], "--observers", "nope", "--out", str(tmp_path / "y")]) != 0
    assert "has no observer 'nope'" in capsys.readouterr().err
    assert main([*args, "--param", "R_s=0.003", "--out", str(tmp_path / "z")]) != 0
    assert "from its scenario" in capsys.readouterr().err
    assert main([*args[:4], "--scenario", "wrsm-standstill-hf", "--out", str(tmp_path / "w")]) != 0
    assert "not a closed-loop scenario" in capsys.readouterr().err


def test_settings_are_checked() -> None:
    with pytest.raises(MapError, match="t_judge"):
        ClosedLoopMapSettings(t_settle=0.5, t_judge=1.0)
    with pytest.raises(MapError, match="t_ramp"):
        ClosedLoopMapSettings(t_ramp=-1.0)
