"""The Kalman observers' steps (driveobs.observers.kalman): the EKF step is run_ekf, the UKF is filterpy's
UnscentedKalmanFilter, the UKF converges where the machine is observable, bad configurations are refused.

Every test asserts a physical or numerical property; none measures wall time.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from driveobs.estimation import EKFConfig, run_ekf
from driveobs.frames import wrap_angle
from driveobs.kernels import compile_model
from driveobs.machines import get_machine
from driveobs.model import Model
from driveobs.observers.base import ObserverError, ObserverStep
from driveobs.observers.kalman import UKFConfig, build_ekf, build_ukf, ukf_weights
from driveobs.observers.replay import replay
from driveobs.simulation import CurrentPI, ImposedSpeed, InputProfile, PiecewiseLinear, simulate, v_over_f

TS = 1e-4
SPEED = 300.0  # rad/s electrical, the IPMSM's operating point
THETA0 = 0.3  # the IPMSM's true initial angle, rad


# ---------------------------------------------------------------------------------------------- recordings
@pytest.fixture(scope="module")
def im_run() -> dict[str, np.ndarray]:
    """The IM plant under V/f: 5 -> 25 Hz in 0.5 s, then 25 Hz with 2 N m of load (a motoring point)."""
    freq = PiecewiseLinear.from_points([(0.0, 5.0), (0.5, 25.0), (1.5, 25.0)])
    rec = simulate(
        get_machine("im_plant"),
        t_end=1.5,
        Ts=TS,
        drivers=[v_over_f(freq, v_per_hz=8, v_boost=5), InputProfile("T_l", 2.0)],
    )
    return {n: np.asarray(rec[n]) for n in ("i_sa", "i_sb", "v_sa", "v_sb", "psi_ra", "psi_rb", "omega_e")}


@pytest.fixture(scope="module")
def ipmsm_run() -> dict[str, np.ndarray]:
    """The IPMSM at 300 rad/s under dq current control with the true angle (i_d = -20 A, i_q = 50 A)."""
    m = get_machine("ipmsm")
    pv = m.parameter_values  # the test's controller is tuned on the plant (the observers never read names)
    cur = CurrentPI.from_bandwidth(
        2 * math.pi * 200, R_s=pv["R_s"], L_d=pv["L_d"], L_q=pv["L_q"], i_d_ref=-20.0, i_q_ref=50.0
    )
    rec = simulate(
        m, t_end=0.1, Ts=TS, drivers=[ImposedSpeed(SPEED)], controllers=[cur], x0={"omega": SPEED, "theta": THETA0}
    )
    return {n: np.asarray(rec[n]) for n in ("i_sa", "i_sb", "v_sa", "v_sb", "omega", "theta")}


def _yu(run: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return np.column_stack([run["i_sa"], run["i_sb"]]), np.column_stack([run["v_sa"], run["v_sb"]])


def im_config(method: str = "euler") -> EKFConfig:
    return EKFConfig(
        Q=[1e-4, 1e-4, 1e-8, 1e-8, 1e-2, 1e-2],
        R=[1e-3, 1e-3],
        P0=[1, 1, 0.01, 0.01, 100, 10],
        x0=[0, 0, 0.01, 0, 0, 0],
        Ts=TS,
        method=method,  # type: ignore[arg-type]
        label="im_filter",
    )


def ipmsm_config(method: str = "rk4") -> EKFConfig:
    """Initial angle 0.8 rad off, speed 50 rad/s off."""
    return EKFConfig(
        Q=[1e-2, 1e-2, 1e-1, 1e-6],
        R=[1e-2, 1e-2],
        P0=[1, 1, 1e4, 1.0],
        x0=[0, 0, SPEED - 50.0, THETA0 + 0.8],
        Ts=TS,
        method=method,  # type: ignore[arg-type]
        label="ipmsm_filter",
    )


def _states(obs: ObserverStep, est: dict[str, np.ndarray], model: Model) -> np.ndarray:
    """The state estimates, ``outputs[2 : 2 + n]`` (``<state>_hat``, or ``<state>_state_hat`` where that
    repeats ``theta_hat``/``omega_hat``)."""
    names = obs.outputs[2 : 2 + model.n]
    assert all(o in (f"{s}_hat", f"{s}_state_hat") for o, s in zip(names, model.state_names, strict=True))
    assert len(set(obs.outputs)) == len(obs.outputs)
    return np.column_stack([est[o] for o in names])


# ---------------------------------------------------------------------------------------------- the EKF step
@pytest.mark.parametrize(("machine", "make", "n_samples"), [("im", im_config, 3000), ("ipmsm", ipmsm_config, 600)])
def test_ekf_step_gives_run_ekf_estimates_and_covariances(
    machine: str, make: Any, n_samples: int, request: pytest.FixtureRequest
) -> None:
    run = request.getfixturevalue("im_run" if machine == "im" else "ipmsm_run")
    model = get_machine(machine)
    cfg = make()
    Y, U = _yu(run)
    Y, U = Y[:n_samples], U[:n_samples]
    ref = run_ekf(model, np.arange(n_samples) * TS, U, Y, cfg)
    obs = build_ekf(model, cfg, TS)
    n = model.n
    mem = obs.mem0.copy()
    x = np.empty((n_samples, n))
    Pd = np.empty((n_samples, n))
    nis = np.empty(n_samples)
    diag = [c for c, (i, j) in enumerate((i, j) for i in range(n) for j in range(i, n)) if i == j]
    for k in range(n_samples):
        obs.step(mem, obs.par, TS, Y[k], U[max(k - 1, 0)])
        x[k] = mem[2 : 2 + n]
        Pd[k] = mem[4 + n + np.array(diag)]
        nis[k] = mem[2 + n]
    assert mem[3 + n] == 0.0  # status: running
    scale = np.max(np.abs(ref.x_hat), axis=0) + 1e-12
    assert np.max(np.abs(x - ref.x_hat) / scale) < 1e-9
    assert np.max(np.abs(Pd - ref.P_diag) / (np.abs(ref.P_diag) + 1e-300)) < 1e-9
    assert np.allclose(nis, ref.nis, rtol=1e-9, atol=1e-12)
    # the replayed outputs are the same numbers
    est = replay(obs, Y, U, TS)
    assert np.array_equal(_states(obs, est, model), x)


# ---------------------------------------------------------------------------------------------- the UKF
def test_ukf_weights_are_those_of_the_scaled_unscented_transform() -> None:
    Wm, Wc = ukf_weights(2, 1.0, 2.0, 1.0)  # lambda = 1
    assert np.allclose(Wm, [1 / 3, 1 / 6, 1 / 6, 1 / 6, 1 / 6])
    assert np.allclose(Wc, [1 / 3 + 2.0, 1 / 6, 1 / 6, 1 / 6, 1 / 6])
    rng = np.random.default_rng(3)
    for n, alpha, beta, kappa in ((3, 0.1, 2.0, 0.0), (6, 0.5, 0.0, 1.0), (4, 1.0, 2.0, -1.0)):
        Wm, Wc = ukf_weights(n, alpha, beta, kappa)
        assert abs(Wm.sum() - 1.0) < 1e-12
        # the sigma points reproduce the mean and the covariance of any Gaussian exactly
        A = rng.normal(size=(n, n))
        P = A @ A.T + n * np.eye(n)
        m = rng.normal(size=n)
        L = np.linalg.cholesky(P) * math.sqrt(alpha**2 * (n + kappa))
        X = np.vstack([m, m + L.T, m - L.T])
        mean = Wm @ X
        assert np.allclose(mean, m, rtol=0, atol=1e-9 * max(1.0, float(np.max(np.abs(m)))) / alpha**2)
        D = X - m
        assert np.allclose((D.T * Wc) @ D, P, rtol=1e-9)


@pytest.mark.parametrize(
    ("machine", "make", "scaling"),
    [("im", lambda: im_config("euler"), (1.0, 2.0, 0.0)), ("ipmsm", lambda: ipmsm_config("rk4"), (0.5, 2.0, 1.0))],
)
def test_ukf_step_is_filterpys_unscented_kalman_filter(
    machine: str, make: Any, scaling: tuple[float, float, float], request: pytest.FixtureRequest
) -> None:
    run = request.getfixturevalue("im_run" if machine == "im" else "ipmsm_run")
    model = get_machine(machine)
    cfg = make()
    alpha, beta, kappa = scaling
    n_samples = 400
    Y, U = _yu(run)
    Y, U = Y[:n_samples], U[:n_samples]
    mine = _states(obs := build_ukf(model, UKFConfig(cfg, alpha, beta, kappa), TS), replay(obs, Y, U, TS), model)

    k = compile_model(model)
    step = k.step_rk4 if cfg.method == "rk4" else k.step_euler
    angle = np.array([v.angle for v in model.states])

    def residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = np.asarray(a - b, dtype=float)
        d[..., angle] = wrap_angle(d[..., angle])
        return d

    def mean(sigmas: np.ndarray, W: np.ndarray) -> np.ndarray:
        x = W @ sigmas
        x[angle] = np.arctan2(W @ np.sin(sigmas[:, angle]), W @ np.cos(sigmas[:, angle]))
        return x

    points = MerweScaledSigmaPoints(k.n, alpha, beta, kappa, subtract=residual)
    ukf = UnscentedKalmanFilter(
        k.n,
        k.ny,
        TS,
        hx=lambda x: k.h(np.ascontiguousarray(x, dtype=float), k.params),
        fx=lambda x, dt, u: step(np.ascontiguousarray(x, dtype=float), u, k.params, dt),
        points=points,
        x_mean_fn=mean,
        residual_x=residual,
    )
    ukf.x, ukf.P, ukf.Q, ukf.R = cfg.x0.copy(), cfg.P0.copy(), cfg.Q_discrete.copy(), cfg.R.copy()
    ref = np.empty_like(mine)
    for i in range(n_samples):
        if i == 0:  # the first sample corrects the prior (no prediction)
            ukf.sigmas_f = points.sigma_points(ukf.x, ukf.P)
        else:
            ukf.predict(u=U[i - 1])
        ukf.update(Y[i])
        ref[i] = ukf.x
    err = residual(mine, ref)
    assert np.max(np.abs(err) / (np.abs(ref) + 1e-3)) < 1e-8


def test_ukf_converges_on_the_induction_machine_at_a_motoring_point(im_run: dict[str, np.ndarray]) -> None:
    model = get_machine("im")
    Y, U = _yu(im_run)
    est = replay(build_ukf(model, UKFConfig(im_config("euler")), TS), Y, U, TS)
    assert est["status"][-1] == 0.0
    last = slice(-2000, None)  # the last 0.2 s, at 25 Hz with load
    speed_err = np.abs(est["omega_hat"][last] - im_run["omega_e"][last]) / np.abs(im_run["omega_e"][last])
    assert np.max(speed_err) < 0.01
    flux_angle = np.arctan2(im_run["psi_rb"], im_run["psi_ra"])
    assert np.max(np.abs(wrap_angle(est["theta_hat"][last] - flux_angle[last]))) < math.radians(2.0)
    assert np.allclose(est["psi_ra_hat"][last], im_run["psi_ra"][last], rtol=0, atol=0.02 * np.max(im_run["psi_ra"]))


def test_ukf_converges_on_an_ipmsm_at_speed(ipmsm_run: dict[str, np.ndarray]) -> None:
    model = get_machine("ipmsm")
    Y, U = _yu(ipmsm_run)
    obs = build_ukf(model, UKFConfig(ipmsm_config("rk4")), TS)
    est = replay(obs, Y, U, TS)
    assert est["status"][-1] == 0.0
    err0 = wrap_angle(est["theta_hat"][0] - ipmsm_run["theta"][0])
    assert abs(err0) > 0.5  # it started off
    last = slice(-500, None)
    assert np.max(np.abs(wrap_angle(est["theta_hat"][last] - ipmsm_run["theta"][last]))) < math.radians(0.5)
    assert np.max(np.abs(est["omega_hat"][last] - SPEED)) < 0.001 * SPEED
    assert est["nis"][last].mean() < 10.0  # R fits the noiseless data: the innovations are small


# ---------------------------------------------------------------------------------------------- refusals
def test_ukf_configs_and_models_that_do_not_fit_are_refused() -> None:
    cfg = ipmsm_config()
    model = get_machine("ipmsm")
    with pytest.raises(ObserverError, match=r"UKFConfig.kalman must be an EKFConfig"):
        UKFConfig("ekf")  # type: ignore[arg-type]
    for field, value, pattern in (
        ("alpha", 0.0, r"alpha must be in \(0, 1\]"),
        ("alpha", 1.5, r"alpha must be in \(0, 1\]"),
        ("beta", -1.0, r"beta must be >= 0"),
        ("kappa", math.nan, r"kappa must be finite"),
        ("alpha", "1", r"alpha must be a number"),
    ):
        with pytest.raises(ObserverError, match=rf"UKF 'ipmsm_filter': {pattern}"):
            UKFConfig(cfg, **{field: value})  # type: ignore[arg-type]
    with pytest.raises(ObserverError, match=r"'ipmsm'.*kappa must make n \+ kappa positive \(n = 4\)"):
        build_ukf(model, UKFConfig(cfg, kappa=-4.0), TS)
    with pytest.raises(ObserverError, match=r"expected a UKFConfig, got EKFConfig"):
        build_ukf(model, cfg, TS)  # type: ignore[arg-type]
    with pytest.raises(ObserverError, match=r"config's Ts = 0.0001 s is not the control sample 0.0002 s"):
        build_ukf(model, UKFConfig(cfg), 2e-4)
    with pytest.raises(ObserverError, match=r"the sample time Ts must be a positive number"):
        build_ukf(model, UKFConfig(cfg), -1.0)
    with pytest.raises(ObserverError, match=r"x0 has 4 entries, the model has 6 states"):
        build_ukf(get_machine("im"), UKFConfig(cfg), TS)
    dc = get_machine("pm_dc")
    dc_cfg = EKFConfig(Q=[1, 1, 1], R=[1], P0=[1, 1, 1], x0=[0, 0, 0], Ts=TS)
    with pytest.raises(ObserverError, match=r"model 'pm_dc' declares no machine roles"):
        build_ukf(dc, UKFConfig(dc_cfg), TS)
    with pytest.raises(ObserverError, match=r"ukf_weights: n must be a positive integer"):
        ukf_weights(0, 1.0, 2.0, 0.0)
