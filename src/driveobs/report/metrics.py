"""Windowed metrics of the paper's simulation studies (section 5): estimation errors and indicator means.

These are the numbers ``driveobs reproduce`` writes into ``summary.json`` and that the tests assert on:

- for each named time window and each estimated state, the RMS and the maximum of the estimation error
  ``x_hat - x`` (angles wrapped to (-pi, pi] first, so that a position error of 2 pi counts as none);
- for each named time window and each observability indicator (the angular velocity ``omega_O`` of the
  observability vector of section 3.4, the IM condition ``d/dt arctan(tau_r omega_e) + omega_s`` of
  eq. ``cond_obsv_im``, ...), its mean and its RMS. An oscillating indicator (the 1 kHz injection makes
  ``omega_O`` oscillate about zero) has a mean near zero although it is "clearly non-zero"; the RMS shows
  it.

A window ``[t0, t1)`` holds the samples with ``t0 <= t < t1`` (up to a round-off tolerance on the
sample grid ``k Ts``); the last window of a run may end at ``t_end`` and then includes the last sample.
All quantities are in SI units, those of the signals.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import MetricsError
from ..frames import wrap_angle

__all__ = [
    "MetricsError",
    "Window",
    "error_metrics",
    "estimation_error",
    "finite_max_abs",
    "finite_rms",
    "indicator_metrics",
    "max_abs",
    "rms",
    "window_mask",
    "wrap_angle",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Window:
    """A named time window ``[t0, t1)`` of a scenario.

    Attributes
    ----------
    name
        E.g. ``"standstill, no injection"``.
    t0, t1
        Start (included) and end (excluded, unless it is the end of the run), s.
    description
        What happens in the window (for the summary).
    """

    name: str
    t0: float
    t1: float
    description: str = ""

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name.strip()):
            raise MetricsError(f"window name must be a non-empty string, got {self.name!r}")
        for label in ("t0", "t1"):
            v = getattr(self, label)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise MetricsError(f"window {self.name!r}: {label} must be a finite number of seconds, got {v!r}")
            object.__setattr__(self, label, float(v))
        if self.t1 <= self.t0:
            raise MetricsError(f"window {self.name!r}: end {self.t1!r} s is not after start {self.t0!r} s")


def window_mask(t: ArrayLike, window: Window) -> NDArray[np.bool_]:
    """The samples of ``t`` inside ``window`` (``t0 <= t < t1``; ``t1`` included when it is the last sample).

    Raises
    ------
    MetricsError
        If no sample falls in the window.
    """
    tt = np.asarray(t, dtype=float)
    scale = max(1.0, abs(window.t0), abs(window.t1))
    dt = float(np.min(np.diff(tt))) if tt.size > 1 else 0.0
    tol = max(1e-12 * scale, 1e-6 * dt)
    mask = (tt >= window.t0 - tol) & (tt < window.t1 - tol)
    if tt.size and abs(tt[-1] - window.t1) <= tol:
        mask[-1] = True
    if not mask.any():
        span = f"[{tt[0]:g}, {tt[-1]:g}] s" if tt.size else "nothing"
        raise MetricsError(f"window {window.name!r} [{window.t0:g}, {window.t1:g}) s holds no sample (data: {span})")
    return mask


def rms(values: ArrayLike) -> float:
    """Root mean square (NaN for no value)."""
    v = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(v * v))) if v.size else math.nan


def max_abs(values: ArrayLike) -> float:
    """Largest absolute value (NaN for no value)."""
    v = np.asarray(values, dtype=float)
    return float(np.max(np.abs(v))) if v.size else math.nan


def finite_rms(values: ArrayLike, mask: NDArray[np.bool_] | None = None) -> float | None:
    """RMS of the finite values (where ``mask``), ``None`` if there is none: an undefined sample (NaN) is
    left out, not counted as zero. One dot product when every value is finite (long recordings)."""
    v = np.asarray(values, dtype=float)
    x = np.ascontiguousarray(v if mask is None else v[mask])
    if not x.size:
        return None
    total = float(np.dot(x, x))
    if math.isfinite(total):
        return math.sqrt(total / x.size)
    x = x[np.isfinite(x)]
    return math.sqrt(float(np.dot(x, x)) / x.size) if x.size else None


def finite_max_abs(values: ArrayLike) -> float | None:
    """Largest absolute finite value, ``None`` if there is none."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.max(np.abs(v))) if v.size else None


def estimation_error(estimate: ArrayLike, true: ArrayLike, *, angle: bool = False) -> FloatArray:
    """``estimate - true``; for an angle wrapped to (-pi, pi].

    Raises
    ------
    MetricsError
        If the shapes differ.
    """
    e = np.asarray(estimate, dtype=float)
    x = np.asarray(true, dtype=float)
    if e.shape != x.shape:
        raise MetricsError(f"estimate has shape {e.shape}, the true signal {x.shape}")
    err = e - x
    return np.asarray(wrap_angle(err), dtype=float) if angle else err


def error_metrics(
    t: ArrayLike,
    estimates: Mapping[str, ArrayLike],
    true: Mapping[str, ArrayLike],
    windows: Iterable[Window],
    *,
    angles: Iterable[str] = (),
) -> dict[str, dict[str, dict[str, float]]]:
    """RMS and maximum of each estimation error in each window.

    Parameters
    ----------
    t
        Sample times, s.
    estimates
        State name -> estimated values at ``t``.
    true
        State name -> true values at ``t`` (every estimated state must be there).
    windows
        The windows.
    angles
        Names of the angle states (errors wrapped to (-pi, pi]).

    Returns
    -------
    dict
        ``{window name: {state: {"rms": ..., "max": ...}}}`` in the states' units.
    """
    wrap = set(angles)
    errors: dict[str, FloatArray] = {}
    for name, est in estimates.items():
        if name not in true:
            raise MetricsError(f"no true signal for the estimated state {name!r} (have: {', '.join(true)})")
        errors[name] = estimation_error(est, true[name], angle=name in wrap)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for w in windows:
        mask = window_mask(t, w)
        out[w.name] = {name: {"rms": rms(err[mask]), "max": max_abs(err[mask])} for name, err in errors.items()}
    return out


def indicator_metrics(
    t: ArrayLike, indicators: Mapping[str, ArrayLike], windows: Iterable[Window]
) -> dict[str, dict[str, dict[str, float]]]:
    """Mean and RMS of each indicator in each window: ``{window name: {indicator: {"mean", "rms"}}}``.

    Non-finite samples (e.g. ``theta_O`` where the observability vector vanishes) are left out; a window
    without any finite sample gives NaN, written as ``null`` in JSON.
    """
    out: dict[str, dict[str, dict[str, float]]] = {}
    for w in windows:
        mask = window_mask(t, w)
        stats: dict[str, dict[str, float]] = {}
        for name, values in indicators.items():
            v = np.asarray(values, dtype=float)[mask]
            v = v[np.isfinite(v)]
            stats[name] = {"mean": float(np.mean(v)) if v.size else math.nan, "rms": rms(v)}
        out[w.name] = stats
    return out
