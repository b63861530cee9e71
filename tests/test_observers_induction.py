"""The induction-machine observers (driveobs.observers.induction) on recordings of the simulated plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from driveobs.machines import get_machine
from driveobs.model import Model, Parameter
from driveobs.observers import ObserverError
from driveobs.observers import induction as ind
from driveobs.observers.replay import replay
from driveobs.simulation import InputProfile, PiecewiseLinear, simulate, v_over_f
from driveobs.simulation.assembly import Piece
from driveobs.simulation.control import ImposedSpeed

TS = 1e-4


def _signals(rec):  # type: ignore[no-untyped-def]
    Y = np.column_stack([rec["i_sa"], rec["i_sb"]])
    U = np.column_stack([rec["v_sa"], rec["v_sb"]])
    return Y, U


@pytest.fixture(scope="module")
def motoring():  # type: ignore[no-untyped-def]
    """V/f start 5 -> 25 Hz in 1 s, then a load ramp to 1e4 N m (slip about 1.75 rad/s), 2 s."""
    plant = get_machine("im_plant")
    freq = PiecewiseLinear.from_points([(0.0, 5.0), (1.0, 25.0), (2.0, 25.0)])
    load = PiecewiseLinear.from_points([(0.0, 0.0), (1.0, 0.0), (1.4, 1e4), (2.0, 1e4)])
    return simulate(plant, t_end=2.0, Ts=TS, drivers=[v_over_f(freq, v_per_hz=8, v_boost=5), InputProfile("T_l", load)])


@pytest.fixture(scope="module")
def imposed():  # type: ignore[no-untyped-def]
    """Speed imposed at 150 rad/s, V/f at 25 Hz (slip 7 rad/s, motoring), 1 s."""
    plant = get_machine("im_plant")
    drivers: list[Piece] = [
        v_over_f(25.0, v_per_hz=8, v_boost=5),
        ImposedSpeed(150.0, state="omega_e"),
        InputProfile("T_l", 0.0),
    ]
    return simulate(plant, t_end=1.0, Ts=TS, drivers=drivers)


def _errors(est, rec, start: float):  # type: ignore[no-untyped-def]
    """Max angle error (deg), max relative speed error, max relative flux error from ``start`` s on."""
    k = round(start / TS)
    th = np.arctan2(rec["psi_rb"], rec["psi_ra"])[k:]
    ea = np.degrees(np.abs(np.angle(np.exp(1j * (est["theta_hat"][k:] - th))))).max()
    w = rec["omega_e"][k:]
    ew = (np.abs(est["omega_hat"][k:] - w) / np.abs(w)).max()
    amp = np.hypot(rec["psi_ra"], rec["psi_rb"])[k:]
    ep = (np.hypot(est["psi_ra_hat"][k:] - rec["psi_ra"][k:], est["psi_rb_hat"][k:] - rec["psi_rb"][k:]) / amp).max()
    return ea, ew, ep


# ------------------------------------------------------------------------------------ derived coefficients
def test_coefficients_are_derived_from_the_equations() -> None:
    m = get_machine("im")
    v = m.parameter_values
    co = ind.induction_coefficients(m)
    sigma = 1 - v["M"] ** 2 / (v["L_s"] * v["L_r"])
    k_r = v["M"] / v["L_r"]
    assert co.c == pytest.approx(sigma * v["L_s"] / k_r, rel=1e-12)
    assert ind.voltage_model_coefficient(m) == co.c
    assert co.L_sigma == pytest.approx(sigma * v["L_s"], rel=1e-12)
    assert co.R_s == pytest.approx(v["R_s"], rel=1e-12)
    circuit = (co.R_R, co.L_M)
    assert circuit == pytest.approx((k_r**2 * v["R_r"], k_r * v["M"]), rel=1e-12)
    assert co.kappa == pytest.approx(k_r, rel=1e-12)
    # the voltage model: d(psi_r + c i_s)/dt = (u - R_s i_s) / k_r
    assert co.g_u == pytest.approx(1 / k_r, rel=1e-12)
    assert co.g_i == pytest.approx(-v["R_s"] / k_r, rel=1e-12)


def test_voltage_and_current_models_follow_the_true_flux(imposed) -> None:  # type: ignore[no-untyped-def]
    m = get_machine("im")
    Y, U = _signals(imposed)
    vm = replay(ind.build_voltage_model(m, ind.VoltageModelConfig(omega_c=0.0), TS), Y, U, TS)
    cm = replay(ind.build_current_model(m, ind.CurrentModelConfig(speed=150.0), TS), Y, U, TS)
    amp = np.hypot(imposed["psi_ra"], imposed["psi_rb"])
    k = int(0.05 / TS)
    for est in (vm, cm):
        err = np.hypot(est["psi_ra_hat"] - imposed["psi_ra"], est["psi_rb_hat"] - imposed["psi_rb"])
        assert (err[k:] / amp[k:]).max() < 2e-4
    # the voltage model's own speed estimate (flux frequency minus slip)
    assert abs(vm["omega_hat"][-1] - 150.0) < 0.01 * 150.0


# ------------------------------------------------------------------------------------ speed observers
@pytest.mark.parametrize(
    "label, builder, config",
    [
        ("voltage", ind.build_voltage_model, ind.VoltageModelConfig(omega_c=1.0)),
        ("blend", ind.build_flux_blend, ind.FluxBlendConfig()),
        ("mras", ind.build_mras, ind.MRASConfig(omega0=100.0)),
        ("kubota", ind.build_adaptive_observer, ind.AdaptiveObserverConfig(gain="kubota", omega0=100.0)),
        ("hinkkanen", ind.build_adaptive_observer, ind.AdaptiveObserverConfig(gain="hinkkanen", omega0=100.0)),
    ],
)
def test_speed_observers_converge_when_motoring(motoring, label, builder, config) -> None:  # type: ignore[no-untyped-def]
    m = get_machine("im")
    obs = builder(m, config, TS)
    Y, U = _signals(motoring)
    est = replay(obs, Y, U, TS)
    ea, ew, ep = _errors(est, motoring, start=1.6)
    assert ew < 0.01, (label, ew)
    assert ea < 1.0, (label, ea)
    assert ep < 0.02, (label, ep)


def test_hinkkanen_gain_stabilises_low_speed_regeneration() -> None:
    """At 20 rad/s with slip -3 rad/s the Kubota gain (k = 1.5) diverges, the Hinkkanen gain converges."""
    plant = get_machine("im_plant")
    drivers: list[Piece] = [
        v_over_f(17.0 / (2 * math.pi), v_per_hz=8, v_boost=30),
        ImposedSpeed(20.0, state="omega_e"),
        InputProfile("T_l", 0.0),
    ]
    rec = simulate(plant, t_end=3.0, Ts=TS, drivers=drivers)
    Y, U = _signals(rec)
    m = get_machine("im")
    final = {}
    for gain in ("kubota", "hinkkanen"):
        cfg = ind.AdaptiveObserverConfig(gain=gain, kubota_k=1.5, omega0=25.0)
        final[gain] = replay(ind.build_adaptive_observer(m, cfg, TS), Y, U, TS)["omega_hat"][-1]
    assert abs(final["hinkkanen"] - 20.0) < 0.01 * 20.0
    assert abs(final["kubota"] - 20.0) > 10.0


# ------------------------------------------------------------------------------------ refusals
def test_refuses_a_model_without_induction_roles() -> None:
    with pytest.raises(ObserverError, match=r"model 'ipmsm' declares no induction-machine roles"):
        ind.build_mras(get_machine("ipmsm"), ind.MRASConfig(), TS)


def test_refuses_a_model_without_a_voltage_model() -> None:
    """The stator rows do not depend on the speed: no c cancels the speed in the flux rows."""
    m = Model.build(
        "odd_im",
        states=["i_a", "i_b", "p_a", "p_b", "w"],
        inputs=["u_a", "u_b"],
        dynamics={
            "i_a": "(u_a - R*i_a)/L",
            "i_b": "(u_b - R*i_b)/L",
            "p_a": "-p_a/T - w*p_b + K*i_a",
            "p_b": "-p_b/T + w*p_a + K*i_b",
            "w": "0",
        },
        outputs=["i_a", "i_b"],
        parameters=[Parameter("R", 0.1), Parameter("L", 1e-3), Parameter("T", 0.1), Parameter("K", 1.0)],
        flux={"kind": "induction", "stator": ["i_a", "i_b"], "rotor_flux": ["p_a", "p_b"], "speed": "w", "torque": "0"},
    )
    with pytest.raises(ObserverError, match=r"model 'odd_im': no constant c"):
        ind.voltage_model_coefficient(m)
    with pytest.raises(ObserverError, match=r"model 'odd_im'"):
        ind.build_adaptive_observer(m, ind.AdaptiveObserverConfig(), TS)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: ind.MRASConfig(ki=-1.0), r"MRASConfig\.ki must be a positive"),
        (lambda: ind.MRASConfig(omega_c=math.nan), r"MRASConfig\.omega_c"),
        (lambda: ind.AdaptiveObserverConfig(gain="luenberger"), r"AdaptiveObserverConfig\.gain must be"),  # type: ignore[arg-type]
        (lambda: ind.AdaptiveObserverConfig(kubota_k=0.5), r"AdaptiveObserverConfig\.kubota_k must be >= 1"),
        (lambda: ind.AdaptiveObserverConfig(psi0=(1.0,)), r"AdaptiveObserverConfig\.psi0 must be a pair"),  # type: ignore[arg-type]
        (lambda: ind.FluxBlendConfig(crossover=0.0), r"FluxBlendConfig\.crossover must be a positive"),
        (lambda: ind.VoltageModelConfig(omega_c=-1.0), r"VoltageModelConfig\.omega_c must be a non-negative"),
        (lambda: ind.CurrentModelConfig(speed=math.inf), r"CurrentModelConfig\.speed must be a finite"),
    ],
)
def test_refuses_bad_configs(make, message) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ObserverError, match=message):
        make()


def test_refuses_bad_sample_time_and_config_type() -> None:
    m = get_machine("im")
    with pytest.raises(ObserverError, match=r"MRAS: the sample time Ts must be a positive"):
        ind.build_mras(m, ind.MRASConfig(), 0.0)
    with pytest.raises(ObserverError, match=r"MRAS: expected a MRASConfig, got VoltageModelConfig"):
        ind.build_mras(m, ind.VoltageModelConfig(), TS)  # type: ignore[arg-type]
