"""Benchmark: our generated EKF against filterpy's ``ExtendedKalmanFilter`` on the same recordings.

Machines: the paper's 6-state induction machine (stator currents measured, eq. ``ss_im``) and the 5-state
wound-rotor synchronous machine (eq. ``ss_sm``), both with appendix parameters, simulated by the kernels'
RK4 step with sinusoidal stator voltages and measurement noise. filterpy is driven exactly as in the tests
(our Euler step for the prediction, our Jacobians for F and H), on fewer steps since it is slow.
Times exclude the one-time compilation (a warm-up call first); each figure is the best of a few runs.

Reported: steps per second for both filters and their ratio (target: at least 100), the ratio of ours to
the floating-point floor of about 26 M steps/s named in DESIGN.md, the RK4 variant, and the batch mode's
filter-steps per second with 1000 filters (threads and one after the other).

Run: ``python benchmarks/bench_ekf.py`` (prints JSON).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from driveobs.estimation import EKFConfig, run_ekf, run_ekf_batch
from driveobs.kernels import Kernels, compile_model
from driveobs.machines import get_machine

#: floating-point floor of one 6-state IM EKF step on this class of machine (DESIGN.md)
FLOOR_STEPS_PER_S = 26e6


def _best(fn: Callable[[], Any], repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _simulate(k: Kernels, t: np.ndarray, u: np.ndarray, x0: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Noisy outputs of the model simulated by its RK4 step with the inputs held over each sample."""
    dt = float(t[1] - t[0])
    x = x0.astype(float)
    y = np.empty((t.shape[0], k.ny))
    for i in range(t.shape[0]):
        if i:
            x = k.step_rk4(x, u[i - 1], k.params, dt)
        y[i] = k.h(x, k.params)
    return y + np.random.default_rng(0).normal(size=y.shape) * noise


def im_case(n_steps: int) -> tuple[Kernels, np.ndarray, np.ndarray, np.ndarray, EKFConfig]:
    """The IM at 5 Hz, 2 V, T_r = 2 N m, sampled at 5e-5 s; the paper's Q, R = 100 I_2, P0 = 0.1 I_6."""
    k = compile_model(get_machine("im"))
    Ts = 5e-5
    t = np.arange(n_steps) * Ts
    u = 2.0 * np.stack([np.cos(2 * np.pi * 5 * t), np.sin(2 * np.pi * 5 * t)], axis=1)
    y = _simulate(k, t, u, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0]), np.array([1.0, 1.0]))
    cfg = EKFConfig(
        Q=np.diag([100.0, 100.0, 0.1, 0.1, 1e5, 1e4]),
        R=100 * np.eye(2),
        P0=0.1 * np.eye(6),
        x0=[0.0, 0.0, -0.02, -0.02, 50.0, 5.0],
        Ts=Ts,
        label="im",
    )
    return k, t, u, y, cfg


def wrsm_case(n_steps: int) -> tuple[Kernels, np.ndarray, np.ndarray, np.ndarray, EKFConfig]:
    """The WRSM at 100 rad/s with 5 V stator voltages and 26 V on the field, sampled at 1e-4 s; the
    paper's Q = diag(1, 1, 1, 200, 5) and R = I_3."""
    k = compile_model(get_machine("wrsm"))
    Ts = 1e-4
    t = np.arange(n_steps) * Ts
    w = 100.0
    u = np.stack([5 * np.cos(w * t), 5 * np.sin(w * t), np.full_like(t, 26.0)], axis=1)
    y = _simulate(k, t, u, np.array([0.0, 0.0, 4.0, w, 0.0]), np.array([0.1, 0.1, 0.05]))
    cfg = EKFConfig(Q=[1.0, 1.0, 1.0, 200.0, 5.0], R=np.eye(3), P0=np.eye(5), x0=[0, 0, 4, w, 1.0], Ts=Ts, label="wrsm")
    return k, t, u, y, cfg


class _FilterpyEKF(ExtendedKalmanFilter):  # type: ignore[misc]
    """filterpy's EKF predicting with our Euler step (the reference of tests/test_ekf.py)."""

    def __init__(self, k: Kernels, cfg: EKFConfig) -> None:
        super().__init__(dim_x=k.n, dim_z=k.ny, dim_u=k.m)
        self.k, self.Ts = k, cfg.Ts
        self.x = cfg.x0.reshape(-1, 1).copy()
        self.P, self.Q, self.R = cfg.P0.copy(), cfg.Q_discrete.copy(), cfg.R.copy()

    def predict_x(self, u: Any = 0) -> None:
        self.x = self.k.step_euler(self.x[:, 0].copy(), u, self.k.params, self.Ts).reshape(-1, 1)


