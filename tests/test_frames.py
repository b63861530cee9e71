"""Clarke and Park transforms: amplitude invariance, inverses, and the paper's rotation convention."""

from __future__ import annotations

import math

import numpy as np
import pytest

from driveobs.frames import clarke, inverse_clarke, inverse_park, park, rotation


def test_clarke_is_amplitude_invariant_on_a_balanced_set() -> None:
    A = 7.5
    wt = np.linspace(0.0, 4.0 * math.pi, 1001)
    phi = 0.3
    a = A * np.cos(wt + phi)
    b = A * np.cos(wt + phi - 2.0 * math.pi / 3.0)
    c = A * np.cos(wt + phi + 2.0 * math.pi / 3.0)
    x_a, x_b, x_0 = clarke(a, b, c)
    np.testing.assert_allclose(np.hypot(x_a, x_b), A, rtol=1e-13)
    # the alpha axis is phase 1; the vector turns forwards at the electrical angle
    np.testing.assert_allclose(x_a, a, atol=1e-12)
    np.testing.assert_allclose(x_b, A * np.sin(wt + phi), atol=1e-12)
    np.testing.assert_allclose(x_0, 0.0, atol=1e-12)


def test_inverse_clarke_undoes_clarke_including_zero_sequence() -> None:
    rng = np.random.default_rng(1)
    a, b, c = rng.normal(size=(3, 50))
    back = inverse_clarke(*clarke(a, b, c))
    np.testing.assert_allclose(np.array(back), np.array([a, b, c]), atol=1e-13)
    x_a, x_b = rng.normal(size=(2, 50))
    fwd = clarke(*inverse_clarke(x_a, x_b))
    np.testing.assert_allclose(fwd[0], x_a, atol=1e-13)
    np.testing.assert_allclose(fwd[1], x_b, atol=1e-13)
    np.testing.assert_allclose(fwd[2], 0.0, atol=1e-13)


def test_park_follows_the_papers_rotation() -> None:
    # [x_a, x_b] = R(theta) [x_d, x_q] with R = [[cos, -sin], [sin, cos]]
    theta = np.linspace(-7.0, 7.0, 301)
    d, q = 2.0, 15.0
    x_a, x_b = inverse_park(d, q, theta)
    np.testing.assert_allclose(x_a, d * np.cos(theta) - q * np.sin(theta), atol=1e-13)
    np.testing.assert_allclose(x_b, d * np.sin(theta) + q * np.cos(theta), atol=1e-13)
    R = rotation(theta)
    assert R.shape == (301, 2, 2)
    np.testing.assert_allclose(R @ np.array([d, q]), np.stack([x_a, x_b], axis=-1), atol=1e-13)
    back_d, back_q = park(x_a, x_b, theta)
    np.testing.assert_allclose(back_d, d, atol=1e-13)
    np.testing.assert_allclose(back_q, q, atol=1e-13)


def test_rotation_is_orthonormal_with_unit_determinant() -> None:
    R = rotation(np.array([0.0, 0.4, 2.0, -3.0]))
    eye = np.einsum("kij,kil->kjl", R, R)
    np.testing.assert_allclose(eye, np.broadcast_to(np.eye(2), eye.shape), atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-15)
    # d axis at theta = pi/2 lies on beta
    x_a, x_b = inverse_park(1.0, 0.0, math.pi / 2)
    assert abs(float(x_a)) < 1e-15 and float(x_b) == pytest.approx(1.0)


def test_a_vector_turning_with_the_rotor_is_constant_in_dq() -> None:
    t = np.linspace(0.0, 0.1, 501)
    w = 314.0
    theta = w * t + 0.2
    i_a, i_b = 10.0 * np.cos(w * t + 1.0), 10.0 * np.sin(w * t + 1.0)
    i_d, i_q = park(i_a, i_b, theta)
    np.testing.assert_allclose(i_d, 10.0 * math.cos(0.8), atol=1e-12)
    np.testing.assert_allclose(i_q, 10.0 * math.sin(0.8), atol=1e-12)


def test_broadcasting_and_scalars() -> None:
    d, _ = park(1.0, 0.0, np.array([0.0, math.pi]))
    np.testing.assert_allclose(d, [1.0, -1.0], atol=1e-15)
    assert np.asarray(park(1.0, 2.0, 0.0)[0]).shape == ()
    with pytest.raises(TypeError, match="theta"):
        park(1.0, 2.0, "north")
