"""``driveobs sweep`` of a closed-loop scenario (``study = "closed_loop"``, issue 12): the loss of control as a
metric of a sweep over the observers' model parameters and the load level.

The physics checked: the speed-adaptive observer with Kubota's gain keeps control of the appendix IM at 1 Hz
motoring and on the unobservability line with its exact R_s, and loses it on the line with R_s 8 % low (the
missing voltage is the only "EMF" it sees there: omega_s = 0), while it keeps control when motoring with the
same error; the sensored reference never loses control. Two Dask workers give the serial rows bit for bit.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from driveobs.errors import SweepError
from driveobs.simulation.profiles import Scaled
from driveobs.studies.sweep.closedloop_study import ClosedLoopStudy, LoadLevel, first_ramp
from driveobs.studies.sweep.design import design
from driveobs.studies.sweep.execute import read_results, run_sweep
from driveobs.studies.sweep.load import load_sweep
from driveobs.studies.sweep.registry import get_study
from driveobs.studies.sweep.rerun import rerun_detail
from driveobs.studies.sweep.spec import SweepSpec

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "im-closed-loop-rs.toml"

HEAD = """
[sweep]
study = "closed_loop"
scenario = "{scenario}"
{extra}
seed = 3
chunk = 2

[sweep.set]
"plant.t_end" = 3.0
"""

TINY = """
[[axis]]
name = "R_s"
target = "observer.R_s"
values = [0.92, 1.0]

[[axis]]
name = "load"
target = "load.per_line"
values = [-0.5, 1.0]
"""


def write(
    tmp_path: Path,
    axes: str,
    extra: str = 'observers = ["adaptive-kubota"]',
    scenario: str = "im-sensorless-regeneration-exact",
    name: str = "s.toml",
) -> Path:
    p = tmp_path / name
    p.write_text(HEAD.format(scenario=scenario, extra=extra) + axes, encoding="utf-8")
    return p


# ---------------------------------------------------------------------------------------------- refusals
BAD = [
    (TINY, 'observers = ["nope"]', "im-sensorless-regeneration-exact", r"\[sweep\] observers: .*no observer 'nope'"),
    (
        '[[axis]]\ntarget = "observer.mras.R_s"\nvalues = [1.0]\n',
        'observers = ["adaptive-kubota"]',
        "im-sensorless-regeneration-exact",
        r"\[axis\[0\]\] target: 'observer.mras.R_s': no observer 'mras' is run",
    ),
    (
        '[[axis]]\ntarget = "observer.L_q"\nvalues = [1.0]\n',
        "",
        "im-sensorless-regeneration-exact",
        r"\[axis\[0\]\] target: 'observer.L_q': no observer's model has a parameter 'L_q'",
    ),
    (
        '[[axis]]\ntarget = "plant.R_x"\nvalues = [1.0]\n',
        "",
        "im-sensorless-regeneration-exact",
        r"\[axis\[0\]\] target: 'plant.R_x': the plant model 'im_plant' has no parameter",
    ),
    (
        '[[axis]]\ntarget = "noise.scale"\nvalues = [1.0]\n',
        "",
        "im-sensorless-regeneration-exact",
        r"'noise.scale': the scenario 'im-sensorless-regeneration-exact' has no \[noise\]",
    ),
    (
        '[[axis]]\ntarget = "Q_scale"\nvalues = [1.0]\n',
        "",
        "im-sensorless-regeneration-exact",
        r"\[axis\[0\]\] target: 'Q_scale': a closed-loop study has no Q or R",
    ),
    (TINY, 'ekfs = ["ekf"]', "im-sensorless-regeneration-exact", r"\[sweep\] ekfs: not used by study = 'closed_loop'"),
    (
        '[[axis]]\ntarget = "load.per_line"\nvalues = [1.0]\n',
        "",
        "pmsm-sensorless-standstill",
        r"'load.per_line': the plant 'ipmsm_mech' has no line torque",
    ),
    (TINY, "", "im-zero-frequency", r"\[sweep\] scenario: .*not a closed-loop scenario"),
    (
        TINY + '[metrics]\nerrors = ["omega_e"]\n',
        "",
        "im-sensorless-regeneration-exact",
        r"\[metrics\] errors: 'omega_e': a closed-loop study keeps the errors speed_error",
    ),
    (TINY + "[metrics]\nnis = true\n", "", "im-sensorless-regeneration-exact", r"\[metrics\] nis: not a metric"),
]


@pytest.mark.parametrize(("axes", "extra", "scenario", "pattern"), BAD)
def test_a_bad_closed_loop_sweep_is_refused_naming_the_field(
    tmp_path: Path, axes: str, extra: str, scenario: str, pattern: str
) -> None:
    path = write(tmp_path, axes, extra, scenario)
    with pytest.raises(SweepError, match=pattern) as info:
        load_sweep(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_a_closed_loop_target_is_refused_by_the_other_studies(tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text('[sweep]\nscenario = "im-zero-frequency"\n[[axis]]\ntarget = "load.scale"\nvalues = [1.0]\n')
    with pytest.raises(SweepError, match=r"\[axis\[0\]\] target: 'load.scale': only a closed-loop study has it"):
        load_sweep(p)


# ---------------------------------------------------------------------------------------------- one run's scenario
def test_the_run_scenario_carries_every_edit(tmp_path: Path) -> None:
    axes = """