def filterpy_run(k: Kernels, u: np.ndarray, y: np.ndarray, cfg: EKFConfig) -> np.ndarray:
    """filterpy's EKF with our Euler step and our Jacobians for F and H."""
    p, Ts = k.params, cfg.Ts
    ekf = _FilterpyEKF(k, cfg)

    def jac_h(x: np.ndarray) -> np.ndarray:
        return np.asarray(k.dhdx(x[:, 0].copy(), p))

    def h(x: np.ndarray) -> np.ndarray:
        return np.asarray(k.h(x[:, 0].copy(), p)).reshape(-1, 1)

    out = np.empty((y.shape[0], k.n))
    for i in range(y.shape[0]):
        if i:
            ekf.F = k.jac_euler(ekf.x[:, 0].copy(), u[i - 1], p, Ts)
            ekf.predict(u[i - 1])
        ekf.update(y[i].reshape(-1, 1), HJacobian=jac_h, Hx=h)
        out[i] = ekf.x[:, 0]
    return out


def _machine(
    case: Callable[[int], tuple[Kernels, np.ndarray, np.ndarray, np.ndarray, EKFConfig]], n_ours: int, n_ref: int
) -> dict[str, Any]:
    k, t, u, y, cfg = case(n_ours)
    rk4 = EKFConfig(Q=cfg.Q, R=cfg.R, P0=cfg.P0, x0=cfg.x0, Ts=cfg.Ts, method="rk4", label=cfg.label)
    run_ekf(k, t[:100], u[:100], y[:100], cfg)  # warm-up: compile or load from the cache
    run_ekf(k, t[:100], u[:100], y[:100], rk4)
    ours = n_ours / _best(lambda: run_ekf(k, t, u, y, cfg))
    ours_rk4 = n_ours / _best(lambda: run_ekf(k, t, u, y, rk4))
    filterpy_run(k, u[:50], y[:50], cfg)
    ref = n_ref / _best(lambda: filterpy_run(k, u[:n_ref], y[:n_ref], cfg), repeat=2)
    # the two filters compute the same thing (over a short horizon: the IM without speed measurement at low
    # speed is so sensitive that rounding differences grow to order one after some thousand steps)
    a = run_ekf(k, t[:500], u[:500], y[:500], cfg).x_hat
    b = filterpy_run(k, u[:500], y[:500], cfg)
    dev = float(np.max(np.abs(a - b) / np.max(np.abs(b), axis=0)))
    return {
        "states": k.n,
        "outputs": k.ny,
        "ours_euler_steps_per_s": ours,
        "ours_rk4_steps_per_s": ours_rk4,
        "filterpy_steps_per_s": ref,
        "ratio_to_filterpy": ours / ref,
        "ratio_to_floor": ours / FLOOR_STEPS_PER_S,
        "ours_simulated_s_per_wall_s": ours * cfg.Ts,
        "steps_ours": n_ours,
        "steps_filterpy": n_ref,
        "max_relative_deviation_from_filterpy_500_steps": dev,
    }


def _batch(n_filters: int, n_steps: int) -> dict[str, Any]:
    k, t, u, y, cfg = im_case(n_steps)
    rng = np.random.default_rng(1)
    x0s = cfg.x0 + rng.normal(size=(n_filters, k.n)) * np.array([1.0, 1.0, 0.01, 0.01, 10.0, 1.0])
    out: dict[str, Any] = {"filters": n_filters, "steps": n_steps, "threads": os.cpu_count()}
    for parallel in (True, False):
        run_ekf_batch(k, t[:10], u[:10], y[:10], cfg, x0=x0s[:2], parallel=parallel)

        def batch(parallel: bool = parallel) -> None:
            run_ekf_batch(k, t, u, y, cfg, x0=x0s, every=10, parallel=parallel)

        wall = _best(batch, repeat=2)
        out["parallel_filter_steps_per_s" if parallel else "serial_filter_steps_per_s"] = n_filters * n_steps / wall
    return out


def run(n_ours: int = 200_000, n_ref: int = 20_000, n_batch_steps: int = 5_000) -> dict[str, Any]:
    """Measure and return the figures (see the module docstring)."""
    return {
        "floor_steps_per_s": FLOOR_STEPS_PER_S,
        "im": _machine(im_case, n_ours, n_ref),
        "wrsm": _machine(wrsm_case, n_ours, n_ref),
        "batch_im_1000": _batch(1000, n_batch_steps),
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
