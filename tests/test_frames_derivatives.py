"""Time derivatives across the Park rotation (driveobs.frames.park_derivative and its inverse)."""

from __future__ import annotations

import numpy as np

from driveobs.frames import inverse_park, inverse_park_derivative, park, park_derivative


def test_park_derivative_is_the_derivative_of_the_rotated_signal() -> None:
    """Along ``x_ab(t)`` and ``theta(t)`` (speed varying), the rotor-frame derivative equals the central
    difference of ``park(x_ab(t), theta(t))``, at random instants."""
    rng = np.random.default_rng(20261212)
    a = rng.normal(size=4)
    w0, w1 = rng.normal(scale=200.0, size=2)

    def x_ab(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return a[0] * np.sin(37.0 * t) + a[1] * t, a[2] * np.cos(53.0 * t) + a[3] * t * t

    def dx_ab(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return 37.0 * a[0] * np.cos(37.0 * t) + a[1], -53.0 * a[2] * np.sin(53.0 * t) + 2.0 * a[3] * t

    def theta(t: np.ndarray) -> np.ndarray:
        return 0.3 + w0 * t + 0.5 * w1 * t * t

    t = rng.uniform(0.0, 0.1, size=50)
    h = 1e-6
    d_p, q_p = park(*x_ab(t + h), theta(t + h))
    d_m, q_m = park(*x_ab(t - h), theta(t - h))
    x_d, x_q = park(*x_ab(t), theta(t))
    dd, dq = park_derivative(*dx_ab(t), x_d, x_q, theta(t), w0 + w1 * t)
    scale = 1.0 + np.abs(w0) + np.abs(w1)
    assert np.allclose(dd, (d_p - d_m) / (2 * h), atol=1e-5 * scale)
    assert np.allclose(dq, (q_p - q_m) / (2 * h), atol=1e-5 * scale)
    # and the stationary-frame derivative comes back from the rotor-frame one
    da, db = inverse_park_derivative(dd, dq, x_d, x_q, theta(t), w0 + w1 * t)
    assert np.allclose(np.stack([da, db]), np.stack(dx_ab(t)), rtol=1e-12, atol=1e-9)


def test_inverse_park_derivative_inverts_at_random_points() -> None:
    rng = np.random.default_rng(7)
    d, q, dd, dq = rng.normal(size=(4, 100))
    th = rng.uniform(-10.0, 10.0, size=100)
    w = rng.normal(scale=300.0, size=100)
    x_a, x_b = inverse_park(d, q, th)
    da, db = inverse_park_derivative(dd, dq, d, q, th, w)
    dd2, dq2 = park_derivative(da, db, *park(x_a, x_b, th), th, w)
    assert np.allclose(dd2, dd, atol=1e-9) and np.allclose(dq2, dq, atol=1e-9)
    # a rotor-frame constant seen from the stationary frame turns at omega: d/dt x_ab = omega J_2 x_ab
    da0, db0 = inverse_park_derivative(0.0, 0.0, d, q, th, w)
    assert np.allclose(da0, -w * x_b) and np.allclose(db0, w * x_a)
