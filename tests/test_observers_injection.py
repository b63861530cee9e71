"""HF injection with demodulation (driveobs.observers.injection): the angle of a salient machine at standstill.

The plant is the library's IPMSM integrated here by RK4 from its own equations (no controller: only the
injected voltage is applied), with the rotor locked at a known angle; the estimator's PLL must find it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from driveobs.machines import get_machine
from driveobs.observers.base import ObserverError
from driveobs.observers.injection import InjectionConfig, build_injection, hf_inductances

TS = 1e-4


def _locked_rotor(model_name: str, config: InjectionConfig, theta: float, n: int = 4000) -> np.ndarray:
    """Run the estimator on the model with the rotor locked at ``theta``; the estimates per sample."""
    m = get_machine(model_name)
    f = sp.lambdify([m.x, m.u], m.expand(m.f).xreplace(m.numeric_substitution()), "numpy")
    roles = m.flux
    ia, ib = (m.state_names.index(s) for s in roles.stator)
    ith, iw = m.state_names.index(roles.angle), m.state_names.index(roles.speed)
    va, vb = m.input_names.index("v_sa"), m.input_names.index("v_sb")
    obs = build_injection(m, config, TS)
    x = np.zeros(m.n)
    x[ith] = theta
    mem = obs.mem0.copy()
    u = np.zeros(len(m.input_names))
    u_prev = u.copy()
    out = np.empty((n, 3))
    h = TS / 2
    for k in range(n):
        obs.step(mem, obs.par, TS, x[[ia, ib]], u_prev)
        out[k] = mem[:3]
        u[va], u[vb] = mem[obs.injection_at], mem[obs.injection_at + 1]
        for _ in range(2):
            k1 = np.ravel(f(x, u))
            k2 = np.ravel(f(x + h / 2 * k1, u))
            k3 = np.ravel(f(x + h / 2 * k2, u))
            k4 = np.ravel(f(x + h * k3, u))
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[iw], x[ith] = 0.0, theta
        u_prev = u.copy()
    return out


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@pytest.mark.parametrize("kind", ["pulsating", "square"])
def test_the_estimate_finds_a_locked_rotor_at_standstill(kind: str) -> None:
    cfg = InjectionConfig(amplitude=20.0, kind=kind, frequency=1000.0, pll_bandwidth=2 * math.pi * 5)
    out = _locked_rotor("ipmsm", cfg, theta=0.7)
    assert abs(_wrap(out[-1, 0] - 0.7)) < 2e-3  # rad electrical, from 0.7 rad off
    assert abs(out[-1, 1]) < 0.05  # rad/s: the PLL's speed settles at zero
    assert abs(out[-1, 2]) < 2e-3  # the error signal ~ delta


def test_reverse_saliency_and_the_pi_ambiguity() -> None:
    """The SyRM has L_dh > L_qh (the signed saliency is handled); an initial estimate more than pi/2 off
    converges to theta + pi (the saliency's period), as the module docstring says."""
    cfg = InjectionConfig(amplitude=40.0, kind="square", pll_bandwidth=2 * math.pi * 5)
    assert abs(_wrap(_locked_rotor("syrm", cfg, theta=-0.5)[-1, 0] + 0.5)) < 5e-3
    far = InjectionConfig(amplitude=20.0, kind="square", pll_bandwidth=2 * math.pi * 5, theta0=0.7 + 2.0)
    assert abs(_wrap(_locked_rotor("ipmsm", far, theta=0.7)[-1, 0] - (0.7 + math.pi))) < 5e-3


def test_hf_inductances_come_from_the_flux_linkages() -> None:
    ipmsm = get_machine("ipmsm")
    p = ipmsm.parameter_values
    assert hf_inductances(ipmsm) == pytest.approx((p["L_d"], p["L_q"]))  # psi_sd = L_d i_sd + psi_r
    wrsm = get_machine("wrsm")  # the field circuit held: the transient inductance L_d - M_f^2/L_f
    q = wrsm.parameter_values
    assert hf_inductances(wrsm) == pytest.approx((q["L_d"] - q["M_f"] ** 2 / q["L_f"], q["L_q"]))


def test_refusals_name_the_reason() -> None:
    cfg = InjectionConfig(amplitude=10.0)
    with pytest.raises(ObserverError, match="no magnetic saliency"):
        build_injection(get_machine("spmsm"), cfg, TS)
    with pytest.raises(ObserverError, match="synchronous-machine flux linkages"):
        build_injection(get_machine("im"), cfg, TS)
    with pytest.raises(ObserverError, match="quarter of the sampling rate"):
        build_injection(get_machine("ipmsm"), InjectionConfig(amplitude=10.0, frequency=3000.0), TS)
    with pytest.raises(ObserverError, match=r"InjectionConfig\.amplitude"):
        InjectionConfig(amplitude=-1.0)
    with pytest.raises(ObserverError, match=r"InjectionConfig\.kind"):
        InjectionConfig(amplitude=1.0, kind="chirp")  # type: ignore[arg-type]


@pytest.mark.parametrize("kind", ["pulsating", "square"])
def test_speed_control_through_zero_speed_under_load_holds_with_injection(kind: str) -> None:
    """Closed loop (driveobs.simulation.sensorless) on the HF estimate: the IPMSM with a 2 N m load goes
    from standstill to 60 rad/s, reverses to -60 rad/s and stops; the field orientation holds throughout,
    while the back-EMF (active-flux) observer, unobservable at standstill, does not correct its initial error
    there."""
    from driveobs.observers import ActiveFluxConfig, build_active_flux
    from driveobs.simulation import ImposedState, PiecewiseLinear, simulate
    from driveobs.simulation.sensorless import SensorlessSpeedControl, speed_control_tuning

    plant = get_machine("ipmsm_mech")
    tun = speed_control_tuning(
        plant, current_bandwidth=2 * math.pi * 200, speed_bandwidth=2 * math.pi * 5, i_max=60.0, v_max=60.0
    )
    w_ref = PiecewiseLinear.from_points(
        [(0, 0), (0.5, 0), (1.0, 60), (1.5, 60), (2.5, -60), (3.0, -60), (3.5, 0), (4, 0)]
    )
    load = ImposedState("T_l", PiecewiseLinear.from_points([(0, 0), (0.2, 2.0), (4, 2.0)]))
    cfg = InjectionConfig(amplitude=15.0, kind=kind, frequency=1000.0, pll_bandwidth=2 * math.pi * 20, theta0=0.3)

    def run(observer):  # type: ignore[no-untyped-def]
        ctl = SensorlessSpeedControl(observer, w_ref, tun.i_d_ref, tun.config)
        return simulate(plant, t_end=4.0, Ts=TS, substeps=2, x0=[0, 0, 0, 0, 0], drivers=[load], controllers=[ctl])

    rec = run(build_injection(get_machine("ipmsm"), cfg, TS))
    settled = rec.t > 0.5
    assert np.max(np.abs(rec["angle_error"][settled])) < math.radians(3)
    speed_error = rec["omega"] - rec["omega_ref"]
    assert np.max(np.abs(speed_error[rec.t > 3.9])) < 0.2  # rad/s, at standstill under load again
    emf = run(build_active_flux(get_machine("ipmsm"), ActiveFluxConfig(theta0=0.3), TS))
    standstill = (emf.t > 0.3) & (emf.t < 0.5)  # the back-EMF is zero: the initial 17 degrees stay uncorrected
    assert np.min(np.abs(emf["angle_error"][standstill])) > 0.2
    assert np.max(np.abs(rec["angle_error"][standstill])) < math.radians(3)
