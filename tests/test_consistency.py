"""The filter's self-check: the normalised innovation squared (NIS) per window and its chi-square bounds.

A filter whose model and R describe the data has window means of NIS inside the bounds (about 95 % of the
windows); one with wrong parameters, or an R far too small, has them above; one with an R far too large, below.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from driveobs.errors import DriveObsError
from driveobs.estimation import EKFConfig, nis_bounds, nis_windows, run_ekf
from driveobs.kernels import Kernels, compile_model
from driveobs.machines import get_machine

NOISE = 0.05  # A, standard deviation of the current measurement


def _pm_dc(
    n_steps: int, params: np.ndarray | None = None, seed: int = 3
) -> tuple[Kernels, np.ndarray, np.ndarray, np.ndarray]:
    """PM-DC machine (true parameters ``params``) on a varying voltage, noisy armature current."""
    k = compile_model(get_machine("pm_dc"))
    p = k.params if params is None else params
    Ts = 1e-4
    t = np.arange(n_steps) * Ts
    u = (24.0 + 12.0 * np.sin(2 * np.pi * 3 * t))[:, None]
    x = np.array([0.0, 0.0, 0.4])
    y = np.empty((n_steps, 1))
    for i in range(n_steps):
        if i:
            x = k.step_rk4(x, u[i - 1], p, Ts)
        y[i] = k.h(x, p)
    y += np.random.default_rng(seed).normal(size=y.shape) * NOISE
    return k, t, u, y


def _cfg(R: float) -> EKFConfig:
    return EKFConfig(Q=[1e-6, 1e-4, 1e-8], R=[R], P0=[1.0, 1e4, 1.0], x0=[0.0, 50.0, 0.0], Ts=1e-4, method="rk4")


def test_bounds_are_the_chi_square_quantiles_of_a_window_mean() -> None:
    lo, hi = nis_bounds(2, 100)
    assert lo == pytest.approx(chi2.ppf(0.025, 200) / 100) and hi == pytest.approx(chi2.ppf(0.975, 200) / 100)
    assert lo < 2 < hi
    # Monte Carlo: means of 100 chi-square(2) draws fall outside the bounds 5 % of the time
    rng = np.random.default_rng(0)
    means = rng.chisquare(2, size=(40_000, 100)).mean(axis=1)
    outside = np.mean((means < lo) | (means > hi))
    assert outside == pytest.approx(0.05, abs=0.005)
    assert np.mean(means > hi) == pytest.approx(0.025, abs=0.004)
    # narrower for longer windows, around the number of degrees of freedom
    lo2, hi2 = nis_bounds(2, 10_000)
    assert lo < lo2 < 2 < hi2 < hi


def test_a_filter_that_fits_the_data_is_consistent() -> None:
    k, t, u, y = _pm_dc(30_000)
    est = run_ekf(k, t, u, y, _cfg(NOISE**2))
    s = nis_windows(t, est.nis, 1, samples=500)
    j = s.to_json()
    assert j["verdict"] == "consistent"
    assert j["mean"] == pytest.approx(1.0, abs=0.05)
    assert j["windows_above"] <= 0.1 * j["windows"] and j["windows_below"] <= 0.1 * j["windows"]
    assert j["bounds"] == pytest.approx(list(nis_bounds(1, 500)))


def test_wrong_parameters_make_the_innovations_too_large() -> None:
    """The data come from a machine with twice the resistance and 1.5 times the emf constant: the filter's
    innovations leave the upper bound (the filter does not fit the data)."""
    base = compile_model(get_machine("pm_dc")).params.copy()
    true = base.copy()
    names = list(get_machine("pm_dc").parameter_names)
    true[names.index("R_a")] *= 2.0
    true[names.index("K_e")] *= 1.5
    k, t, u, y = _pm_dc(30_000, params=true)
    est = run_ekf(k, t, u, y, _cfg(NOISE**2))
    s = nis_windows(t, est.nis, 1, samples=500)
    assert s.verdict() == "too large"
    assert np.mean(s.above) > 0.5
    assert s.to_json()["spans_above"]


@pytest.mark.parametrize(("factor", "verdict"), [(1e-2, "too large"), (1e2, "too small")])
def test_a_wrong_r_is_seen(factor: float, verdict: str) -> None:
    k, t, u, y = _pm_dc(20_000)
    est = run_ekf(k, t, u, y, _cfg(NOISE**2 * factor))
    assert nis_windows(t, est.nis, 1, window=0.05).verdict() == verdict


def test_bad_arguments_are_refused() -> None:
    t = np.arange(10) * 1e-3
    with pytest.raises(DriveObsError, match="same length"):
        nis_windows(t, np.ones(9), 1)
    with pytest.raises(DriveObsError, match="NaN"):
        nis_windows(t, np.full(10, np.nan), 1)
    with pytest.raises(DriveObsError, match="not both"):
        nis_windows(t, np.ones(10), 1, window=1e-3, samples=2)
    with pytest.raises(DriveObsError, match="level"):
        nis_bounds(1, 10, level=1.5)
