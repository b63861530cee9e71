"""Simulation: RK4 order, zero-order hold, imposed speed, PI current control, V/f sources, injection, noise.

Every test asserts a physical or mathematical property; none measures wall time.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numba import njit
from scipy.linalg import expm

from driveobs.errors import DriveObsError
from driveobs.frames import park
from driveobs.machines import get_machine
from driveobs.model import Model, Parameter
from driveobs.recording import Recording
from driveobs.simulation import (
    CurrentPI,
    FieldPI,
    ImposedSpeed,
    ImposedState,
    Injection,
    InputProfile,
    MeasurementNoise,
    PiecewiseLinear,
    SimulationError,
    Sinusoid,
    VoltageSource,
    imc_gains,
    rk4_integrate,
    rk4_step,
    simulate,
    v_over_f,
)

# the paper's appendix WRSM
R_S, R_F, L_D, L_Q, L_F, M_F = 0.01, 6.5, 0.8e-3, 0.7e-3, 850e-3, 5.7e-3
TS = 1e-4


# ---------------------------------------------------------------------------------------------- helpers
A_LIN = np.array([[0.0, 1.0], [-400.0, -4.0]])  # w0 = 20 rad/s, zeta = 0.1
B_LIN = np.array([0.0, 1.0])


@njit
def linear_f(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:  # hand-written test plant
    out = np.empty(2)
    out[0] = x[1]
    out[1] = -p[0] * p[0] * x[0] - 2.0 * p[1] * p[0] * x[1] + u[0]
    return out


def linear_exact(x0: np.ndarray, u: float, t: float) -> np.ndarray:
    """x(t) = e^{At} x0 + A^{-1} (e^{At} - I) B u."""
    E = expm(A_LIN * t)
    return np.asarray(E @ x0 + np.linalg.solve(A_LIN, (E - np.eye(2)) @ B_LIN) * u)


def oscillator() -> Model:
    return Model.build(
        "oscillator",
        states=["x1", "x2"],
        inputs=["u"],
        dynamics={"x1": "x2", "x2": "-w0**2*x1 - 2*zeta*w0*x2 + u"},
        outputs=["x1"],
        parameters=[Parameter("w0", 20.0, "rad/s"), Parameter("zeta", 0.1, "1")],
    )


def integrator() -> Model:
    return Model.build(
        "integrator",
        states=["x"],
        inputs=["u"],
        dynamics={"x": "k*u"},
        outputs={"y": "2*x"},
        parameters=[Parameter("k", 1.0, "1/s")],
    )


def pi_gains(L: float, w_c: float) -> tuple[float, float]:
    """k_p = L w_c and an integral zero at w_c / 4 (faster disturbance rejection than cancelling R/L)."""
    return L * w_c, L * w_c * w_c / 4.0


def wrsm_controllers(
    i_d: float = 2.0, i_q: float = 15.0, i_f: float = 4.0, **dq_options: object
) -> tuple[CurrentPI, FieldPI]:
    """Stator loops at w_c = 2 pi 200 rad/s, field loop at 2 pi 100 rad/s; 100 V and 1000 V limits."""
    kp_d, ki_d = pi_gains(L_D, 2 * math.pi * 200)
    kp_q, ki_q = pi_gains(L_Q, 2 * math.pi * 200)
    cur = CurrentPI(i_d, i_q, kp_d, ki_d, kp_q, ki_q, v_max=100.0, L_d=L_D, L_q=L_Q, **dq_options)  # type: ignore[arg-type]
    kp, ki = pi_gains(L_F, 2 * math.pi * 100)
    return cur, FieldPI(i_f, kp, ki, v_max=1000.0)


def sample(rec: Recording, t: float) -> int:
    return round(t / float(rec.metadata["Ts"]))


# ---------------------------------------------------------------------------------------------- RK4
def test_rk4_converges_at_fourth_order_on_a_linear_system() -> None:
    x0 = np.array([1.0, -3.0])
    p = np.array([20.0, 0.1])
    t_end = 0.5
    exact = linear_exact(x0, 2.0, t_end)
    errors = []
    for n in (100, 200, 400, 800):
        traj = rk4_integrate(linear_f, x0, [2.0], p, t_end / n, n)
        errors.append(np.linalg.norm(traj[-1] - exact))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.15), orders
    one = rk4_integrate(linear_f, x0, [2.0], p, 1e-3, 1)[1]
    np.testing.assert_allclose(rk4_step(linear_f, x0, [2.0], p, 1e-3), one, rtol=0, atol=0)


def test_simulate_with_compiled_kernels_converges_at_fourth_order_in_the_substeps() -> None:
    model = oscillator()
    x0 = {"x1": 1.0, "x2": -3.0}
    exact = linear_exact(np.array([1.0, -3.0]), 2.0, 0.5)
    errors = []
    for substeps in (2, 4, 8):
        rec = simulate(model, t_end=0.5, Ts=0.01, substeps=substeps, x0=x0, drivers=[InputProfile("u", 2.0)])
        errors.append(math.hypot(rec["x1"][-1] - exact[0], rec["x2"][-1] - exact[1]))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.2), orders
    # the same run through a hand-written vector field gives the same numbers
    rec_f = simulate(model, t_end=0.5, Ts=0.01, substeps=8, x0=x0, drivers=[InputProfile("u", 2.0)], f=linear_f)
    np.testing.assert_allclose(rec_f["x1"], rec["x1"], rtol=0, atol=1e-14)


def test_zero_order_hold_keeps_each_input_constant_over_its_control_period() -> None:
    # dx/dt = u: with u held, x(t_{k+1}) - x(t_k) = Ts u_k exactly (RK4 is exact on a constant slope)
    rec = simulate(integrator(), t_end=0.05, Ts=1e-3, substeps=7, drivers=[InputProfile("u", Sinusoid(1.0, 37.0, 0.3))])
    u = rec["u"]
    np.testing.assert_allclose(u, np.sin(2 * math.pi * 37.0 * rec.t + 0.3), atol=1e-15)
    np.testing.assert_allclose(np.diff(rec["x"]), 1e-3 * u[:-1], rtol=1e-12, atol=1e-17)
    # a continuously varying input would instead give the integral of the sine over the period
    assert np.max(np.abs(np.diff(rec["x"]) - 1e-3 * u[:-1])) < 1e-15
    np.testing.assert_allclose(rec["y"], 2.0 * rec["x"], rtol=1e-15)  # an output that is not a state
    assert rec.units["u"] == "" and rec.metadata["measurements"] == ["y"]


def test_controller_output_is_held_between_samples() -> None:
    # a field PI on the WRSM field winding alone: between samples the recorded v_f is what was applied,
    # so i_f follows the exact first-order response to each held voltage
    model = get_machine("wrsm")
    kp, ki = imc_gains(L_F, R_F, 2 * math.pi * 20)
    rec = simulate(
        model,
        t_end=0.02,
        Ts=TS,
        substeps=3,
        drivers=[ImposedSpeed(0.0), InputProfile("v_sa", 0.0), InputProfile("v_sb", 0.0)],
        controllers=[FieldPI(1.0, kp, ki)],
    )
    # at standstill (theta = 0) with the stator shorted, (i_d = i_sa, i_f) obey x' = L^-1 (v - R x) with
    # L = [[L_d, M_f], [M_f, L_f]]: the exact solution over each period with v held must match
    L = np.array([[L_D, M_F], [M_F, L_F]])
    Rm = np.diag([R_S, R_F])
    A = -np.linalg.solve(L, Rm)
    E = expm(A * TS)
    G = np.linalg.solve(A, (E - np.eye(2))) @ np.linalg.inv(L)
    x = np.array([rec["i_sa"], rec["i_f"]]).T  # theta = 0: i_d = i_sa
    v = np.array([np.zeros(len(rec)), rec["v_f"]]).T
    predicted = x[:-1] @ E.T + v[:-1] @ G.T
    np.testing.assert_allclose(predicted, x[1:], rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------------------------- imposed speed
SPEED = PiecewiseLinear.from_points([(0, 0), (2, 0), (2.5, 100), (3.5, 100), (4, 0), (6, 0)])


def speed_integral(t: np.ndarray) -> np.ndarray:
    """Analytic integral of SPEED."""
    out = np.zeros_like(t)
    r = (t >= 2) & (t < 2.5)
    out[r] = 100.0 * (t[r] - 2.0) ** 2  # 0.5 * 200 (t-2)^2
    h = (t >= 2.5) & (t < 3.5)
    out[h] = 25.0 + 100.0 * (t[h] - 2.5)
    d = (t >= 3.5) & (t < 4.0)
    out[d] = 125.0 + 100.0 * (t[d] - 3.5) - 100.0 * (t[d] - 3.5) ** 2
    out[t >= 4.0] = 150.0
    return out


def test_imposed_speed_integrates_into_theta_exactly() -> None:
    rec = simulate(
        get_machine("wrsm"),
        t_end=6.0,
        Ts=TS,
        substeps=2,
        x0={"theta": 0.0},
        drivers=[ImposedSpeed(SPEED), InputProfile("v_sa", 0.0), InputProfile("v_sb", 0.0), InputProfile("v_f", 0.0)],
    )
    np.testing.assert_allclose(rec["omega"], SPEED(rec.t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec["theta"], speed_integral(rec.t), rtol=0, atol=1e-9)
    assert rec["theta"][-1] == pytest.approx(150.0, abs=1e-9)


def test_imposed_speed_overrides_mechanics_of_a_mech_model() -> None:
    # the shaft of wrsm_mech is held by the external machine: its own torque balance is ignored
    model = get_machine("wrsm_mech")
    cur, fld = wrsm_controllers()
    rec = simulate(model, t_end=0.1, Ts=TS, drivers=[ImposedSpeed(50.0)], controllers=[cur, fld])
    np.testing.assert_allclose(rec["omega"], 50.0)
    np.testing.assert_allclose(rec["theta"], 50.0 * rec.t, atol=1e-10)


def test_imposed_load_torque_state_drives_the_mechanics_of_a_mech_model() -> None:
    # syrm_mech with the stator open to zero voltage: no magnets, so the currents stay 0 and there is no
    # electromagnetic torque; J domega_m/dt = -T_l - f_v omega_m, i.e. domega/dt = -(p/J) T_l - (f_v/J) omega
    model = get_machine("syrm_mech")
    v = model.parameter_values
    a, b = v["f_v"] / v["J"], v["p"] / v["J"]
    T_l = PiecewiseLinear.from_points([(0.0, 0.0), (0.01, 0.0), (0.01, 0.5), (0.03, 0.5)])
    rec = simulate(
        model,
        t_end=0.03,
        Ts=TS,
        substeps=2,
        x0={"omega": 100.0},
        drivers=[ImposedState("T_l", T_l), InputProfile("v_sa", 0.0), InputProfile("v_sb", 0.0)],
    )
    np.testing.assert_allclose(rec["T_l"], T_l(rec.t), atol=1e-15)
    assert np.max(np.abs(rec["i_sa"])) == 0.0
    t = rec.t
    w1 = 100.0 * np.exp(-a * 0.01)
    expected = np.where(t < 0.01, 100.0 * np.exp(-a * t), -b * 0.5 / a + (w1 + b * 0.5 / a) * np.exp(-a * (t - 0.01)))
    np.testing.assert_allclose(rec["omega"], expected, rtol=0, atol=1e-9)
    assert rec["omega"][-1] < 100.0 - 0.9  # about 50 rad/s^2 for 20 ms


# ---------------------------------------------------------------------------------------------- PI control
@pytest.mark.parametrize("omega", [0.0, 100.0])
def test_pi_current_control_reaches_the_papers_set_points(omega: float) -> None:
    model = get_machine("wrsm")
    assert model.parameter_values == pytest.approx(
        {"R_s": R_S, "R_f": R_F, "L_d": L_D, "L_q": L_Q, "L_f": L_F, "M_f": M_F}
    )
    cur, fld = wrsm_controllers(decoupling=True, M_f=M_F)
    rec = simulate(model, t_end=0.3, Ts=TS, substeps=2, drivers=[ImposedSpeed(omega)], controllers=[cur, fld])
    after = slice(sample(rec, 0.05), None)
    # within 50 ms every current is within 1 % of its set-point, and settles to 1e-4 A
    assert np.max(np.abs(rec["i_d"][after] - 2.0)) < 0.02
    assert np.max(np.abs(rec["i_q"][after] - 15.0)) < 0.15
    assert np.max(np.abs(rec["i_f"][after] - 4.0)) < 0.04
    end = slice(sample(rec, 0.25), None)
    for name, ref in (("i_d", 2.0), ("i_q", 15.0), ("i_f", 4.0)):
        assert np.max(np.abs(rec[name][end] - ref)) < 1e-4, name
    # stationary-frame currents follow the paper's Park rotation with the true position
    th = rec["theta"][end]
    np.testing.assert_allclose(rec["i_sa"][end], 2.0 * np.cos(th) - 15.0 * np.sin(th), atol=1e-3)
    np.testing.assert_allclose(rec["i_sb"][end], 2.0 * np.sin(th) + 15.0 * np.cos(th), atol=1e-3)
    # in steady state the voltage applied on average over a period satisfies the rotor-frame equations
    # v_d = R i_d - w L_q i_q, v_q = R i_q + w (L_d i_d + M_f i_f), v_f = R_f i_f. The commanded vector is
    # held in the stationary frame while the rotor turns by w Ts, so the average applied dq voltage is the
    # command rotated back by phi = w Ts / 2 and scaled by sin(phi)/phi (the zero-order-hold delay).
    phi = omega * TS / 2
    gain = math.sin(phi) / phi if phi else 1.0
    v_d = gain * (math.cos(phi) * rec["v_d"][end] + math.sin(phi) * rec["v_q"][end])
    v_q = gain * (-math.sin(phi) * rec["v_d"][end] + math.cos(phi) * rec["v_q"][end])
    # (to 1e-4 V: the dq currents ripple within a period at second order in w Ts)
    np.testing.assert_allclose(v_d, R_S * 2.0 - omega * L_Q * 15.0, atol=1e-4)
    np.testing.assert_allclose(v_q, R_S * 15.0 + omega * (L_D * 2.0 + M_F * 4.0), atol=1e-4)
    np.testing.assert_allclose(rec["v_f"][end], R_F * 4.0, atol=1e-5)
    if omega:  # without that correction the error is the size of the hold delay
        assert abs(rec["v_d"][-1] - (R_S * 2.0 - omega * L_Q * 15.0)) > 0.01
    assert rec.units["i_d_ref"] == "A" and rec.units["v_f"] == "V" and rec.units["theta"] == "rad"


def test_decoupling_reduces_the_cross_coupling_at_speed() -> None:
    model = get_machine("wrsm")
    i_q = PiecewiseLinear((0.0, 0.1, 0.1, 0.3), (0.0, 0.0, 15.0, 15.0))  # a step of i_q at 0.1 s
    peaks = {}
    for dec in (False, True):
        cur, fld = wrsm_controllers(i_q=i_q, decoupling=dec, M_f=M_F)  # type: ignore[arg-type]
        rec = simulate(model, t_end=0.3, Ts=TS, drivers=[ImposedSpeed(100.0)], controllers=[cur, fld], x0={"i_f": 4.0})
        w = slice(sample(rec, 0.1), None)
        peaks[dec] = float(np.max(np.abs(rec["i_d"][w] - 2.0)))
    assert peaks[True] < 0.2 * peaks[False], peaks


def test_voltage_limit_and_anti_windup() -> None:
    model = get_machine("wrsm")
    kp, ki = imc_gains(L_F, R_F, 2 * math.pi * 100)
    results = {}
    # 30 V against the 26 V steady state: the field loop is saturated for about 0.3 s
    for label, aw, k_aw in (
        ("clamping", "clamping", None),
        ("none", "back_calculation", 0.0),
        ("back", "back_calculation", None),
    ):
        fld = FieldPI(4.0, kp, ki, v_max=30.0, anti_windup=aw, k_aw=k_aw)  # type: ignore[arg-type]
        rec = simulate(
            model,
            t_end=1.5,
            Ts=TS,
            drivers=[ImposedSpeed(0.0), InputProfile("v_sa", 0.0), InputProfile("v_sb", 0.0)],
            controllers=[fld],
        )
        assert np.max(rec["v_f"]) <= 30.0 + 1e-12 and np.min(rec["v_f"]) >= -30.0 - 1e-12
        results[label] = float(np.max(rec["i_f"]) - 4.0)
        assert abs(rec["i_f"][-1] - 4.0) < 0.02
    # a pure PI winds up and overshoots; either anti-windup keeps the overshoot small
    assert results["none"] > 0.2
    assert results["clamping"] < 0.02 and results["back"] < 0.05
    # the dq voltage vector respects its circular limit
    cur = CurrentPI.from_bandwidth(2 * math.pi * 200, R_s=R_S, L_d=L_D, L_q=L_Q, i_d_ref=2.0, i_q_ref=15.0, v_max=1.0)
    rec = simulate(model, t_end=0.1, Ts=TS, drivers=[ImposedSpeed(100.0), InputProfile("v_f", 26.0)], controllers=[cur])
    assert np.max(np.hypot(rec["v_d"], rec["v_q"])) <= 1.0 + 1e-12
    assert np.max(np.hypot(rec["v_sa"], rec["v_sb"])) <= 1.0 + 1e-12


# ---------------------------------------------------------------------------------------------- injection
def test_hf_injection_is_added_to_the_field_set_point_on_its_windows() -> None:
    model = get_machine("wrsm")
    cur, _ = wrsm_controllers()
    fld = FieldPI(4.0, 0.5 * L_F / TS, R_F * 0.5 / TS)  # a fast field loop, near the sampling limit
    inj = Injection.sine("i_f_ref", 0.5, 1000.0, windows=((0.1, 0.15), (0.2, 0.25)))
    rec = simulate(
        model,
        t_end=0.3,
        Ts=TS,
        substeps=2,
        x0={"i_f": 4.0},
        drivers=[ImposedSpeed(0.0)],
        controllers=[cur, fld],
        injections=[inj],
    )
    t = rec.t
    on = ((t >= 0.1) & (t < 0.15)) | ((t >= 0.2) & (t < 0.25))
    expected = 4.0 + np.where(on, 0.5 * np.sin(2 * math.pi * 1000.0 * t), 0.0)
    np.testing.assert_allclose(rec["i_f_ref"], expected, atol=1e-12)

    def amplitude_1khz(t0: float, t1: float) -> float:
        w = (t >= t0) & (t < t1)
        z = np.mean((rec["i_f"][w] - np.mean(rec["i_f"][w])) * np.exp(-2j * math.pi * 1000.0 * t[w]))
        return float(2 * abs(z))

    assert 0.35 < amplitude_1khz(0.11, 0.15) < 0.65
    assert 0.35 < amplitude_1khz(0.21, 0.25) < 0.65
    assert amplitude_1khz(0.16, 0.2) < 0.01


# ---------------------------------------------------------------------------------------------- V/f
def test_v_over_f_source_produces_the_commanded_frequency() -> None:
    model = get_machine("im_plant")
    freq = PiecewiseLinear.from_points([(0.0, 5.0), (1.0, 5.0), (1.5, 0.0), (2.0, 0.0), (2.5, 2.0), (3.0, 2.0)])
    src = v_over_f(freq, v_per_hz=0.2, v_boost=0.9)
    rec = simulate(model, t_end=3.0, Ts=5e-5, drivers=[src, InputProfile("T_l", 0.0)])
    t = rec.t
    # the voltage vector angle is the integral of 2 pi f
    phase = np.unwrap(np.arctan2(rec["v_sb"], rec["v_sa"]))
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (freq(t[1:]) + freq(t[:-1])) * np.diff(t))])
    np.testing.assert_allclose(phase, 2 * math.pi * cum, atol=1e-9)
    np.testing.assert_allclose(rec["omega_s"], 2 * math.pi * freq(t), atol=1e-12)
    # amplitude: V/f law with boost
    np.testing.assert_allclose(np.hypot(rec["v_sa"], rec["v_sb"]), 0.9 + 0.2 * freq(t), rtol=1e-12)
    # 5 Hz: rising zero crossings of v_sa 0.2 s apart; at zero frequency a DC voltage
    w = t < 1.0
    rising = np.flatnonzero((rec["v_sa"][w][:-1] < 0) & (rec["v_sa"][w][1:] >= 0))
    np.testing.assert_allclose(np.diff(t[rising]), 0.2, atol=2 * 5e-5)
    dc = (t >= 1.5) & (t <= 2.0)
    assert np.ptp(rec["v_sa"][dc]) < 1e-12 and np.ptp(rec["v_sb"][dc]) < 1e-12
    # the stator currents settle at the supply frequency (zero crossings after the start-up transient)
    w = (t > 0.5) & (t < 1.0)
    i_rising = t[w][:-1][(rec["i_sa"][w][:-1] < 0) & (rec["i_sa"][w][1:] >= 0)]
    np.testing.assert_allclose(np.diff(i_rising), 0.2, atol=1e-3)
    # and the rotor flux is at a sensible level for this machine (a few hundredths of Wb)
    psi = np.hypot(rec["psi_ra"], rec["psi_rb"])[w]
    assert psi.min() > 0.01 and psi.max() < 0.1


def test_voltage_source_with_load_torque_profile_drives_the_mechanics() -> None:
    model = get_machine("im_plant")
    src = VoltageSource(amplitude=1.9, frequency=5.0)
    load = PiecewiseLinear.from_points([(0.0, 0.0), (1.0, 0.0), (1.2, 2.0), (2.0, 2.0)])
    no_load = simulate(model, t_end=2.0, Ts=5e-5, drivers=[src, InputProfile("T_l", 0.0)])
    loaded = simulate(model, t_end=2.0, Ts=5e-5, drivers=[src, InputProfile("T_l", load)])
    np.testing.assert_array_equal(loaded["T_l"], load(loaded.t))
    # the same until the load is applied, then the load slows the rotor below synchronism
    k1 = sample(loaded, 1.0)
    np.testing.assert_allclose(loaded["omega_e"][:k1], no_load["omega_e"][:k1], rtol=0, atol=1e-9)
    assert loaded["omega_e"][-1] < no_load["omega_e"][-1] - 0.1
    assert no_load["omega_e"][-1] < 2 * math.pi * 5.0  # friction: a small slip even without load


def test_injection_into_an_open_loop_input() -> None:
    model = get_machine("im_plant")
    src = VoltageSource(amplitude=1.0, frequency=5.0)
    wobble = Injection.sine("T_l", 0.2, 50.0, windows=((0.01, 0.02),))
    rec = simulate(model, t_end=0.05, Ts=5e-5, drivers=[src, InputProfile("T_l", 1.0)], injections=[wobble])
    t = rec.t
    on = (t >= 0.01) & (t < 0.02)
    np.testing.assert_allclose(rec["T_l"], 1.0 + np.where(on, 0.2 * np.sin(2 * math.pi * 50.0 * t), 0.0), atol=1e-15)
    with pytest.raises(SimulationError, match=r"injections\[0\]\.target: 'i_f_ref' is neither a set-point"):
        simulate(
            model,
            t_end=0.01,
            Ts=5e-5,
            drivers=[src, InputProfile("T_l", 1.0)],
            injections=[Injection.sine("i_f_ref", 0.5, 1e3)],
        )


# ---------------------------------------------------------------------------------------------- noise
def test_noise_is_reproducible_with_a_seed_and_has_the_stated_statistics() -> None:
    model = get_machine("wrsm")
    cur, fld = wrsm_controllers()
    noise = MeasurementNoise(std={"i_sa": 0.1, "i_sb": 0.1, "i_f": 0.01}, quantum={"i_sa": 0.05})
    run = dict(t_end=0.2, Ts=TS, drivers=[ImposedSpeed(100.0)], controllers=[cur, fld], noise=noise)
    a = simulate(model, seed=1, **run)  # type: ignore[arg-type]
    b = simulate(model, seed=1, **run)  # type: ignore[arg-type]
    c = simulate(model, seed=2, **run)  # type: ignore[arg-type]
    clean = simulate(model, t_end=0.2, Ts=TS, drivers=[ImposedSpeed(100.0)], controllers=[cur, fld])
    assert a.metadata["measurements"] == ["i_sa_meas", "i_sb_meas", "i_f_meas"]
    for name in a.metadata["measurements"]:
        np.testing.assert_array_equal(a[name], b[name])
        assert np.mean(a[name] != c[name]) > 0.75
    # the noise is in the measurement only: the plant is unaffected
    for name in ("i_sa", "i_sb", "i_f", "v_sa", "v_f"):
        np.testing.assert_array_equal(a[name], clean[name])
    err_b = a["i_sb_meas"] - a["i_sb"]
    assert abs(np.std(err_b) - 0.1) < 0.005 and abs(np.mean(err_b)) < 0.005
    assert abs(np.std(a["i_f_meas"] - a["i_f"]) - 0.01) < 0.0005
    # quantised to multiples of 50 mA
    np.testing.assert_allclose(a["i_sa_meas"] / 0.05, np.round(a["i_sa_meas"] / 0.05), atol=1e-9)
    assert a.metadata["seed"] == 1 and a.metadata["noise"]["std"]["i_sa"] == 0.1
    # a generator works as well as a seed
    g = simulate(model, rng=np.random.default_rng(1), **run)  # type: ignore[arg-type]
    np.testing.assert_array_equal(g["i_sa_meas"], a["i_sa_meas"])


def test_noise_in_feedback_reaches_the_controllers() -> None:
    model = get_machine("wrsm")
    cur, fld = wrsm_controllers()
    noise = MeasurementNoise(std={"i_sa": 0.2, "i_sb": 0.2}, quantum={"i_f": 0.01}, in_feedback=True)
    run = dict(t_end=0.2, Ts=TS, x0={"i_f": 4.0}, drivers=[ImposedSpeed(100.0)], controllers=[cur, fld])
    rec = simulate(model, noise=noise, seed=5, **run)  # type: ignore[arg-type]
    clean = simulate(model, **run)  # type: ignore[arg-type]
    assert np.max(np.abs(rec["v_f"])) < 1000.0  # the limit never acts: the PI is linear
    assert np.max(np.abs(rec["v_sa"] - clean["v_sa"])) > 0.05
    # the controllers act on the recorded measurements: the field loop regulates the quantised i_f, so the
    # field voltage is the PI of (i_f_ref - i_f_meas)
    e = rec["i_f_ref"] - rec["i_f_meas"]
    kp, ki = fld.kp, fld.ki
    v = kp * e + np.concatenate([[0.0], np.cumsum(ki * TS * e)[:-1]])
    np.testing.assert_allclose(rec["v_f"], v, rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------------------------------------- recording
def test_simulated_recording_has_every_symbol_and_round_trips_through_parquet(tmp_path: Path) -> None:
    model = get_machine("wrsm")
    cur, fld = wrsm_controllers()
    rec = simulate(
        model,
        t_end=0.05,
        Ts=TS,
        drivers=[ImposedSpeed(SPEED)],
        controllers=[cur, fld],
        injections=[Injection.sine("i_f_ref", 0.5, 1000.0)],
        noise=MeasurementNoise(std={"i_sa": 0.1}),
        seed=3,
        metadata={"scenario": "test"},
    )
    assert rec.names[:8] == ("i_sa", "i_sb", "i_f", "omega", "theta", "v_sa", "v_sb", "v_f")
    for name in ("i_d_ref", "i_q_ref", "i_f_ref", "i_d", "i_q", "v_d", "v_q", "i_sa_meas"):
        assert name in rec
    assert rec.units["omega"] == "rad/s" and rec.units["i_sa_meas"] == "A"
    assert len(rec) == 501 and rec.t[-1] == pytest.approx(0.05)
    np.testing.assert_array_equal(rec.t, np.arange(501) * TS)
    i_d, _ = park(rec["i_sa"], rec["i_sb"], rec["theta"])
    np.testing.assert_allclose(rec["i_d"], i_d, atol=1e-12)
    back = Recording.load_parquet(rec.save_parquet(tmp_path / "recording.parquet"))
    assert back.equals(rec)
    df = back.to_dataframe()
    assert list(df.columns[:6]) == ["t", "i_sa", "i_sb", "i_f", "omega", "theta"]
    assert back.metadata["scenario"] == "test" and back.metadata["substeps"] == 1


# ---------------------------------------------------------------------------------------------- errors
def base_wrsm(**kw: object) -> Recording:
    cur, fld = wrsm_controllers()
    args: dict[str, object] = dict(t_end=0.01, Ts=TS, drivers=[ImposedSpeed(0.0)], controllers=[cur, fld])
    args.update(kw)
    return simulate(get_machine("wrsm"), **args)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"t_end": 0.01005}, "t_end.*not a whole number of control periods"),
        ({"Ts": -1.0}, "Ts: must be positive"),
        ({"substeps": 0}, "substeps"),
        ({"x0": {"psi": 1.0}}, "x0: 'psi' is not a state"),
        ({"x0": [0.0, 1.0]}, r"x0: expected 5 values"),
        ({"controllers": []}, "input 'v_sa' is not driven"),
        ({"drivers": [ImposedSpeed(0.0, state="speed")]}, r"drivers\[0\].*'speed' is not a state"),
        ({"drivers": [ImposedSpeed(0.0), ImposedState("omega", 1.0)]}, r"drivers\[1\].*'omega' is already imposed"),
        (
            {"drivers": [ImposedSpeed(0.0), InputProfile("v_f", 1.0)]},
            r"controllers\[1\] \(FieldPI\): input 'v_f' is already driven by drivers\[1\]",
        ),
        ({"injections": [Injection.sine("i_x_ref", 1.0, 1.0)]}, r"injections\[0\]\.target: 'i_x_ref'"),
        ({"noise": MeasurementNoise(std={"i_sa": 0.1})}, "needs a seed"),
        ({"noise": MeasurementNoise(std={"omega": 0.1}), "seed": 1}, "'omega' is not an output"),
        ({"params": [1.0, 2.0]}, r"params: expected shape \(6,\)"),
    ],
)
def test_bad_set_up_is_refused_with_the_field_named(kw: dict[str, object], match: str) -> None:
    with pytest.raises(SimulationError, match=match):
        base_wrsm(**kw)


def test_bad_profiles_and_controllers_are_refused() -> None:
    with pytest.raises(SimulationError, match=r"times\[2\] = 1.0 is before times\[1\] = 2.0"):
        PiecewiseLinear((0.0, 2.0, 1.0), (0.0, 1.0, 2.0))
    with pytest.raises(SimulationError, match="3 times but 2 values"):
        PiecewiseLinear((0.0, 1.0, 2.0), (0.0, 1.0))
    with pytest.raises(SimulationError, match=r"Sinusoid.windows\[0\]: end"):
        Sinusoid(1.0, 1.0, windows=((2.0, 1.0),))
    with pytest.raises(SimulationError, match=r"CurrentPI\.L_d: decoupling needs"):
        CurrentPI(0.0, 0.0, 1.0, 1.0, 1.0, 1.0, decoupling=True)
    with pytest.raises(SimulationError, match=r"CurrentPI\.kp_q: must be non-negative"):
        CurrentPI(0.0, 0.0, 1.0, 1.0, -1.0, 1.0)
    with pytest.raises(SimulationError, match=r"FieldPI\.anti_windup: unknown"):
        FieldPI(4.0, 1.0, 1.0, anti_windup="magic")  # type: ignore[arg-type]
    with pytest.raises(SimulationError, match=r"MeasurementNoise\.std\['i_sa'\]: must be finite and non-negative"):
        MeasurementNoise(std={"i_sa": -1.0})
    with pytest.raises(SimulationError, match=r"CurrentPI\.i_d_ref"):
        CurrentPI("two", 0.0, 1.0, 1.0, 1.0, 1.0)  # type: ignore[arg-type]
    assert issubclass(SimulationError, DriveObsError)


def test_divergence_names_the_state_and_the_time() -> None:
    # a field PI with a gain far beyond the sampling limit (k_p Ts / L_f = 20) is unstable
    fld = FieldPI(4.0, 20 * L_F / TS, 0.0)
    with pytest.raises(SimulationError, match=r"state '(i_f|i_sa)' became non-finite between t = .* s"):
        base_wrsm(t_end=0.5, controllers=[wrsm_controllers()[0], fld])


def test_piecewise_linear_steps_and_holds() -> None:
    p = PiecewiseLinear((0.0, 1.0, 1.0, 2.0), (0.0, 1.0, 5.0, 5.0))
    np.testing.assert_allclose(p(np.array([-1.0, 0.5, 0.999, 1.0, 1.5, 3.0])), [0, 0.5, 0.999, 5, 5, 5])
    # left limits differ only at the step
    np.testing.assert_allclose(p.left(np.array([-1.0, 0.5, 1.0, 1.5, 2.0, 3.0])), [0, 0.5, 1.0, 5, 5, 5])
    w = Sinusoid(1.0, 0.25, windows=((1.0, 2.0),))  # sin(pi t / 2): 1 at t = 1, 0 at t = 2
    np.testing.assert_allclose(w(np.array([1.0, 2.0])), [1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(w.left(np.array([1.0, 2.0])), [0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(w.left(np.array([1.5])), w(np.array([1.5])))
    np.testing.assert_allclose(SPEED(np.array([2.25, 3.75, 10.0])), [50.0, 50.0, 0.0])
    s = SPEED + Sinusoid(1.0, 1.0)
    np.testing.assert_allclose(s(np.array([0.25])), [1.0])