[[axis]]
name = "R_s"
target = "observer.adaptive-kubota.R_s"
values = [0.9]
[[axis]]
name = "plant_R_r"
target = "plant.R_r"
factor = true
values = [1.1]
[[axis]]
name = "speed"
target = "speed_ref.scale"
values = [2.0]
[[axis]]
name = "load"
target = "load.scale"
values = [0.5]
"""
    spec = load_sweep(write(tmp_path, axes, 'observers = ["adaptive-kubota", "mras"]'))
    study = get_study(spec)
    assert isinstance(study, ClosedLoopStudy)
    row = design(spec).rows(range(1))[0]
    sc, base = study.scenario_for(row), study.base
    obs = {o.label: o for o in sc.observers}
    nominal = {o.label: o for o in base.observers}
    # the factor on the observer model's value; the other observer keeps its model
    k, m = obs["adaptive-kubota"].model.parameter_values, nominal["adaptive-kubota"].model.parameter_values
    assert k["R_s"] == pytest.approx(0.9 * m["R_s"], rel=1e-15)
    assert obs["mras"].model.parameter_values == nominal["mras"].model.parameter_values
    assert sc.plant.parameter_values["R_r"] == pytest.approx(1.1 * base.plant.parameter_values["R_r"], rel=1e-15)
    t = np.linspace(0.0, 3.0, 301)
    assert isinstance(sc.controller.speed_ref, Scaled)
    np.testing.assert_allclose(sc.controller.speed_ref(t), 2.0 * base.controller.speed_ref(t))
    np.testing.assert_allclose(sc.load.profile(t), 0.5 * base.load.profile(t))
    # the windows past t_end are cut: only "motoring" [1.5, 2] s is inside 3 s
    assert [w.name for w in sc.windows] == ["motoring"] and sc.t_end == 3.0


def test_the_load_level_follows_the_scenarios_first_ramp(tmp_path: Path) -> None:
    spec = load_sweep(write(tmp_path, TINY))
    study = get_study(spec)
    assert isinstance(study, ClosedLoopStudy)
    t_on, t_full = first_ramp(study.base)
    assert t_on == pytest.approx(0.8, abs=1e-9) and t_full == pytest.approx(1.0, abs=1e-9)
    sc = study.scenario_for(design(spec).rows(range(4))[3])  # R_s 1.0, level 1.0
    assert isinstance(sc.load.profile, LoadLevel) and sc.load.unit == "per_line"
    np.testing.assert_allclose(sc.load.profile(np.array([0.5, 0.8, 0.9, 1.0, 2.5])), [0.0, 0.0, 0.5, 1.0, 1.0])


# ---------------------------------------------------------------------------------------------- physics
@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[SweepSpec, Path, pa.Table]:
    folder = tmp_path_factory.mktemp("closed")
    spec = load_sweep(write(folder, TINY))
    out = folder / "serial"
    res = run_sweep(spec, out, workers=0, progress=False)
    assert res.n_runs == 4 and res.chunks_run == 2
    return spec, out, read_results(out)


def test_loss_of_control_where_r_s_is_low_on_the_line(tiny: tuple[SweepSpec, Path, pa.Table]) -> None:
    _, _, table = tiny
    rows = table.to_pylist()
    assert all(r["error"] is None for r in rows)
    by = {(r["R_s"], r["load"]): r for r in rows}
    assert set(by) == {(0.92, -0.5), (0.92, 1.0), (1.0, -0.5), (1.0, 1.0)}
    for key, r in by.items():
        assert r["sensored/lost_control"] is False
        lost = key == (0.92, 1.0)
        assert r["adaptive-kubota/lost_control"] is lost, key
        assert r["adaptive-kubota/motoring/lost_control"] is lost
        if lost:
            # judged from the window's start (1.5 s): the control is lost there already
            assert 1.5 <= r["adaptive-kubota/lost_control_at"] < 2.0
            assert r["adaptive-kubota/motoring/angle_error/max"] > np.pi / 4
        elif key[0] == 1.0:
            # the exact model: the field angle within 0.02 rad, the speed within 0.25 rad/s of 2 pi rad/s
            assert r["adaptive-kubota/lost_control_at"] is None
            assert r["adaptive-kubota/motoring/angle_error/max"] < 0.02
            assert r["adaptive-kubota/motoring/speed_error/rms"] < 0.25
        else:
            # R_s 8 % low when motoring: control kept (angle error 0.12 rad) but the speed biased by ~1.7 rad/s
            assert r["adaptive-kubota/lost_control_at"] is None
            assert r["adaptive-kubota/motoring/angle_error/max"] < 0.2
            assert 1.0 < r["adaptive-kubota/motoring/speed_error/rms"] < 3.0
        for q in ("speed_error", "speed_estimation_error", "angle_error"):
            assert r[f"adaptive-kubota/motoring/{q}/rms"] is not None
    assert "mras/lost_control" not in table.column_names  # only the selected observer runs


def test_the_analysis_counts_the_losses_per_axis(tiny: tuple[SweepSpec, Path, pa.Table]) -> None:
    from driveobs.studies.sweep.analysis import write_analysis

    spec, out, _ = tiny
    summary = write_analysis(spec, out)
    loss = summary["lost_control"]
    assert loss["sensored"]["fraction"] == 0.0
    k = loss["adaptive-kubota"]
    assert k["fraction"] == 0.25 and k["runs"] == 1
    assert [b["p_lost"] for b in k["by_axis"]["R_s"]] == [0.5, 0.0]
    assert [b["p_lost"] for b in k["by_axis"]["load"]] == [0.0, 0.5]
    assert summary["error"] == "adaptive-kubota/motoring/speed_error/rms"
    for f in ("lost_control.png", "lost_control_plane.png", "sensitivity.png"):
        assert (out / "figures" / f).stat().st_size > 1000
    assert not (out / "figures" / "divergence_plane.png").exists()
    saved = json.loads((out / "summary.json").read_text())
    assert saved["lost_control"]["adaptive-kubota"]["plane"]["x"] == "R_s"


def test_two_workers_give_the_serial_rows(tiny: tuple[SweepSpec, Path, pa.Table], tmp_path: Path) -> None:
    spec, _, serial = tiny
    res = run_sweep(spec, tmp_path / "d", workers=2, progress=False)
    assert res.chunks_run == 2 and len({i.pid for i in res.infos}) >= 1
    assert read_results(tmp_path / "d").equals(serial)


def test_the_shipped_example_is_a_49_run_grid() -> None:
    spec = load_sweep(EXAMPLE)
    assert spec.study == "closed_loop" and design(spec).n_runs == 49
    study = get_study(spec)
    assert isinstance(study, ClosedLoopStudy)
    assert study.labels == tuple(o.label for o in study.base.observers) and study.base.t_end == 5.0
    assert {f"{k}/lost_control" for k in ("sensored", *study.labels)} <= set(study.schema.names)
    assert [w.name for w in study.windows] == ["motoring", "on the line", "regenerating"]
    assert study.windows[-1].t1 == 5.0  # cut at the shortened end


def test_a_rerun_gives_the_row_of_the_sweep(tiny: tuple[SweepSpec, Path, pa.Table]) -> None:
    spec, _, table = tiny
    detail = rerun_detail(spec, 1)
    row = table.to_pylist()[1]
    assert {k: v for k, v in detail.row.items() if k != "chunk" and v is not None} == {
        k: v for k, v in row.items() if k != "chunk" and v is not None
    }
    assert detail.recording is not None and "omega_ref" in detail.recording
