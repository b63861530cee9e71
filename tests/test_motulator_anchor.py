"""driveobs' machine models against motulator (Aalto University), an independent simulator.

The reference trajectories in ``tests/data/motulator/`` were produced by motulator's own sensorless 2.2-kW
examples (``benchmarks/motulator/export_examples.py``, run in a separate virtual environment: motulator is
not a dependency of driveobs; this file reads only the exported CSV files). Each file's header records the
motulator version, the example, the machine data and the controller tuning.

Open loop, the stator voltages that motulator's converter applied (zero-order hold per control period) drive
driveobs' plants, with motulator's load torque; the currents, speed, rotor flux and angle must follow
motulator's. motulator integrates with ``scipy.integrate.solve_ivp`` (RK45, its default tolerances
``rtol = 1e-3``), which bounds the agreement; driveobs' RK4 result does not move with the sub-step count.

The machine parameters are converted from motulator's conventions in this file, not looked up: the
inverse-Gamma induction machine ``R_s, R_R, L_sgm, L_M`` is the T-form ``R_r = R_R``, ``L_r = M = L_M``,
``L_s = L_sgm + L_M`` exactly (checked symbolically against motulator's Gamma-model equations below); the
PMSM's ``psi_f`` is driveobs' ``psi_r``. Both simulators use peak-valued (amplitude-invariant) space vectors
and the physical torque ``3/2 p Im(conj(psi_s) i_s)``; motulator's mechanical speed ``w_M`` times the pole
pairs is driveobs' electrical speed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sympy as sp

from driveobs.flux import InductionRoles, SynchronousFlux
from driveobs.machines import get_machine
from driveobs.model import Model
from driveobs.recording import Recording
from driveobs.simulation import ImposedState, InputProfile, PiecewiseLinear, simulate

DATA = Path(__file__).parent / "data" / "motulator"
IM = "im_2kw_sensorless_cvc"
PMSM = "pmsm_2kw_sensorless_cvc"
PMSM_INJ = "pmsm_2kw_signal_injection"


# ---------------------------------------------------------------------------------------------- data
def read_csv(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The header (the JSON object of the ``#`` comment, if any) and the columns of an exported file."""
    comments: list[str] = []
    body: list[str] = []
    for line in path.read_text().splitlines():
        (comments if line.startswith("#") else body).append(line)
    text = "\n".join(c[2:] for c in comments)
    header = json.loads(text[text.index("{") :]) if "{" in text else {}
    names = body[0].split(",")
    data = np.loadtxt(body[1:], dtype=float, delimiter=",", ndmin=2)
    assert data.shape[1] == len(names), f"{path.name}: {data.shape[1]} columns, header names {len(names)}"
    return header, {n: data[:, i] for i, n in enumerate(names)}


def example(name: str) -> tuple[dict[str, Any], dict[str, np.ndarray], np.ndarray]:
    """Header, decimated trajectory and the full-rate applied voltage ``(k, 2)`` of one example."""
    header, traj = read_csv(DATA / f"{name}.csv")
    _, volt = read_csv(DATA / f"{name}_voltage.csv")
    return header, traj, np.column_stack([volt["v_sa"], volt["v_sb"]])


def step_profile(t_step: float, value: float, t_end: float) -> PiecewiseLinear:
    """motulator's ``(t > t_step) * value``, sampled on the control grid (the step lies on a sample)."""
    return PiecewiseLinear((0.0, t_step, t_step, t_end), (0.0, 0.0, value, value))


def load_step(header: dict[str, Any]) -> tuple[float, float]:
    """``(t_step, value)`` of the example's load torque ``"(t > t_step) * value N m"``."""
    text = header["load_torque"].replace("(t >", "").replace(")", "").replace("N m", "")
    t_step, value = (float(s) for s in text.split("*"))
    return t_step, value


def run_open_loop(
    plant: Model, header: dict[str, Any], volt: np.ndarray, *, load: str, load_as_state: bool
) -> Recording:
    """driveobs' plant driven by motulator's applied voltages and load torque over the voltage window."""
    Ts = header["control"]["T_s"]
    n = volt.shape[0]
    t_end = n * Ts
    t = tuple(np.arange(n) * Ts)
    t_step, value = load_step(header)
    va, vb = stator_voltages(plant)
    load_driver = (ImposedState if load_as_state else InputProfile)(load, step_profile(t_step, value, t_end))
    drivers = [
        InputProfile(va, PiecewiseLinear(t, tuple(volt[:, 0]))),
        InputProfile(vb, PiecewiseLinear(t, tuple(volt[:, 1]))),
        load_driver,
    ]
    return simulate(plant, t_end=t_end, Ts=Ts, drivers=drivers)


