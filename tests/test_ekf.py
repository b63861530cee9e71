"""The discrete EKF (the paper's figure ``ekf``): against filterpy, convergence, the Riccati limit, batch mode,
divergence and input validation."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.linalg
from filterpy.kalman import ExtendedKalmanFilter

from driveobs.estimation import EKFConfig, EstimationError, run_ekf, run_ekf_batch, wrap_angle
from driveobs.kernels import Kernels, compile_model
from driveobs.machines import get_machine
from driveobs.modelfile import model_from_toml

# the paper's IM tuning (section 5.2)
IM_Q = np.diag([100.0, 100.0, 0.1, 0.1, 1e5, 1e4])
IM_X0 = np.array([0.0, 0.0, -0.02, -0.02, 50.0, 5.0])


def simulate(
    k: Kernels, t: np.ndarray, u: np.ndarray, x0: np.ndarray, noise: np.ndarray, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """True states by the kernels' RK4 (inputs held over each sample) and noisy outputs."""
    dt = float(t[1] - t[0])
    x = np.empty((t.shape[0], k.n))
    x[0] = x0
    for i in range(1, t.shape[0]):
        x[i] = k.step_rk4(x[i - 1], u[i - 1], k.params, dt)
    y = np.array([k.h(xi, k.params) for xi in x])
    y += np.random.default_rng(seed).normal(size=y.shape) * noise
    return x, y


