"""The sensorless speed-control piece (driveobs.simulation.sensorless): field-oriented speed control in the
estimated frame of any observer, the observer beside another drive, the gains from the model's equations,
and the refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from driveobs.estimation import EKFConfig
from driveobs.machines import get_machine
from driveobs.machines.induction import IM_APPENDIX
from driveobs.model import Model
from driveobs.observers.base import ObserverStep
from driveobs.observers.kalman import build_ekf
from driveobs.observers.replay import replay
from driveobs.simulation import ImposedState, InputProfile, Piece, PiecewiseLinear, simulate, v_over_f
from driveobs.simulation.sensorless import (
    ObserverOnly,
    SensorlessError,
    SensorlessSpeedControl,
    SpeedControlConfig,
    speed_control_tuning,
    stator_voltages,
    true_field_observer,
)

TS = 1e-4
W_REF = 20.0  # rad/s electrical, about 3.2 Hz
LOAD = 10.0  # N m, motoring


@pytest.fixture(scope="module")
def plant() -> Model:
    return get_machine("im_plant")


@pytest.fixture(scope="module")
def im() -> Model:
    return get_machine("im")


@pytest.fixture(scope="module")
def ekf(im: Model) -> ObserverStep:
    cfg = EKFConfig(
        Q=np.diag([1e-4, 1e-4, 1e-8, 1e-8, 1e-1, 1.0]),
        R=np.diag([1e-3, 1e-3]),
        P0=np.diag([1.0, 1.0, 0.01, 0.01, 100.0, 10.0]),
        x0=np.zeros(6),
        Ts=TS,
        method="rk4",
    )
    return build_ekf(im, cfg, TS)


@pytest.fixture(scope="module")
def tuning(im: Model):  # type: ignore[no-untyped-def]
    return speed_control_tuning(im, current_bandwidth=2000.0, speed_bandwidth=300.0, i_max=600.0, v_max=20.0)


def _run(plant: Model, observer: ObserverStep, tuning, t_end: float = 2.0):  # type: ignore[no-untyped-def]
    w_ref = PiecewiseLinear.from_points([(0.0, 0.0), (0.3, 0.0), (0.8, W_REF), (t_end, W_REF)])
    load = PiecewiseLinear.from_points([(0.0, 0.0), (0.9, 0.0), (1.1, LOAD), (t_end, LOAD)])
    ctrl = SensorlessSpeedControl(observer, w_ref, tuning.i_d_ref, tuning.config)
    return simulate(plant, t_end=t_end, Ts=TS, controllers=[ctrl], drivers=[InputProfile("T_l", load)])


@pytest.fixture(scope="module")
def sensored(plant: Model, tuning):  # type: ignore[no-untyped-def]
    return _run(plant, true_field_observer(plant), tuning)


@pytest.fixture(scope="module")
def with_ekf(plant: Model, ekf: ObserverStep, tuning):  # type: ignore[no-untyped-def]
    return _run(plant, ekf, tuning)


def _settled(rec):  # type: ignore[no-untyped-def]
    return rec.t >= 1.6


# ---------------------------------------------------------------------------------------------- the physics
def test_tuning_is_read_from_the_equations(im: Model, tuning) -> None:  # type: ignore[no-untyped-def]
    p = IM_APPENDIX
    k_r, k_s = p["M"] / p["L_r"], p["M"] / p["L_s"]
    L_sigma = (1 - k_r * k_s) * p["L_s"]
    R_sigma = p["R_s"] + k_r**2 * p["R_r"]
    psi = im.states[2].nominal  # the rotor-flux state's nominal: the default flux level
    assert tuning.psi_ref == pytest.approx(psi)
    assert tuning.i_d_ref == pytest.approx(psi / p["M"], rel=1e-12)  # rotor-flux steady state psi = M i_d
    assert tuning.L_d == pytest.approx(L_sigma, rel=1e-12) and tuning.L_q == pytest.approx(L_sigma, rel=1e-12)
    assert tuning.R_d == pytest.approx(R_sigma, rel=1e-12)
    # domega_e/dt = p/J 3/2 p k_r psi i_q: the speed loop's plant
    assert tuning.speed_gain == pytest.approx(p["p"] / p["J"] * 1.5 * p["p"] * k_r * psi, rel=1e-12)
    assert tuning.psi_emf == pytest.approx(k_r * psi, rel=1e-12)  # back-EMF k_r omega_e psi_rd
    assert tuning.voltages == ("v_sa", "v_sb")
    assert tuning.config.kp_d == pytest.approx(L_sigma * 2000.0) and tuning.config.ki_d == pytest.approx(
        R_sigma * 2000.0
    )


def test_tuning_of_a_pmsm_reads_its_flux_linkages() -> None:
    m = get_machine("ipmsm_mech")
    tu = speed_control_tuning(m, current_bandwidth=2000.0, speed_bandwidth=100.0, i_max=20.0, v_max=400.0)
    v = m.parameter_values
    assert (tu.L_d, tu.L_q, tu.R_d, tu.psi_emf) == pytest.approx((v["L_d"], v["L_q"], v["R_s"], v["psi_r"]), rel=1e-12)
    assert tu.i_d_ref == 0.0 and tu.psi_ref is None
    ctrl = SensorlessSpeedControl(true_field_observer(m), 100.0, 0.0, tu.config)
    rec = simulate(m, t_end=0.5, Ts=TS, controllers=[ctrl], drivers=[ImposedState("T_l", 1.0)])
    assert abs(rec["omega"][-1] - 100.0) < 1e-3 * 100.0
    assert np.max(np.abs(rec["angle_error"])) == 0.0


def test_perfect_observer_gives_the_sensored_drive(sensored) -> None:  # type: ignore[no-untyped-def]
    s = _settled(sensored)
    assert np.max(np.abs(sensored["angle_error"])) < 1e-12  # the true field angle, wrapped the same way
    assert np.max(np.abs(sensored["omega_e"][s] - W_REF)) < 1e-3 * W_REF
    psi = np.hypot(sensored["psi_ra"], sensored["psi_rb"])
    assert np.max(np.abs(psi[s] - 0.03)) < 1e-4  # field orientation holds the rated flux under load
    i_q_needed = LOAD / (1.5 * IM_APPENDIX["p"] * IM_APPENDIX["M"] / IM_APPENDIX["L_r"] * 0.03)
    assert sensored["i_q_ref"][-1] == pytest.approx(i_q_needed, rel=0.01)  # friction adds a little


def test_ekf_speed_control_settles_at_a_motoring_point(with_ekf, sensored) -> None:  # type: ignore[no-untyped-def]
    s = _settled(with_ekf)
    err = with_ekf["omega_e"][s] - W_REF
    assert np.max(np.abs(err)) < 0.01 * W_REF
    assert np.max(np.abs(np.degrees(with_ekf["angle_error"][s]))) < 5.0
    assert np.max(np.abs(with_ekf["omega_hat"][s] - with_ekf["omega_e"][s])) < 0.01 * W_REF
    # the sensorless response is the sensored one once the filter has settled
    assert np.max(np.abs(with_ekf["omega_e"][s] - sensored["omega_e"][s])) < 0.01 * W_REF
    assert with_ekf["status"][-1] == 0.0
    assert with_ekf.unit("theta_hat") == "rad" and with_ekf.unit("omega_ref") == "rad/s"


def test_observer_only_beside_vf_is_the_offline_replay(plant: Model, ekf: ObserverStep) -> None:
    freq = PiecewiseLinear.from_points([(0.0, 5.0), (0.5, 10.0), (1.0, 10.0)])
    drivers: list[Piece] = [v_over_f(freq, v_per_hz=0.2, v_boost=0.9), InputProfile("T_l", 2.0)]
    rec = simulate(plant, t_end=1.0, Ts=TS, drivers=drivers, controllers=[ObserverOnly(ekf, prefix="ekf_")])
    est = replay(ekf, np.column_stack([rec["i_sa"], rec["i_sb"]]), np.column_stack([rec["v_sa"], rec["v_sb"]]), TS)
    for name in ekf.outputs:
        np.testing.assert_allclose(rec[f"ekf_{name}"], est[name], rtol=0, atol=1e-9)
    late = rec.t > 0.8
    assert np.max(np.abs(rec["ekf_omega_e_hat"][late] - rec["omega_e"][late])) < 0.05 * np.max(rec["omega_e"])


# ---------------------------------------------------------------------------------------------- refusals
@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"kp_speed": -1.0}, r"SpeedControlConfig\.kp_speed: must be positive"),
        ({"i_max": 0.0}, r"SpeedControlConfig\.i_max: must be positive"),
        ({"v_max": math.nan}, r"SpeedControlConfig\.v_max"),
        ({"anti_windup": "none"}, r"SpeedControlConfig\.anti_windup: unknown anti-windup 'none'"),
        ({"decoupling": True, "L_q": None}, r"SpeedControlConfig\.L_q: decoupling needs"),
        ({"ki_d": "1"}, r"SpeedControlConfig\.ki_d: expected a number"),
    ],
)
def test_config_refuses_bad_fields(change: dict, message: str) -> None:  # type: ignore[type-arg]
    base = dict(kp_speed=1.0, ki_speed=1.0, i_max=10.0, kp_d=1.0, ki_d=1.0, kp_q=1.0, ki_q=1.0, L_d=1e-3, L_q=1e-3)
    with pytest.raises(SensorlessError, match=message):
        SpeedControlConfig(**{**base, **change})


def test_pieces_refuse_bad_inputs(plant: Model, ekf: ObserverStep, tuning) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SensorlessError, match=r"SensorlessSpeedControl\.observer: expected an ObserverStep"):
        SensorlessSpeedControl("ekf", 1.0, 0.0, tuning.config)  # type: ignore[arg-type]
    with pytest.raises(SensorlessError, match=r"SensorlessSpeedControl\.omega_ref: must be finite"):
        SensorlessSpeedControl(ekf, math.inf, 0.0, tuning.config)
    with pytest.raises(SensorlessError, match=r"SensorlessSpeedControl\.voltages: expected two distinct"):
        SensorlessSpeedControl(ekf, 1.0, 0.0, tuning.config, voltages=("v_sa", "v_sa"))
    bad = ObserverStep("bad", ekf.step, ekf.par, ekf.mem0, ekf.outputs, ekf.citation, measurements=("i_sa", "i_sd"))
    ctrl = SensorlessSpeedControl(bad, 1.0, 0.0, tuning.config)
    with pytest.raises(SensorlessError, match=r"observer 'bad' measures 'i_sd', which is not a state of the plant"):
        simulate(plant, t_end=0.01, Ts=TS, controllers=[ctrl], drivers=[InputProfile("T_l", 0.0)])
    with pytest.raises(SensorlessError, match=r"i_d_ref exceeds config\.i_max"):
        big = SensorlessSpeedControl(ekf, 1.0, 1e4, tuning.config)
        simulate(plant, t_end=0.01, Ts=TS, controllers=[big], drivers=[InputProfile("T_l", 0.0)])
    with pytest.raises(SensorlessError, match=r"reads the input 'v_sa', which nothing before it drives"):
        simulate(plant, t_end=0.01, Ts=TS, controllers=[ObserverOnly(ekf)], drivers=[InputProfile("T_l", 0.0)])


def test_models_without_roles_or_speed_response_are_refused() -> None:
    dc = get_machine("series_dc")
    with pytest.raises(SensorlessError, match=r"model 'series_dc' declares no machine roles"):
        speed_control_tuning(dc, current_bandwidth=1.0, speed_bandwidth=1.0, i_max=1.0)
    with pytest.raises(SensorlessError, match=r"model 'series_dc' declares no machine roles"):
        stator_voltages(dc)
    with pytest.raises(SensorlessError, match=r"model 'ipmsm': the speed 'omega' does not rise with the q current"):
        speed_control_tuning(get_machine("ipmsm"), current_bandwidth=1.0, speed_bandwidth=1.0, i_max=1.0)
    with pytest.raises(SensorlessError, match=r"speed_control_tuning: current_bandwidth: must be positive"):
        speed_control_tuning(get_machine("im"), current_bandwidth=0.0, speed_bandwidth=1.0, i_max=1.0)