def roles(plant: Model) -> InductionRoles | SynchronousFlux:
    """The plant's declared roles (every machine of the library declares them)."""
    assert plant.flux is not None, f"{plant.name}: no declared roles"
    return plant.flux


def stator_voltages(plant: Model) -> tuple[str, str]:
    """The two inputs that enter the declared stator-current equations (found from ``f``, not by name)."""
    rows = [plant.state_names.index(n) for n in roles(plant).stator]
    names = [u for u in plant.input_names if any(sp.diff(plant.f[r], plant.sym(u)) != 0 for r in rows)]
    assert len(names) == 2, f"{plant.name}: stator voltages {names}"
    return names[0], names[1]


def common_rows(header: dict[str, Any], traj: dict[str, np.ndarray], rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the motulator trajectory inside driveobs' run and their sample indices there."""
    Ts = header["control"]["T_s"]
    t_rec = np.asarray(rec["t"])
    rows = np.flatnonzero(traj["t"] <= t_rec[-1] + 1e-9)
    k = np.rint(traj["t"][rows] / Ts).astype(int)
    assert np.allclose(t_rec[k], traj["t"][rows], atol=1e-9)
    return rows, k


def rel_error(ours: np.ndarray, ref: np.ndarray, scale: float) -> float:
    return float(np.max(np.abs(ours - ref)) / scale)


# ---------------------------------------------------------------------------------------------- models
def im_plant_from(header: dict[str, Any], name: str = "im_plant") -> Model:
    """driveobs' induction machine with motulator's inverse-Gamma parameters (the exact T-form equivalent)."""
    m = header["machine_inverse_gamma"]
    plant = get_machine(name)
    return plant.with_parameters(
        R_s=m["R_s"],
        R_r=m["R_R"],
        L_s=m["L_sgm"] + m["L_M"],
        L_r=m["L_M"],
        M=m["L_M"],
        p=float(m["n_p"]),
        J=m["J"],
        f_v=0.0,
    )


def pmsm_from(header: dict[str, Any]) -> Model:
    m = header["machine"]
    return get_machine("ipmsm_mech").with_parameters(
        R_s=m["R_s"], L_d=m["L_d"], L_q=m["L_q"], psi_r=m["psi_f"], p=float(m["n_p"]), J=m["J"], f_v=0.0
    )


def im_closed_loop(header: dict[str, Any], w_ref: float) -> tuple[Model, Any, Any]:
    """The IM example's scenario with driveobs' sensorless loop: ``(plant, tuning, run)``, ``run()`` simulating.

    :class:`~driveobs.simulation.sensorless.SensorlessSpeedControl` on an EKF of driveobs' ``im`` model with
    the converted parameters (RK4 prediction), motulator's flux level ``nom_psi_R``, current limit, voltage
    limit ``k_u u_dc / sqrt(3)``, current bandwidth ``alpha_c`` and a speed PI with its double pole at
    ``-alpha_s`` (``speed_bandwidth = 2 alpha_s``)."""
    from driveobs.estimation import EKFConfig
    from driveobs.observers.kalman import build_ekf
    from driveobs.simulation.sensorless import SensorlessSpeedControl, speed_control_tuning

    c, m = header["control"], header["machine_inverse_gamma"]
    Ts, t_end = c["T_s"], header["t_stop"]
    plant = im_plant_from(header)
    observer_model = get_machine("im").with_parameters(
        R_s=m["R_s"], R_r=m["R_R"], L_s=m["L_sgm"] + m["L_M"], L_r=m["L_M"], M=m["L_M"], p=float(m["n_p"]), J=m["J"]
    )
    v_max = c["k_u"] * header["converter"]["u_dc"] / np.sqrt(3.0)
    tuning = speed_control_tuning(
        observer_model,
        current_bandwidth=c["current_ctrl_alpha_c"],
        speed_bandwidth=2.0 * c["speed_ctrl_alpha_s"],
        i_max=c["max_i_s"],
        v_max=v_max,
        flux=c["nom_psi_R"],
    )
    cfg = EKFConfig(
        Q=np.diag([1e-2, 1e-2, 1e-6, 1e-6, 1.0, 1e-1]),
        R=np.diag([1e-3, 1e-3]),
        P0=np.diag([1, 1, 1e-2, 1e-2, 100, 10]),
        x0=np.zeros(observer_model.n),
        Ts=Ts,
        method="rk4",
    )
    t_step, value = load_step(header)
    ctrl = SensorlessSpeedControl(
        build_ekf(observer_model, cfg, Ts), step_profile(0.2, w_ref, t_end), tuning.i_d_ref, tuning.config
    )
    load = InputProfile("T_l", step_profile(t_step, value, t_end))
    return plant, tuning, lambda: simulate(plant, t_end=t_end, Ts=Ts, controllers=[ctrl], drivers=[load])


# ---------------------------------------------------------------------------------------------- tests
def test_reference_files_are_small_and_documented() -> None:
    files = sorted(DATA.glob("*.csv"))
    assert len(files) == 5
    assert sum(f.stat().st_size for f in files) < 400_000
    header, traj = read_csv(DATA / f"{PMSM_INJ}.csv")  # the injection run has no voltage file
    assert header["motulator_version"] == "0.5.0" and header["simulated_s_per_wall_s"] > 0
    assert header["control"]["T_s"] == 250e-6 and traj["t"].size == 801
    for name in (IM, PMSM):
        header, traj, volt = example(name)
        assert header["motulator_version"] == "0.5.0"
        assert header["simulated_s_per_wall_s"] > 0
        assert header["control"]["T_s"] == 250e-6
        assert traj["t"].size > 500 and volt.shape[0] >= 4000
        # decimated rows lie on the control grid
        k = traj["t"] / header["control"]["T_s"]
        assert np.allclose(k, np.rint(k), atol=1e-6)


def test_inverse_gamma_is_the_t_form_exactly() -> None:
    """motulator's Gamma-model equations (``drive/model/_machine.py``) with the Gamma parameters of its
    ``from_inv_gamma_model_pars``, written in driveobs' states ``(i_s, psi_R)``, equal ``im_plant``'s vector
    field under ``R_r = R_R, L_r = M = L_M, L_s = L_sgm + L_M`` -- the torque with its 3/2 included."""
    plant = get_machine("im_plant")
    R_s, R_R, L_sgm, L_M, n_p, J = sp.symbols("R_s R_R L_sgm L_M n_p J", positive=True)
    i_a, i_b, p_a, p_b, w_e, v_a, v_b, T_l = (plant.sym(n) for n in (*plant.state_names, *plant.input_names))
    # motulator's Gamma parameters from the inverse-Gamma ones
    g = L_M / (L_M + L_sgm)
    R_r, L_ell, L_s = R_R / g**2, L_sgm / g, L_M + L_sgm
    # driveobs' state (i_s, psi_R) as motulator's Gamma state (psi_ss, psi_rs): psi_s = L_sgm i_s + psi_R,
    # psi_R = g psi_rs
    i_s = i_a + sp.I * i_b
    psi_R = p_a + sp.I * p_b
    psi_ss, psi_rs = L_sgm * i_s + psi_R, psi_R / g
    w_M = w_e / n_p
    i_rs = (psi_rs - psi_ss) / L_ell
    i_ss = psi_ss / L_s - i_rs
    d_psi_ss = (v_a + sp.I * v_b) - R_s * i_ss
    d_psi_rs = -R_r * i_rs + sp.I * n_p * w_M * psi_rs
    tau_M = sp.Rational(3, 2) * n_p * sp.im(sp.expand(i_ss * sp.conjugate(psi_ss)))
    d_psi_R = g * d_psi_rs
    d_i_s = (d_psi_ss - d_psi_R) / L_sgm
    motulator = [sp.re(d_i_s), sp.im(d_i_s), sp.re(d_psi_R), sp.im(d_psi_R), n_p * (tau_M - T_l) / J]
    # the currents that motulator computes from its fluxes are driveobs' states
    assert sp.simplify(sp.expand_complex(i_ss - i_s)) == 0
    subs = {
        plant.sym("R_s"): R_s,
        plant.sym("R_r"): R_R,
        plant.sym("L_s"): L_sgm + L_M,
        plant.sym("L_r"): L_M,
        plant.sym("M"): L_M,
        plant.sym("p"): n_p,
        plant.sym("J"): J,
        plant.sym("f_v"): 0,
    }
    ours = plant.expand(plant.f).xreplace(subs)
    for i, name in enumerate(plant.state_names):
        diff = sp.simplify(sp.expand_complex(ours[i] - motulator[i]))
        assert diff == 0, f"{name}: driveobs - motulator = {diff}"


def test_paper_torque_convention_is_not_motulators() -> None:
    """The same open-loop run fails with the paper's torque (no 3/2): the speed is off by 12 % (0.03 % with
    the physical torque), so the anchor sees the convention."""
    plant = get_machine("im_plant_paper")
    header, traj, volt = example(IM)
    rec = run_open_loop(im_plant_from(header, "im_plant_paper"), header, volt, load="T_l", load_as_state=False)
    rows, k = common_rows(header, traj, rec)
    speed = roles(plant).speed
    w_scale = float(np.max(np.abs(traj["omega_e"][rows])))
    assert rel_error(np.asarray(rec[speed])[k], traj["omega_e"][rows], w_scale) > 0.05  # measured 12 %


def test_im_open_loop_matches_motulator() -> None:
    """2.2-kW IM, inverse-Gamma parameters, motulator's voltages and load step (start-up, acceleration to
    157 rad/s, 14.6 N m at 0.75 s): currents within 0.5 % of their peak, speed and flux within 0.1 %
    (measured: 0.055 %, 0.027 %, 0.03 %)."""
    header, traj, volt = example(IM)
    plant = im_plant_from(header)
    rec = run_open_loop(plant, header, volt, load="T_l", load_as_state=False)
    rows, k = common_rows(header, traj, rec)
    r = roles(plant)
    assert isinstance(r, InductionRoles)
    (ia, ib), (pa, pb), speed = r.stator, r.rotor_flux, r.speed
    i_ref = np.hypot(traj["i_sa"][rows], traj["i_sb"][rows])
    i_scale = float(np.max(i_ref))
    assert rel_error(np.asarray(rec[ia])[k], traj["i_sa"][rows], i_scale) < 5e-3
    assert rel_error(np.asarray(rec[ib])[k], traj["i_sb"][rows], i_scale) < 5e-3
    w_scale = float(np.max(np.abs(traj["omega_e"][rows])))
    assert w_scale > 150.0  # the window covers the acceleration
    assert rel_error(np.asarray(rec[speed])[k], traj["omega_e"][rows], w_scale) < 1e-3
    psi_scale = float(np.max(np.hypot(traj["psi_Ra"][rows], traj["psi_Rb"][rows])))
    assert rel_error(np.asarray(rec[pa])[k], traj["psi_Ra"][rows], psi_scale) < 1e-3
    assert rel_error(np.asarray(rec[pb])[k], traj["psi_Rb"][rows], psi_scale) < 1e-3
    # and the load step is inside the window: the speed dips after it
    after = rows[(traj["t"][rows] > 0.75) & (traj["t"][rows] < 0.85)]
    assert np.min(traj["omega_e"][after]) < 0.99 * w_scale


def test_pmsm_open_loop_matches_motulator() -> None:
    """2.2-kW PMSM: motulator's voltages (start, acceleration to 942 rad/s in field weakening, 9.8 N m at
    0.8 s) drive ``ipmsm_mech``: currents within 0.5 % of their peak, speed within 0.1 %, angle within 5 mrad
    (measured: 0.13 %, 0.005 %, 0.95 mrad)."""
    header, traj, volt = example(PMSM)
    plant = pmsm_from(header)
    rec = run_open_loop(plant, header, volt, load="T_l", load_as_state=True)
    rows, k = common_rows(header, traj, rec)
    r = roles(plant)
    assert isinstance(r, SynchronousFlux)
    (ia, ib), speed, angle = r.stator, r.speed, r.angle
    i_scale = float(np.max(np.hypot(traj["i_sa"][rows], traj["i_sb"][rows])))
    assert rel_error(np.asarray(rec[ia])[k], traj["i_sa"][rows], i_scale) < 5e-3
    assert rel_error(np.asarray(rec[ib])[k], traj["i_sb"][rows], i_scale) < 5e-3
    w_scale = float(np.max(np.abs(traj["omega_e"][rows])))
    assert w_scale > 900.0
    assert rel_error(np.asarray(rec[speed])[k], traj["omega_e"][rows], w_scale) < 1e-3
    d_theta = np.angle(np.exp(1j * (np.asarray(rec[angle])[k] - traj["theta_e"][rows])))
    assert float(np.max(np.abs(d_theta))) < 5e-3


@pytest.mark.parametrize("name", [IM, PMSM])
def test_motulator_observer_converged(name: str) -> None:
    """The reference itself is sound: motulator's sensorless estimates track its true speed (and the PMSM's
    angle) after start-up, so the closed-loop trajectories are a fair target."""
    header, traj, _ = example(name)
    t_load, _ = load_step(header)
    t_end = traj["t"][-1]
    w_top = float(np.max(np.abs(traj["omega_e"])))
    for a, b in ((0.5, t_load), (t_load + 0.2, t_end)):  # settled, before and after the load step
        late = (traj["t"] > a) & (traj["t"] <= b)
        err = np.abs(traj["omega_e_hat"][late] - traj["omega_e"][late])
        assert np.max(err) < 0.01 * w_top, f"{name}: speed estimate off by {np.max(err):.3g} rad/s on ({a}, {b}]"
        if "theta_e_hat" in traj:
            d = np.angle(np.exp(1j * (traj["theta_e_hat"][late] - traj["theta_e"][late])))
            assert np.max(np.abs(d)) < 0.05


# ---------------------------------------------------------------------------------------------- closed loop
def test_im_sensorless_closed_loop_against_motulator() -> None:
    """The IM example's speed run (157 rad/s at 0.2 s, 14.6 N m at 0.75 s) with driveobs' sensorless loop:
    :class:`~driveobs.simulation.sensorless.SensorlessSpeedControl` on an EKF of the ``im`` model (RK4
    prediction), motulator's flux level, current limit, voltage limit and bandwidths (speed PI with a double
    pole at ``-alpha_s``, current PI ``alpha_c``). Settled, before and after the load step, the speed and the
    current amplitude agree with motulator's within 0.5 % and 1 % (measured: about 0.01 % and 0.01 %); the
    transients differ by design (driveobs' 1-DOF speed PI overshoots to 167 rad/s where motulator's 2-DOF PI
    with reference feed-forward does not: largest speed difference 24 rad/s, 15 % of the reference), bounded
    here at 20 %."""
    header, traj, _ = example(IM)
    c, m = header["control"], header["machine_inverse_gamma"]
    t_step, _ = load_step(header)
    t_end, w_ref = header["t_stop"], float(np.max(traj["omega_e_ref"]))
    plant, tuning, run = im_closed_loop(header, w_ref)
    rec = run()
    rows, k = common_rows(header, traj, rec)
    (ia, ib), speed = roles(plant).stator, roles(plant).speed
    w = np.asarray(rec[speed])[k]
    i_amp = np.hypot(np.asarray(rec[ia])[k], np.asarray(rec[ib])[k])
    t = traj["t"][rows]
    i_ref = np.hypot(traj["i_sa"][rows], traj["i_sb"][rows])
    for a, b in ((0.6, t_step), (t_step + 0.35, t_end)):
        s = (t > a) & (t <= b)
        assert np.max(np.abs(w[s] - traj["omega_e"][rows][s])) < 5e-3 * w_ref
        assert np.max(np.abs(i_amp[s] - i_ref[s])) < 1e-2 * np.max(i_ref[s])
    assert np.max(np.abs(w - traj["omega_e"][rows])) < 0.2 * w_ref
    assert abs(tuning.i_d_ref - c["nom_psi_R"] / m["L_M"]) < 1e-9 * tuning.i_d_ref  # psi_R = L_M i_d


# ---------------------------------------------------------------------------------------------- signal injection
def constant_state(plant: Model) -> str:
    """The plant's constant state (``d x / dt = 0``: the load torque of ``ipmsm_mech``), found from ``f``."""
    names = [n for n, e in zip(plant.state_names, plant.expand(plant.f), strict=True) if sp.simplify(e) == 0]
    assert len(names) == 1, f"{plant.name}: constant states {names}"
    return names[0]


def air_gap_torque(plant: Model, i_a: np.ndarray, i_b: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The machine's torque from stator currents and rotor angle, read off the speed equation: ``T_e = f_omega
    (T_l = 0, omega = 0) / (-d f_omega / d T_l)``, so that ``T_e = T_l`` at constant speed."""
    r = roles(plant)
    assert isinstance(r, SynchronousFlux)
    load = plant.sym(constant_state(plant))
    f_w = plant.expand(plant.f)[plant.state_names.index(r.speed)].xreplace(plant.numeric_substitution())
    scale = float(-sp.diff(f_w, load))
    e = f_w.xreplace({load: 0, plant.sym(r.speed): 0}) / scale
    fn = sp.lambdify([plant.sym(n) for n in (*r.stator, r.angle)], e, "numpy")
    return np.asarray(fn(i_a, i_b, theta), dtype=float) * np.ones_like(i_a)


def pmsm_injection_loop(header: dict[str, Any], pll_damping: float = 1.0) -> tuple[Model, Any]:
    """motulator's signal-injection example with driveobs' sensorless loop: ``(plant, run)``.

    :class:`~driveobs.simulation.sensorless.SensorlessSpeedControl` on
    :func:`~driveobs.observers.build_injection` (``kind="square"``, motulator's ``U_inj``, PLL bandwidth
    ``w_o``), ``i_d_ref = 0``, motulator's current limit, ``alpha_c`` and a speed PI with its double pole at
    ``-alpha_s``; the voltage limit of the current PI ``u_dc / sqrt(3)``. ``pll_damping``: driveobs' PLL is
    critically damped by default (``k_p = 2 w_p``); motulator's has ``k_p = w_o``, a damping of 0.5."""
    from driveobs.observers import InjectionConfig, build_injection
    from driveobs.simulation.sensorless import SensorlessSpeedControl, speed_control_tuning

    c = header["control"]
    Ts, t_end = c["T_s"], header["t_stop"]
    plant = pmsm_from(header)
    tuning = speed_control_tuning(
        plant,
        current_bandwidth=c["current_ctrl_alpha_c"],
        speed_bandwidth=2.0 * c["speed_ctrl_alpha_s"],
        i_max=c["max_i_s"],
        v_max=header["converter"]["u_dc"] / np.sqrt(3.0),
    )
    cfg = InjectionConfig(
        amplitude=c["injection_amplitude"], kind="square", pll_bandwidth=c["pll_w_o"], pll_damping=pll_damping
    )
    observer = build_injection(plant, cfg, Ts)
    w, tl = header["speed_ref"], header["load_torque"]
    w_ref = PiecewiseLinear(tuple(w["times"]), tuple(float(v) for v in w["values"]))
    ctrl = SensorlessSpeedControl(observer, w_ref, 0.0, tuning.config)
    load_profile = PiecewiseLinear(tuple(tl["times"]), tuple(float(v) for v in tl["values"]))
    load = ImposedState(constant_state(plant), load_profile)
    return plant, lambda: simulate(plant, t_end=t_end, Ts=Ts, controllers=[ctrl], drivers=[load])


def injection_comparison(pll_damping: float = 1.0) -> dict[str, Any]:
    """Both trajectories of the signal-injection run on motulator's rows: speed, fundamental current (mean of
    two consecutive samples, as exported), its amplitude and the torque it makes, and driveobs' angle error."""
    header, traj = read_csv(DATA / f"{PMSM_INJ}.csv")
    plant, run = pmsm_injection_loop(header, pll_damping)
    rec = run()
    rows, k = common_rows(header, traj, rec)
    assert rows.size == traj["t"].size
    r = roles(plant)
    assert isinstance(r, SynchronousFlux)
    ia, ib = (np.asarray(rec[n]) for n in r.stator)
    fa, fb = (0.5 * (x + np.concatenate([x[:1], x[:-1]]))[k] for x in (ia, ib))
    theta = np.asarray(rec[r.angle])[k]
    return {
        "header": header,
        "t": traj["t"],
        "w": np.asarray(rec[r.speed])[k],
        "w_mot": traj["omega_e"],
        "i": np.hypot(fa, fb),
        "i_mot": np.hypot(traj["i_sa"], traj["i_sb"]),
        "T": air_gap_torque(plant, fa, fb, theta),
        "T_mot": air_gap_torque(plant, traj["i_sa"], traj["i_sb"], traj["theta_e"]),
        "T_l": traj["T_l"],
        "angle_error": np.asarray(rec["angle_error"]),
        "angle_error_mot": np.angle(np.exp(1j * (traj["theta_e_hat"] - traj["theta_e"]))),
        "w_ref": float(np.max(traj["omega_e_ref"])),
    }


#: settled windows of the injection run: (start, end, load on)
INJ_SETTLED = ((0.8, 1.0, True), (1.3, 1.5, True), (2.75, 3.0, True), (3.3, 3.5, True), (3.8, 4.0, False))


def test_motulator_injection_reference_is_sound() -> None:
    """motulator's square-wave injection holds the angle through standstill, reversal and the rated load
    (largest error 0.056 rad on the exported rows) and its PLL speed follows the true one when settled."""
    header, traj = read_csv(DATA / f"{PMSM_INJ}.csv")
    d = np.angle(np.exp(1j * (traj["theta_e_hat"] - traj["theta_e"])))
    assert np.max(np.abs(d)) < 0.1
    assert np.max(traj["T_l"]) == max(header["load_torque"]["values"])
    assert abs(np.max(np.abs(traj["omega_e_ref"])) - max(np.abs(header["speed_ref"]["values"]))) < 1e-4
    for a, b, _ in INJ_SETTLED:
        s = (traj["t"] > a) & (traj["t"] <= b)
        assert np.max(np.abs(traj["omega_e_hat"][s] - traj["omega_e"][s])) < 0.05


def test_pmsm_injection_closed_loop_against_motulator() -> None:
    """motulator's 2.2-kW PMSM signal-injection example (rated load at standstill, +-47 rad/s, reversal) with
    driveobs' loop on its square-wave injection and a PLL of the same bandwidth. Settled (five windows, with
    and without load): speed within 0.5 % of the reference (measured 0.34 %), torque from the currents within
    1 % of motulator's (measured 0.3 %) and of the load; the current amplitude 1.1 % above motulator's, which
    runs MTPA (``i_d = -0.84 A``) where driveobs' loop holds ``i_d = 0``. Transients differ: driveobs' 1-DOF
    speed PI overshoots the 47-rad/s step to 59.7 rad/s (motulator's 2-DOF PI: none) and its critically damped
    PLL lags more, so the rated-load step dips to -51.9 rad/s against -43.9 (largest difference 26.6 rad/s,
    56 % of the reference). The angle error stays below 0.26 rad (0.043 on the exported rows; motulator 0.056)."""
    r = injection_comparison()
    t, w_ref = r["t"], r["w_ref"]
    for a, b, loaded in INJ_SETTLED:
        s = (t > a) & (t <= b)
        assert np.max(np.abs(r["w"][s] - r["w_mot"][s])) < 5e-3 * w_ref, (a, b)
        if loaded:
            assert abs(np.mean(r["T"][s]) - np.mean(r["T_mot"][s])) < 0.01 * 14.0, (a, b)
            assert abs(np.mean(r["T"][s]) - 14.0) < 0.01 * 14.0, (a, b)
            ratio = np.mean(r["i"][s]) / np.mean(r["i_mot"][s])
            assert 1.0 < ratio < 1.03, (a, b, ratio)  # MTPA is the least current for the torque
    assert np.max(np.abs(r["angle_error"])) < 0.3
    w = r["w"]
    step = (t > 1.0) & (t <= 1.5)
    assert np.max(w[step]) > 1.15 * w_ref > 1.001 * np.max(r["w_mot"][step])  # 1-DOF overshoot, 2-DOF none
    assert np.max(np.abs(w - r["w_mot"])) < 0.7 * w_ref


def test_pmsm_injection_with_motulators_pll_gains() -> None:
    """The load-step dip is the PLL's damping: with motulator's PLL gains (``k_p = w_o``, ``k_i = w_o^2``:
    ``InjectionConfig.pll_damping = 0.5``) the rated-load dip agrees within 5 %
    (measured -45.2 against -43.9 rad/s, 3 %) and the largest speed difference falls from 56 % to 43 % of the
    reference; what is left is the 1-DOF speed PI's overshoot."""
    r = injection_comparison(pll_damping=0.5)
    t = r["t"]
    on = (t > 0.5) & (t <= 0.8)
    dip, dip_mot = float(np.min(r["w"][on])), float(np.min(r["w_mot"][on]))
    assert dip_mot < -40.0
    assert abs(dip - dip_mot) < 0.05 * abs(dip_mot)
    assert np.max(np.abs(r["w"] - r["w_mot"])) < 0.5 * r["w_ref"]