def im_recording(n_steps: int, speed: bool = True) -> tuple[Kernels, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The appendix IM (T_r = 2 N m) fed 2 V at 5 Hz from standstill, sampled at 5e-5 s."""
    k = compile_model(get_machine("im_speed" if speed else "im"))
    Ts = 5e-5
    t = np.arange(n_steps) * Ts
    u = 2.0 * np.stack([np.cos(2 * np.pi * 5 * t), np.sin(2 * np.pi * 5 * t)], axis=1)
    noise = np.array([1.0, 1.0, 0.5][: k.ny])
    x, y = simulate(k, t, u, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0]), noise)
    return k, t, u, x, y


def pm_dc_recording(n_steps: int, Ts: float = 1e-4) -> tuple[Kernels, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    k = compile_model(get_machine("pm_dc"))
    t = np.arange(n_steps) * Ts
    u = (24.0 + 12.0 * np.sin(2 * np.pi * 3 * t))[:, None]
    x, y = simulate(k, t, u, np.array([0.0, 0.0, 0.4]), np.array([0.05]))
    return k, t, u, x, y


class _Reference(ExtendedKalmanFilter):  # type: ignore[misc]
    """filterpy's EKF, predicting with our discretised model and fed our Jacobians."""

    def __init__(self, k: Kernels, cfg: EKFConfig) -> None:
        super().__init__(dim_x=k.n, dim_z=k.ny, dim_u=k.m)
        self.k, self.cfg = k, cfg
        self.step = k.step_rk4 if cfg.method == "rk4" else k.step_euler
        self.jac = k.jac_rk4 if cfg.method == "rk4" else k.jac_euler
        self.x = cfg.x0.reshape(-1, 1).copy()
        self.P = cfg.P0.copy()
        self.Q = cfg.Q_discrete.copy()
        self.R = cfg.R.copy()

    def predict_x(self, u: Any = 0) -> None:
        self.x = self.step(self.x[:, 0].copy(), u, self.k.params, self.cfg.Ts).reshape(-1, 1)

    def run(self, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.k.params
        xs, ps = [], []
        self.nis: list[float] = []
        for i in range(y.shape[0]):
            if i > 0:
                self.F = self.jac(self.x[:, 0].copy(), u[i - 1], p, self.cfg.Ts)
                self.predict(u[i - 1])
            self.update(
                y[i].reshape(-1, 1),
                HJacobian=lambda x: self.k.dhdx(x[:, 0].copy(), p),
                Hx=lambda x: self.k.h(x[:, 0].copy(), p).reshape(-1, 1),
            )
            xs.append(self.x[:, 0].copy())
            ps.append(np.diag(self.P).copy())
            self.nis.append(float((self.y.T @ np.linalg.solve(self.S, self.y))[0, 0]))
        return np.array(xs), np.array(ps)


def _assert_close(actual: np.ndarray, expected: np.ndarray, rtol: float, what: str) -> None:
    """Relative to each column's magnitude over the run (states cross zero, so not entry by entry)."""
    scale = np.max(np.abs(expected), axis=0)
    worst = float(np.max(np.abs(actual - expected) / scale))
    assert worst < rtol, f"{what}: relative deviation {worst:.3g}"


@pytest.mark.parametrize(
    ("case", "method", "implementation"),
    [
        ("im_speed", "euler", "unrolled"),
        ("im_speed", "rk4", "unrolled"),
        ("im_speed", "euler", "loop"),
        ("pm_dc", "rk4", "unrolled"),
        ("pm_dc", "euler", "loop"),
    ],
)
def test_agrees_with_filterpy_over_10k_steps(case: str, method: str, implementation: str) -> None:
    n = 10_000
    if case == "im_speed":
        k, t, u, _x, y = im_recording(n)
        cfg = EKFConfig(Q=IM_Q, R=100 * np.eye(3), P0=0.1 * np.eye(6), x0=IM_X0, Ts=5e-5, method=method)  # type: ignore[arg-type]
    else:
        k, t, u, _x, y = pm_dc_recording(n)
        cfg = EKFConfig(
            Q=[1e-2, 1.0, 1e-3], R=[0.05**2], P0=[1.0, 1e4, 1.0], x0=[0.0, 50.0, 0.0], Ts=1e-4, method=method
        )  # type: ignore[arg-type]
    est = run_ekf(k, t, u, y, cfg, implementation=implementation)  # type: ignore[arg-type]
    ref = _Reference(k, cfg)
    ref_x, ref_p = ref.run(u, y)
    _assert_close(est.x_hat, ref_x, 1e-9, "x_hat")
    _assert_close(est.P_diag, ref_p, 1e-9, "diag P")
    # the normalised innovation squared of the compiled loop is filterpy's y^T S^-1 y
    np.testing.assert_allclose(est.nis, ref.nis, rtol=1e-7, atol=1e-12)
    assert est.output_names == k.output_names and np.all(est.nis >= 0)
    # the filter did something: it left its initial guess and its covariance changed
    assert np.max(np.abs(est.x_hat[-1] - cfg.x0) / np.max(np.abs(ref_x), axis=0)) > 0.1
    assert not np.allclose(est.P_diag[-1], np.diag(cfg.P0))


def test_converges_from_a_wrong_initial_state_on_the_observable_dc_machine() -> None:
    """PM-DC: speed and load torque estimated from the current only (section 2.3.1: observable)."""
    k, t, u, x, y = pm_dc_recording(20_000)
    cfg = EKFConfig(Q=[1e-2, 1e-2, 1e-5], R=[0.05**2], P0=[1.0, 1e4, 1.0], x0=[0.0, 50.0, 0.0], Ts=1e-4)
    est = run_ekf(k, t, u, y, cfg)
    err = np.abs(est.x_hat - x)
    assert err[0, 1] > 40 and err[0, 2] > 0.3  # starts far off: 50 rad/s and 0.4 N m
    late = t > 0.2
    assert np.max(err[late, 1]) < 0.5  # rad/s; the speed swings between 0 and 70 rad/s
    assert np.max(err[late, 2]) < 0.02  # N m, of 0.4 N m
    # the variance of the unmeasured states shrank by orders of magnitude
    assert est.P_diag[-1, 1] < 1e-3 * cfg.P0[1, 1] and est.P_diag[-1, 2] < 1e-2 * cfg.P0[2, 2]
    # and the estimation errors are consistent with it (within 4 sigma at the end)
    assert np.all(err[-1] < 4 * np.sqrt(est.P_diag[-1]))


def test_covariance_tends_to_the_riccati_solution_on_a_linear_model() -> None:
    """For an LTI model the EKF is the Kalman filter: P_k|k-1 tends to the discrete algebraic Riccati
    equation's solution, P_k|k = P - P H^T (H P H^T + R)^-1 H P."""
    k, t, u, _x, y = pm_dc_recording(20_000)
    Q, R = np.diag([1e-2, 1.0, 1e-3]), np.array([[0.05**2]])
    cfg = EKFConfig(Q=Q, R=R, P0=[1.0, 1e4, 1.0], x0=[0.0, 50.0, 0.0], Ts=1e-4)
    est = run_ekf(k, t, u, y, cfg)
    F = k.jac_euler(np.zeros(3), np.zeros(1), k.params, cfg.Ts)
    H = k.dhdx(np.zeros(3), k.params)
    prior = scipy.linalg.solve_discrete_are(F.T, H.T, Q, R)
    post = prior - prior @ H.T @ np.linalg.solve(H @ prior @ H.T + R, H @ prior)
    np.testing.assert_allclose(est.P_diag[-1], np.diag(post), rtol=1e-8)
    assert not np.allclose(est.P_diag[10], np.diag(post), rtol=1e-2)  # not there from the start


def test_wrsm_unrolled_and_loop_agree_with_rk4() -> None:
    """The two generated implementations of the loop give the same filter (WRSM, theta in sin/cos)."""
    k = compile_model(get_machine("wrsm"))
    Ts = 1e-4
    t = np.arange(3000) * Ts
    u = np.stack([5 * np.cos(2 * np.pi * 20 * t), 5 * np.sin(2 * np.pi * 20 * t), np.full_like(t, 26.0)], axis=1)
    _x, y = simulate(k, t, u, np.array([0.0, 0.0, 4.0, 40.0, 0.3]), np.array([0.1, 0.1, 0.05]))
    cfg = EKFConfig(Q=[1, 1, 1, 200, 5], R=np.eye(3), P0=np.eye(5), x0=[0, 0, 4, 35, 0.0], Ts=Ts, method="rk4")
    a = run_ekf(k, t, u, y, cfg, implementation="unrolled")
    b = run_ekf(k, t, u, y, cfg, implementation="loop")
    _assert_close(a.x_hat, b.x_hat, 1e-10, "x_hat")
    _assert_close(a.P_diag, b.P_diag, 1e-10, "diag P")
    np.testing.assert_allclose(a.nis, b.nis, rtol=1e-8, atol=1e-14)


@pytest.mark.parametrize("parallel", [True, False])
def test_batch_equals_a_loop_of_single_runs(parallel: bool) -> None:
    k, t, u, _x, y = im_recording(2000)
    cfg = EKFConfig(Q=IM_Q, R=100 * np.eye(3), P0=0.1 * np.eye(6), x0=IM_X0, Ts=5e-5, method="rk4")
    B = 5
    rng = np.random.default_rng(5)
    x0s = IM_X0 + rng.normal(size=(B, 6)) * [1, 1, 0.01, 0.01, 10, 1]
    Qs = np.stack([IM_Q * s for s in (1, 2, 0.5, 1, 3)])
    params = np.tile(k.params, (B, 1)) * rng.uniform(0.9, 1.1, size=(B, len(k.params)))
    ys = y[None] + rng.normal(size=(B, *y.shape))
    res = run_ekf_batch(k, t, u, ys, cfg, x0=x0s, Q=Qs, params=params, parallel=parallel)
    assert res.x_hat.shape == (B, 2000, 6) and res.P_diag.shape == (B, 2000, 6)
    assert np.all(res.diverged_at == -1)
    for b in range(B):
        one = EKFConfig(Q=Qs[b], R=cfg.R, P0=cfg.P0, x0=x0s[b], Ts=cfg.Ts, method="rk4")
        single = run_ekf(k, t, u, ys[b], one, params=params[b])
        np.testing.assert_array_equal(res.x_hat[b], single.x_hat)
        np.testing.assert_array_equal(res.P_diag[b], single.P_diag)
        np.testing.assert_array_equal(res.nis[b], single.nis)
    assert not np.allclose(res.x_hat[0], res.x_hat[1])  # the filters do differ
    # storing every 10th sample gives those samples
    sparse = run_ekf_batch(k, t, u, ys, cfg, x0=x0s, Q=Qs, params=params, parallel=parallel, every=10)
    np.testing.assert_array_equal(sparse.x_hat, res.x_hat[:, ::10])
    np.testing.assert_array_equal(sparse.nis, res.nis[:, ::10])
    np.testing.assert_array_equal(sparse.t, t[::10])


def test_continuous_q_is_discrete_q_times_ts() -> None:
    k, t, u, _x, y = pm_dc_recording(3000)
    Qc = np.diag([100.0, 1e4, 10.0])
    common: dict[str, Any] = {"R": [0.05**2], "P0": [1.0, 1e4, 1.0], "x0": [0.0, 50.0, 0.0], "Ts": 1e-4}
    cont = run_ekf(k, t, u, y, EKFConfig(Q=Qc, q_kind="continuous", **common))
    disc = run_ekf(k, t, u, y, EKFConfig(Q=Qc * 1e-4, q_kind="discrete", **common))
    np.testing.assert_array_equal(cont.x_hat, disc.x_hat)
    np.testing.assert_array_equal(cont.P_diag, disc.P_diag)
    other = run_ekf(k, t, u, y, EKFConfig(Q=Qc, q_kind="discrete", **common))
    assert not np.allclose(other.P_diag, cont.P_diag)


def test_divergence_names_the_step_and_the_time() -> None:
    k, t, u, _x, y = pm_dc_recording(500)
    cfg = EKFConfig(Q=[1e-2, 1.0, 1e-3], R=[0.05**2], P0=[1.0, 1e4, 1.0], x0=[0.0, 50.0, 0.0], Ts=1e-4)
    bad = u.copy()
    bad[300] = 1e308  # di/dt overflows: the prediction at step 301 (from u[300]) is infinite
    with pytest.raises(EstimationError, match=r"EKF 'ekf' diverged at step 301 \(t = 0\.0301 s\): the state"):
        run_ekf(k, t, bad, y, cfg)
    with pytest.raises(EstimationError, match=r"filter 1 of 2, diverged at step 301 \(t = 0\.0301 s\)"):
        run_ekf_batch(k, t, np.stack([u, bad]), y, cfg)
    marked = run_ekf_batch(k, t, np.stack([u, bad]), y, cfg, on_divergence="mark")
    assert list(marked.diverged_at) == [-1, 301]
    assert np.all(np.isfinite(marked.x_hat[0])) and np.all(np.isfinite(marked.x_hat[1, :301]))
    assert np.all(np.isnan(marked.x_hat[1, 301:]))


def test_innovation_covariance_failure_is_reported() -> None:
    """d x1/dt = -sqrt(x2): at x2 = 0 the Jacobian is infinite, the covariance too, S not positive definite."""
    model = model_from_toml(
        """
        [model]
        name = "cusp"
        states = ["x1", "x2"]
        [dynamics]
        x1 = "-sqrt(x2)"
        x2 = "0"
        [outputs]
        x1 = "x1"
        """
    )
    t = np.arange(50) * 1e-3
    cfg = EKFConfig(Q=[1e-3, 1e-3], R=[1e-2], P0=[1.0, 1.0], x0=[1.0, 0.0], Ts=1e-3, label="cusp")
    with pytest.raises(EstimationError, match=r"EKF 'cusp' diverged at step 1 \(t = 0\.001 s\): the innovation"):
        run_ekf(model, t, np.zeros((50, 0)), np.ones((50, 1)), cfg)


def test_bad_tuning_matrices_are_named() -> None:
    k = compile_model(get_machine("im"))
    t = np.arange(10) * 5e-5
    u, y = np.zeros((10, 2)), np.zeros((10, 2))
    good: dict[str, Any] = {"Q": IM_Q, "R": np.eye(2), "P0": 0.1 * np.eye(6), "x0": IM_X0, "Ts": 5e-5}
    with pytest.raises(EstimationError, match=r"Q must be 6 x 6 .*got 5 x 5"):
        run_ekf(k, t, u, y, EKFConfig(**{**good, "Q": np.eye(5)}))
    with pytest.raises(EstimationError, match=r"R must be 2 x 2 \(the model has 2 outputs\)"):
        run_ekf(k, t, u, y, EKFConfig(**{**good, "R": np.eye(3)}))
    with pytest.raises(EstimationError, match=r"R is not positive definite \(smallest eigenvalue -1"):
        EKFConfig(**{**good, "R": np.diag([1.0, -1.0])})
    with pytest.raises(EstimationError, match=r"P0 is not symmetric"):
        EKFConfig(**{**good, "P0": np.eye(6) + np.triu(np.ones((6, 6)), 1)})
    with pytest.raises(EstimationError, match=r"Q must be a square matrix"):
        EKFConfig(**{**good, "Q": np.ones((6, 5))})
    with pytest.raises(EstimationError, match=r"x0 has 5 entries, the model has 6 states"):
        run_ekf(k, t, u, y, EKFConfig(**{**good, "x0": IM_X0[:5], "Q": np.eye(5), "P0": np.eye(5)}))
    with pytest.raises(EstimationError, match="q_kind"):
        EKFConfig(**{**good, "q_kind": "per-second"})
    with pytest.raises(EstimationError, match=r"u must have shape \(N, 2\)"):
        run_ekf(k, t, np.zeros((10, 3)), y, EKFConfig(**good))
    with pytest.raises(EstimationError, match=r"Ts = 0\.0001 s apart"):
        run_ekf(k, t, u, y, EKFConfig(**{**good, "Ts": 1e-4}))
    with pytest.raises(EstimationError, match=r"y is NaN or infinite at step 4"):
        y_bad = y.copy()
        y_bad[4, 1] = np.nan
        run_ekf(k, t, u, y_bad, EKFConfig(**good))
    with pytest.raises(EstimationError, match=r"Q\[1\] is not positive definite"):
        run_ekf_batch(k, t, u, y, EKFConfig(**good), Q=np.stack([IM_Q, -IM_Q]))
    with pytest.raises(EstimationError, match="disagree on the number of filters"):
        run_ekf_batch(k, t, u, y, EKFConfig(**good), x0=np.zeros((3, 6)), Q=np.stack([IM_Q, IM_Q]))


def test_estimate_wraps_angle_errors_and_exports_a_frame() -> None:
    k = compile_model(get_machine("wrsm"))
    Ts = 1e-4
    t = np.arange(100) * Ts
    u = np.zeros((100, 3))
    y = np.zeros((100, 3))
    cfg = EKFConfig(Q=[1, 1, 1, 200, 5], R=np.eye(3), P0=np.eye(5), x0=[0, 0, 0, 0, 2 * np.pi - 0.1], Ts=Ts)
    est = run_ekf(k, t, u, y, cfg, implementation="loop")
    assert est.angle == (False, False, False, False, True)
    err = est.error(np.zeros((100, 5)))
    # with no current there is nothing to correct theta with: it stays at 2 pi - 0.1, an error of -0.1 rad
    np.testing.assert_allclose(err[:, 4], -0.1, atol=1e-12)
    frame = est.to_frame()
    assert list(frame.columns) == ["t", *k.state_names, *(f"P_{n}" for n in k.state_names)]
    np.testing.assert_array_equal(frame["P_theta"].to_numpy(), est.P_diag[:, 4])
    np.testing.assert_allclose(wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi / 2])), [np.pi, np.pi, -np.pi / 2])


