"""The active-flux observer (driveobs.observers.synchronous): coefficients derived from the model (whatever its
names), convergence at speed (IPMSM, SyRM), no recovery of a wrong angle at standstill (unobservable),
refusal of models outside its family and of bad configurations.

Every test asserts a physical or numerical property; none measures wall time.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from driveobs.frames import wrap_angle
from driveobs.machines import get_machine
from driveobs.model import Model
from driveobs.modelfile import model_from_toml, model_to_toml
from driveobs.observers.base import ObserverError
from driveobs.observers.replay import replay
from driveobs.observers.synchronous import ActiveFluxConfig, build_active_flux, coefficients
from driveobs.simulation import CurrentPI, FieldPI, ImposedSpeed, simulate

TS = 1e-4
THETA0 = 0.3  # true initial angle, rad
OFFSET = 1.0  # initial angle error of the observer, rad
TUNING = ActiveFluxConfig(pll_bandwidth=2 * math.pi * 20, drift_bandwidth=30.0, theta0=THETA0 + OFFSET)


def _run(model: Model, speed: float, i_d: float, i_q: float, t_end: float = 0.4) -> dict[str, np.ndarray]:
    """The machine at an imposed speed under dq current control with the true angle."""
    pv = model.parameter_values  # the test's controller is tuned on the plant (the observer never reads names)
    cur = CurrentPI.from_bandwidth(
        2 * math.pi * 200, R_s=pv["R_s"], L_d=pv["L_d"], L_q=pv["L_q"], i_d_ref=i_d, i_q_ref=i_q
    )
    rec = simulate(
        model,
        t_end=t_end,
        Ts=TS,
        drivers=[ImposedSpeed(speed)],
        controllers=[cur],
        x0={"omega": speed, "theta": THETA0},
    )
    return {n: np.asarray(rec[n]) for n in ("i_sa", "i_sb", "v_sa", "v_sb", "theta", "omega")}


def _estimate(model: Model, run: dict[str, np.ndarray], config: ActiveFluxConfig = TUNING) -> dict[str, np.ndarray]:
    obs = build_active_flux(model, config, TS)
    Y = np.column_stack([run[n] for n in obs.measurements])
    U = np.column_stack([run[n] for n in obs.inputs])
    return replay(obs, Y, U, TS)


# ---------------------------------------------------------------------------------------------- coefficients
@pytest.mark.parametrize("machine", ["ipmsm", "spmsm", "syrm", "wrsm", "hesm_mech"])
def test_coefficients_come_from_the_models_equations(machine: str) -> None:
    model = get_machine(machine)
    co = coefficients(model)
    pv = model.parameter_values
    assert co.R_s == pytest.approx(pv["R_s"], rel=1e-12)
    assert co.L_q == pytest.approx(pv.get("L_q", pv.get("L_0")), rel=1e-12)
    assert co.L_dd == pytest.approx(pv.get("L_d", pv.get("L_0")), rel=1e-12)
    assert co.psi_0 == pytest.approx(pv.get("psi_r", 0.0), rel=1e-12)
    assert len(co.M) == len(co.rotor) == (1 if "M_f" in pv else 0)
    assert all(m == pytest.approx(pv["M_f"], rel=1e-12) for m in co.M)
    assert co.voltages == ("v_sa", "v_sb") and co.stator == ("i_sa", "i_sb")
    obs = build_active_flux(model, TUNING, TS)
    assert obs.measurements == ("i_sa", "i_sb", *co.rotor) and obs.inputs == ("v_sa", "v_sb")


RENAME = {
    "R_s": "Rstat",
    "L_d": "Ldir",
    "L_q": "Lquad",
    "psi_r": "lam_pm",
    "i_sa": "ia",
    "i_sb": "ib",
    "v_sa": "ua",
    "v_sb": "ub",
    "theta": "gamma_el",
    "omega": "w_el",
}


def _renamed(text: str) -> str:
    return re.sub(r"\b(" + "|".join(RENAME) + r")\b", lambda m: RENAME[m.group(1)], text)


def test_a_users_model_with_other_names_gives_the_same_observer() -> None:
    lib = get_machine("ipmsm")
    user = model_from_toml(_renamed(model_to_toml(lib)).replace('inputs = ["ua", "ub"]', 'inputs = ["ub", "ua"]'))
    assert "R_s" not in user.parameter_names and user.input_names == ("ub", "ua")
    a, b = coefficients(lib), coefficients(user)
    assert (b.R_s, b.L_q, b.L_dd, b.psi_0) == pytest.approx((a.R_s, a.L_q, a.L_dd, a.psi_0), rel=1e-12)
    assert b.voltages == ("ua", "ub") and b.stator == ("ia", "ib")  # found by the equations, not the order
    run = _run(lib, 300.0, -20.0, 50.0, t_end=0.05)
    renamed_run = {RENAME.get(k, k): v for k, v in run.items()}
    est_lib, est_user = _estimate(lib, run), _estimate(user, renamed_run)
    assert np.array_equal(est_lib["theta_hat"], est_user["theta_hat"])


# ---------------------------------------------------------------------------------------------- physics
@pytest.mark.parametrize(("machine", "i_d", "i_q"), [("ipmsm", -20.0, 50.0), ("syrm", 5.0, 10.0)])
def test_the_angle_and_speed_converge_at_speed(machine: str, i_d: float, i_q: float) -> None:
    model = get_machine(machine)
    speed = 300.0
    run = _run(model, speed, i_d, i_q)
    est = _estimate(model, run)
    err = wrap_angle(est["theta_hat"] - run["theta"])
    assert abs(err[0]) == pytest.approx(OFFSET, abs=1e-12)
    last = slice(-1000, None)  # the last 0.1 s
    assert np.max(np.abs(err[last])) < math.radians(2.0)
    assert np.max(np.abs(est["omega_hat"][last] - speed)) < 0.01 * speed
    # the active flux is the d-axis flux psi_sd - L_q i_sd of the machine
    co = coefficients(model)
    assert np.allclose(est["psi_a_hat"][last], co.psi_0 + (co.L_dd - co.L_q) * i_d, rtol=0.02)


def test_the_wound_rotor_machine_converges_with_its_measured_field_current() -> None:
    model = get_machine("wrsm")
    pv = model.parameter_values  # the test's controllers are tuned on the plant
    w_c = 2 * math.pi * 200
    cur = CurrentPI(2.0, 15.0, pv["L_d"] * w_c, pv["L_d"] * w_c**2 / 4, pv["L_q"] * w_c, pv["L_q"] * w_c**2 / 4)
    w_f = 2 * math.pi * 100
    fld = FieldPI(4.0, pv["L_f"] * w_f, pv["L_f"] * w_f**2 / 4, v_max=1000.0)
    x0 = {"i_f": 4.0, "omega": 300.0, "theta": THETA0}
    rec = simulate(model, t_end=0.5, Ts=TS, drivers=[ImposedSpeed(300.0)], controllers=[cur, fld], x0=x0)
    obs = build_active_flux(model, TUNING, TS)
    assert obs.measurements == ("i_sa", "i_sb", "i_f")
    Y = np.column_stack([rec[n] for n in obs.measurements])
    est = replay(obs, Y, np.column_stack([rec[n] for n in obs.inputs]), TS)
    last = slice(-1000, None)
    assert np.max(np.abs(wrap_angle(est["theta_hat"] - rec["theta"])[last])) < math.radians(2.0)
    assert np.max(np.abs(est["omega_hat"][last] - 300.0)) < 3.0
    # the active flux of the WRSM is (L_d - L_q) i_sd + M_f i_f
    assert np.allclose(est["psi_a_hat"][last], (pv["L_d"] - pv["L_q"]) * 2.0 + pv["M_f"] * 4.0, rtol=0.01)


def test_a_wrong_angle_is_not_recovered_at_standstill() -> None:
    model = get_machine("ipmsm")
    run = _run(model, 0.0, -20.0, 50.0)
    est = _estimate(model, run)
    err = wrap_angle(est["theta_hat"] - run["theta"])
    # no back-EMF: the flux estimate follows the current model in the observer's own (wrong) frame
    assert np.min(np.abs(err)) > 0.5 * OFFSET
    assert np.max(np.abs(est["omega_hat"][-1000:])) < 1.0
    # ... while a right initial angle is kept
    right = _estimate(model, run, ActiveFluxConfig(pll_bandwidth=2 * math.pi * 20, drift_bandwidth=30.0, theta0=THETA0))
    assert np.max(np.abs(wrap_angle(right["theta_hat"] - run["theta"]))) < math.radians(0.5)


# ---------------------------------------------------------------------------------------------- refusals
def _edited(old: str, new: str) -> Model:
    text = model_to_toml(get_machine("ipmsm"))
    assert old in text
    return model_from_toml(text.replace(old, new))


@pytest.mark.parametrize(
    ("old", "new", "pattern"),
    [
        ('psi_sq = "i_sq*L_q"', 'psi_sq = "i_sq*L_q + 1e-5*i_sd"', r"psi_sq = .* depends on i_sd; the active flux"),
        ('psi_sq = "i_sq*L_q"', 'psi_sq = "i_sq*L_q + 0.001"', r"is not L_q\*i_sq with L_q > 0"),
        ('psi_sd = "psi_r + i_sd*L_d"', 'psi_sd = "psi_r + i_sd*L_d - 1e-7*i_sd**3"', r"d psi_sd/d i_sd \(affine"),
        ('psi_sq = "i_sq*L_q"', 'psi_sq = "i_sq*L_d"', r"model 'ipmsm': the stator flux of \[flux\] does not follow"),
        ('psi_sd = "psi_r + i_sd*L_d"', 'psi_sd = "2*psi_r + i_sd*L_d"', r"is not v_s - R_s i_s \(a further term"),
    ],
)
def test_models_outside_the_family_are_refused_with_the_reason(old: str, new: str, pattern: str) -> None:
    with pytest.raises(ObserverError, match=rf"active-flux observer 'active_flux'.*{pattern}"):
        build_active_flux(_edited(old, new), TUNING, TS)


def test_bad_configs_and_models_without_synchronous_flux_are_refused() -> None:
    with pytest.raises(ObserverError, match=r"model 'im' declares no synchronous-machine flux linkages"):
        build_active_flux(get_machine("im"), TUNING, TS)
    with pytest.raises(ObserverError, match=r"expected an ActiveFluxConfig"):
        build_active_flux(get_machine("ipmsm"), {"pll_bandwidth": 100.0}, TS)  # type: ignore[arg-type]
    for kwargs, pattern in (
        ({"pll_bandwidth": 0.0}, r"ActiveFluxConfig.pll_bandwidth must be positive"),
        ({"drift_bandwidth": -1.0}, r"ActiveFluxConfig.drift_bandwidth must be positive"),
        ({"theta0": math.nan}, r"ActiveFluxConfig.theta0 must be finite"),
        ({"omega0": "fast"}, r"ActiveFluxConfig.omega0 must be a number"),
        ({"pll_damping": 0.0}, r"ActiveFluxConfig.pll_damping must be positive"),
        ({"label": "no good"}, r"ActiveFluxConfig.label: name 'no good' is not an ASCII identifier"),
    ):
        args = {"pll_bandwidth": 100.0, "drift_bandwidth": 30.0, **kwargs}
        with pytest.raises(ObserverError, match=pattern):
            ActiveFluxConfig(**args)  # type: ignore[arg-type]
    with pytest.raises(ObserverError, match=r"pll_bandwidth = 5000 rad/s is too fast for Ts = 0.0001 s"):
        build_active_flux(get_machine("ipmsm"), ActiveFluxConfig(5000.0, 30.0), TS)
    with pytest.raises(ObserverError, match=r"the sample time Ts must be a positive number of seconds"):
        build_active_flux(get_machine("ipmsm"), TUNING, 0.0)
