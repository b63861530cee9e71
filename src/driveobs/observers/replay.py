"""Run an observer step over a recorded sequence of measurements and inputs (open loop).

This is how an observer is tested on a simulated recording before it closes a loop: the same compiled
``step(mem, par, Ts, y, u_prev)`` (:mod:`.base`) that the closed loop calls once per control sample is called
here once per row of ``Y``, with the previous row of ``U`` as ``u_prev`` (zero-order hold: ``U[k]`` is
applied over ``[t_k, t_k+1)``).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from .base import ObserverError, ObserverStep, sample_time

__all__ = ["replay"]

FloatArray = NDArray[np.float64]


@njit(cache=False, error_model="numpy")
def _replay(step, mem, par, Ts, Y, U, out):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    n_out = out.shape[1]
    u_prev = U[0].copy()
    for k in range(Y.shape[0]):
        if k > 0:
            u_prev[:] = U[k - 1]
        step(mem, par, Ts, Y[k], u_prev)
        for j in range(n_out):
            out[k, j] = mem[j]


def replay(observer: ObserverStep, Y: ArrayLike, U: ArrayLike, Ts: float) -> dict[str, FloatArray]:
    """The observer's exposed estimates at every sample of a recording.

    Parameters
    ----------
    observer
        The compiled observer (:class:`~.base.ObserverStep`).
    Y
        Measurements, shape ``(N, ny)``, in the order of ``observer.measurements`` (the observer model's
        outputs).
    U
        Inputs, shape ``(N, nu)``, in the order of ``observer.inputs``; row ``k`` is held over sample ``k``.
    Ts
        Sample time, s.

    Returns
    -------
    dict
        ``observer.outputs`` name -> array of length ``N`` (the estimate after the correction with ``Y[k]``).

    Raises
    ------
    ObserverError
        If the arrays are not 2-D, finite and of the same length, or ``Ts`` is not positive.
    """
    y = np.ascontiguousarray(Y, dtype=np.float64)
    u = np.ascontiguousarray(U, dtype=np.float64)
    if y.ndim != 2 or u.ndim != 2 or y.shape[0] != u.shape[0] or y.shape[0] == 0:
        raise ObserverError(
            f"replay of {observer.name!r}: Y and U must be 2-D arrays with the same number of rows, "
            f"got {y.shape} and {u.shape}"
        )
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
        raise ObserverError(f"replay of {observer.name!r}: Y and U must be finite")
    ts = sample_time(Ts, f"replay of {observer.name!r}")
    out = np.empty((y.shape[0], len(observer.outputs)))
    mem = observer.mem0.copy()
    _replay(observer.step, mem, observer.par, ts, y, u, out)
    return {name: out[:, j].copy() for j, name in enumerate(observer.outputs)}
