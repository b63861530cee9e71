"""Reference-frame transforms: amplitude-invariant Clarke and the paper's Park rotation (numeric, vectorised).

Conventions (``DESIGN.md``):

- Clarke (amplitude-invariant): a balanced three-phase set of amplitude ``A`` maps to an alpha-beta vector of
  length ``A``::

      x_a     = 2/3 (x_1 - x_2/2 - x_3/2)
      x_b     = (x_2 - x_3) / sqrt(3)
      x_0     = (x_1 + x_2 + x_3) / 3

- Park: the paper's rotation ``[x_sa, x_sb] = R(theta) [x_sd, x_sq]`` with
  ``R(theta) = [[cos theta, -sin theta], [sin theta, cos theta]]``, so that
  ``[x_sd, x_sq] = R(theta)^T [x_sa, x_sb]``. ``theta`` is the electrical angle in rad.
- Time derivatives across the rotation (``d theta/dt = omega``, ``J_2 = [[0, -1], [1, 0]]``, so that
  ``dR/dt = omega R J_2``)::

      d/dt x_dq = R(theta)^T d/dt x_ab - omega J_2 x_dq
      d/dt x_ab = R(theta) (d/dt x_dq + omega J_2 x_dq)

Every function accepts scalars or arrays and broadcasts its arguments with NumPy's rules; results are
float64 arrays (0-d for scalar input).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "clarke",
    "inverse_clarke",
    "inverse_park",
    "inverse_park_derivative",
    "park",
    "park_derivative",
    "rotation",
    "wrap_angle",
]

_SQRT3 = math.sqrt(3.0)

FloatArray = NDArray[np.float64]


def _as_float(name: str, value: ArrayLike) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: expected a number or an array of numbers ({exc})") from None
    return arr


def clarke(x_1: ArrayLike, x_2: ArrayLike, x_3: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Amplitude-invariant Clarke transform of phase quantities.

    Parameters
    ----------
    x_1, x_2, x_3
        Phase quantities (e.g. currents in A), broadcastable to a common shape.

    Returns
    -------
    x_a, x_b, x_0
        Alpha and beta components and the zero-sequence component, in the unit of the input.
    """
    a, b, c = _as_float("x_1", x_1), _as_float("x_2", x_2), _as_float("x_3", x_3)
    x_a = (2.0 / 3.0) * (a - 0.5 * b - 0.5 * c)
    x_b = (b - c) / _SQRT3
    x_0 = (a + b + c) / 3.0
    return x_a, x_b, x_0


def inverse_clarke(x_a: ArrayLike, x_b: ArrayLike, x_0: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Inverse of :func:`clarke`: phase quantities from alpha, beta (and zero-sequence) components.

    Parameters
    ----------
    x_a, x_b
        Alpha and beta components.
    x_0
        Zero-sequence component (default 0).

    Returns
    -------
    x_1, x_2, x_3
        Phase quantities.
    """
    a, b, z = _as_float("x_a", x_a), _as_float("x_b", x_b), _as_float("x_0", x_0)
    x_1 = a + z
    x_2 = -0.5 * a + 0.5 * _SQRT3 * b + z
    x_3 = -0.5 * a - 0.5 * _SQRT3 * b + z
    return x_1, x_2, x_3


def rotation(theta: ArrayLike) -> FloatArray:
    """The paper's rotation matrix ``R(theta)``, shape ``theta.shape + (2, 2)``."""
    th = _as_float("theta", theta)
    c, s = np.cos(th), np.sin(th)
    out = np.empty((*th.shape, 2, 2), dtype=np.float64)
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    return out


def park(x_a: ArrayLike, x_b: ArrayLike, theta: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Park transform: rotor-frame components ``[x_d, x_q] = R(theta)^T [x_a, x_b]``.

    Parameters
    ----------
    x_a, x_b
        Stationary-frame components.
    theta
        Electrical angle of the rotor d axis, rad.

    Returns
    -------
    x_d, x_q
        Rotor-frame components.
    """
    a, b, th = _as_float("x_a", x_a), _as_float("x_b", x_b), _as_float("theta", theta)
    c, s = np.cos(th), np.sin(th)
    return c * a + s * b, -s * a + c * b


def inverse_park(x_d: ArrayLike, x_q: ArrayLike, theta: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Inverse Park transform: ``[x_a, x_b] = R(theta) [x_d, x_q]`` (the paper's convention).

    Parameters
    ----------
    x_d, x_q
        Rotor-frame components.
    theta
        Electrical angle of the rotor d axis, rad.

    Returns
    -------
    x_a, x_b
        Stationary-frame components.
    """
    d, q, th = _as_float("x_d", x_d), _as_float("x_q", x_q), _as_float("theta", theta)
    c, s = np.cos(th), np.sin(th)
    return c * d - s * q, s * d + c * q


def park_derivative(
    dx_a: ArrayLike, dx_b: ArrayLike, x_d: ArrayLike, x_q: ArrayLike, theta: ArrayLike, omega: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Rotor-frame derivative ``d/dt [x_d, x_q] = R(theta)^T d/dt [x_a, x_b] - omega J_2 [x_d, x_q]``.

    Parameters
    ----------
    dx_a, dx_b
        Stationary-frame derivatives (unit/s).
    x_d, x_q
        Rotor-frame components at the same instant (``park(x_a, x_b, theta)``).
    theta, omega
        Electrical angle (rad) and its derivative, the electrical speed (rad/s).

    Returns
    -------
    dx_d, dx_q
        Rotor-frame derivatives (``J_2 x_dq = [-x_q, x_d]``).
    """
    a_d, a_q = park(dx_a, dx_b, theta)
    d, q, w = _as_float("x_d", x_d), _as_float("x_q", x_q), _as_float("omega", omega)
    return a_d + w * q, a_q - w * d


def inverse_park_derivative(
    dx_d: ArrayLike, dx_q: ArrayLike, x_d: ArrayLike, x_q: ArrayLike, theta: ArrayLike, omega: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Stationary-frame derivative ``d/dt [x_a, x_b] = R(theta) (d/dt [x_d, x_q] + omega J_2 [x_d, x_q])``
    (the inverse of :func:`park_derivative`).

    Parameters
    ----------
    dx_d, dx_q
        Rotor-frame derivatives (unit/s).
    x_d, x_q
        Rotor-frame components at the same instant.
    theta, omega
        Electrical angle (rad) and electrical speed (rad/s).

    Returns
    -------
    dx_a, dx_b
        Stationary-frame derivatives.
    """
    dd, dq = _as_float("dx_d", dx_d), _as_float("dx_q", dx_q)
    d, q, w = _as_float("x_d", x_d), _as_float("x_q", x_q), _as_float("omega", omega)
    return inverse_park(dd - w * q, dq + w * d, theta)


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Angles wrapped to (-pi, pi] (an estimation error of 2 pi in a position is none)."""
    w = np.mod(np.asarray(a, dtype=float) + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)