AWKWARD = """
[model]
name = "awkward_ekf"
states = ["x", "out", "N"]
inputs = ["u", "dt"]
[dynamics]
x = "-p*x + sin(out)*u"
out = "-math*out + x*dt"
N = "-N + x*out"
[outputs]
OK = "x + N"
y = "out"
[parameters]
p = { value = 2.0, constraint = "positive" }
math = 1.5
"""

PENDULUM = """
[model]
name = "pendulum_ekf"
states = ["phi", "w"]
[dynamics]
phi = "w"
w = "-g/l*sin(phi) - d*w"
[outputs]
phi = "phi"
[parameters]
g = 9.81
l = 0.5
d = 0.2
"""


@pytest.mark.parametrize("text", [AWKWARD, PENDULUM], ids=["generator-names", "no-inputs"])
def test_generated_filters_for_user_models(text: str) -> None:
    """Model names that collide with the generators' own (x, u, p, dt, N, math, OK) and a model without
    inputs: both implementations run and agree, and the filter tracks the simulated truth."""
    k = compile_model(model_from_toml(text))
    Ts = 1e-3
    t = np.arange(3000) * Ts
    u = np.stack([np.sin(3 * t), 1 + 0 * t], axis=1)[:, : k.m]
    x, y = simulate(k, t, u, np.linspace(0.8, -0.4, k.n), np.full(k.ny, 1e-2))
    cfg = EKFConfig(Q=np.full(k.n, 1e-6), R=np.full(k.ny, 1e-4), P0=np.ones(k.n), x0=np.zeros(k.n), Ts=Ts, method="rk4")
    a = run_ekf(k, t, u, y, cfg, implementation="unrolled")
    b = run_ekf(k, t, u, y, cfg, implementation="loop")
    _assert_close(a.x_hat, b.x_hat, 1e-10, "x_hat")
    _assert_close(a.P_diag, b.P_diag, 1e-10, "diag P")
    np.testing.assert_allclose(a.nis, b.nis, rtol=1e-8, atol=1e-14)
    err = np.abs(a.x_hat - x)
    assert np.max(err[0]) > 0.3 and np.max(err[-500:]) < 0.02
