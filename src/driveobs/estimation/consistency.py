"""Does the filter fit the data? The normalised innovation squared (NIS) per window, with its chi-square bounds.

For a filter whose model and noise covariances describe the data, the innovation ``nu_k = y_k - h(x_k|k-1)``
is zero-mean, white and of covariance ``S_k = H P_k|k-1 H^T + R``, so that each normalised innovation
squared ``epsilon_k = nu_k^T S_k^-1 nu_k`` (computed inside the EKF's compiled loop from the Cholesky factor
of ``S_k``: :attr:`driveobs.estimation.Estimate.nis`) is chi-square with ``p`` degrees of freedom
(``p`` measured outputs), and the mean of ``N`` of them, ``eps_bar = (1/N) sum epsilon_k``, satisfies
``N eps_bar ~ chi2(p N)`` (Bar-Shalom, Li and Kirubarajan, *Estimation with applications to tracking and
navigation*, section 5.4). The two-sided bounds at ``level`` (default 95 %) of the window mean are::

    lower = chi2.ppf((1 - level) / 2, p N) / N,     upper = chi2.ppf((1 + level) / 2, p N) / N

A window above ``upper`` means innovations larger than ``S`` says: the model (its parameters), ``R`` or ``Q``
does not fit the data; such estimates are not to be trusted. A window below ``lower`` means innovations
smaller than ``S`` says: ``R`` or ``Q`` is larger than the data need (a conservative tuning weight, as the
paper's ``R = 100 I`` for the induction machine); the test is then blind to a model that does not fit.
Windows where the filter is converging from its prior are kept (the bound counts them): they are few.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import gammaincinv

from ..errors import DriveObsError

FloatArray = NDArray[np.float64]

__all__ = [
    "NISSummary",
    "nis_bounds",
    "nis_windows",
    "output_errors",
    "output_fit",
    "output_residuals",
    "residual_statistic",
]


def nis_bounds(p: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided ``level`` bounds of the mean of ``n`` independent chi-square(``p``) values."""
    if not (isinstance(p, int) and p >= 1 and isinstance(n, int) and n >= 1):
        raise DriveObsError(f"NIS bounds: p and n must be positive integers, got p = {p!r}, n = {n!r}")
    if not (0.0 < level < 1.0):
        raise DriveObsError(f"NIS bounds: level must be in (0, 1), got {level!r}")
    dof = p * n
    # chi2.ppf(q, k) = 2 gammaincinv(k/2, q); scipy.special imports in a fraction of scipy.stats's time
    lower = 2.0 * gammaincinv(0.5 * dof, 0.5 * (1.0 - level))
    upper = 2.0 * gammaincinv(0.5 * dof, 0.5 * (1.0 + level))
    return float(lower / n), float(upper / n)


@dataclass(frozen=True, eq=False)
class NISSummary:
    """The NIS of one run, window by window.

    Attributes
    ----------
    t0, t1
        Start and end time of each window, s.
    mean
        Mean NIS of each window (its expectation is ``p``).
    lower, upper
        The chi-square bounds of a window mean at ``level`` (the same for every full window; the last,
        shorter window has its own).
    p
        Degrees of freedom of one NIS value (the number of measured outputs).
    level
        Confidence level of the bounds.
    samples
        Samples per window (the last may have fewer).
    """

    t0: FloatArray
    t1: FloatArray
    mean: FloatArray
    lower: FloatArray
    upper: FloatArray
    p: int
    level: float
    samples: FloatArray

    @property
    def above(self) -> NDArray[np.bool_]:
        """Windows whose innovations are larger than the filter's ``S`` allows."""
        return self.mean > self.upper

    @property
    def below(self) -> NDArray[np.bool_]:
        """Windows whose innovations are smaller than the filter's ``S`` allows (conservative ``R``, ``Q``)."""
        return self.mean < self.lower

    @property
    def expected_outside(self) -> float:
        """Share of windows expected on each side of the bounds by chance, ``(1 - level) / 2``."""
        return 0.5 * (1.0 - self.level)

    def verdict(self, tolerance: float = 0.1) -> str:
        """``"consistent"``, ``"too large"`` (more than ``tolerance`` of the windows above ``upper``: the
        filter does not fit the data) or ``"too small"`` (more than ``tolerance`` below ``lower``)."""
        n = self.mean.size
        if n == 0:
            return "undefined"
        if np.count_nonzero(self.above) > tolerance * n:
            return "too large"
        if np.count_nonzero(self.below) > tolerance * n:
            return "too small"
        return "consistent"

    def spans(self, which: str = "above") -> list[tuple[float, float]]:
        """Merged time spans of the windows ``above`` or ``below`` the bounds."""
        sel = self.above if which == "above" else self.below
        out: list[tuple[float, float]] = []
        for a, b, s in zip(self.t0, self.t1, sel, strict=True):
            if not s:
                continue
            if out and a <= out[-1][1]:
                out[-1] = (out[-1][0], float(b))
            else:
                out.append((float(a), float(b)))
        return out

    def to_json(self, tolerance: float = 0.1) -> dict[str, Any]:
        """For ``summary.json``: the bounds, the share of windows outside them, the spans and the verdict."""
        n = int(self.mean.size)
        full = self.samples == self.samples.max() if n else np.zeros(0, dtype=bool)
        return {
            "statistic": "mean over a window of nu^T S^-1 nu (normalised innovation squared)",
            "dof_per_sample": self.p,
            "expected_mean": float(self.p),
            "level": self.level,
            "window_samples": int(self.samples.max()) if n else 0,
            "window_s": float(np.median(self.t1 - self.t0)) if n else None,
            "bounds": [float(self.lower[full][0]), float(self.upper[full][0])] if n else None,
            "windows": n,
            "windows_above": int(np.count_nonzero(self.above)),
            "windows_below": int(np.count_nonzero(self.below)),
            "expected_outside_each_side": self.expected_outside,
            "mean": float(np.sum(self.mean * self.samples) / np.sum(self.samples)) if n else None,
            "median_window_mean": float(np.median(self.mean)) if n else None,
            "max_window_mean": float(np.max(self.mean)) if n else None,
            "spans_above": [list(s) for s in self.spans("above")],
            "verdict": self.verdict(tolerance),
            "tolerance": tolerance,
        }


def nis_windows(
    t: Any, nis: Any, p: int, *, window: float | None = None, samples: int | None = None, level: float = 0.95
) -> NISSummary:
    """The NIS of a run summarised per window of ``window`` seconds (or ``samples`` samples).

    Parameters
    ----------
    t
        Sample times ``(N,)``, s.
    nis
        The NIS of every sample (``Estimate.nis``).
    p
        Measured outputs per sample (the degrees of freedom of one NIS value).
    window, samples
        Window length in seconds or in samples (one of them; default: 100 windows over the run, at least 10
        samples each).
    level
        Confidence level of the two-sided chi-square bounds.
    """
    tt = np.asarray(t, dtype=float)
    e = np.asarray(nis, dtype=float)
    if tt.ndim != 1 or e.shape != tt.shape or tt.size < 1:
        raise DriveObsError(f"NIS windows: t and nis must be vectors of the same length, got {tt.shape}, {e.shape}")
    if not np.all(np.isfinite(e)):
        raise DriveObsError("NIS windows: the NIS has NaN or infinite values (a diverged filter?)")
    if window is not None and samples is not None:
        raise DriveObsError("NIS windows: give window (s) or samples, not both")
    if window is not None:
        if not (math.isfinite(window) and window > 0):
            raise DriveObsError(f"NIS windows: window must be a positive number of seconds, got {window!r}")
        Ts = float(tt[1] - tt[0]) if tt.size > 1 else window
        n_w = max(1, round(window / Ts))
    elif samples is not None:
        if not (isinstance(samples, int) and samples >= 1):
            raise DriveObsError(f"NIS windows: samples must be a positive integer, got {samples!r}")
        n_w = samples
    else:
        n_w = max(10, tt.size // 100)
    n_w = min(n_w, tt.size)
    starts = np.arange(0, tt.size, n_w)
    ends = np.minimum(starts + n_w, tt.size)
    sums = np.add.reduceat(e, starts)
    counts = (ends - starts).astype(float)
    mean = sums / counts
    lo = np.empty_like(mean)
    hi = np.empty_like(mean)
    for c in np.unique(counts):
        a, b = nis_bounds(int(p), int(c), level)
        lo[counts == c] = a
        hi[counts == c] = b
    return NISSummary(
        t0=tt[starts], t1=tt[ends - 1], mean=mean, lower=lo, upper=hi, p=int(p), level=float(level), samples=counts
    )


def output_residuals(model: Any, x_hat: Any, y: Any, R: Any, params: Any = None) -> FloatArray:
    """``r_k^T R^-1 r_k`` with the posterior residual ``r_k = y_k - h(x_k|k)`` at every sample.

    For a filter that fits the data, ``E[r r^T] = R - H P_k|k H^T``, so the mean of this statistic is at most
    ``p`` whatever ``P`` (and the upper chi-square bound of :func:`nis_bounds` is a conservative limit); unlike
    the NIS it does not depend on the filter's own covariance, which grows without bound (and makes the NIS
    small) when the model does not fit at all. Above the bound, the estimates do not reproduce the
    measurements within ``R``.

    Parameters
    ----------
    model
        The filter's :class:`~driveobs.model.Model` (its outputs ``h``).
    x_hat
        Corrected estimates ``(N, n)``.
    y
        Measurements ``(N, p)``.
    R
        Measurement noise covariance ``(p, p)``.
    params
        Parameter values in the order of ``model.parameters`` (default: the model's).
    """

    m = model.expand_derived()
    X = np.asarray(x_hat, dtype=float)
    Y = np.asarray(y, dtype=float)
    RR = np.asarray(R, dtype=float)
    p = len(m.outputs)
    if X.ndim != 2 or X.shape[1] != m.n or Y.shape != (X.shape[0], p) or RR.shape != (p, p):
        raise DriveObsError(
            f"output residuals: expected x_hat (N, {m.n}), y (N, {p}), R ({p}, {p}); got "
            f"{X.shape}, {Y.shape}, {RR.shape}"
        )
    return residual_statistic(output_errors(m, X, Y, params), RR)


def residual_statistic(errors: Any, R: Any) -> FloatArray:
    """``r_k^T R^-1 r_k`` for residuals ``errors`` ``(N, p)``: one ``p x p`` Cholesky factor inverted once,
    then a matrix product (a solve per call would factor ``R`` against all ``N`` columns)."""
    E = np.asarray(errors, dtype=float)
    L_inv = np.linalg.inv(np.linalg.cholesky(np.asarray(R, dtype=float)))
    z = E @ L_inv.T
    return np.asarray(np.einsum("ij,ij->i", z, z), dtype=float)


def output_errors(model: Any, x_hat: Any, y: Any, params: Any = None) -> FloatArray:
    """``y_k - h(x_k|k)`` ``(N, p)``: how far the estimates' outputs are from the measurements."""
    import sympy as sp

    m = model.expand_derived()
    X = np.asarray(x_hat, dtype=float)
    Y = np.asarray(y, dtype=float)
    values = m.parameter_array() if params is None else np.asarray(params, dtype=float)
    fn = sp.lambdify([*m.x, *(q.symbol for q in m.parameters)], list(m.h), modules="numpy", cse=True)
    with np.errstate(all="ignore"):
        H = fn(*X.T, *values)
    hx = np.stack([np.broadcast_to(np.asarray(c, dtype=float), (X.shape[0],)) for c in H], axis=1)
    return np.asarray(Y - hx, dtype=float)


def output_fit(
    t: Any, errors: Any, y: Any, *, window: float, level: float = 0.5, tolerance: float = 0.1
) -> dict[str, Any]:
    """Whether the estimates reproduce the measurements, whatever ``R`` and ``P`` say.

    Per window and output, the RMS of ``y - h(x_hat)`` relative to the output's RMS over the run; the fit
    fails (``"does not reproduce"``) when some output's relative error exceeds ``level`` in more than
    ``tolerance`` of the windows. A filter whose ``R`` is a large tuning weight (the paper's ``R = 1e10 I``)
    is blind to the NIS test; this one still sees a model whose parameters do not fit (it follows its own
    prediction away from the measured currents)."""
    tt = np.asarray(t, dtype=float)
    E = np.asarray(errors, dtype=float)
    Y = np.asarray(y, dtype=float)
    Ts = float(tt[1] - tt[0]) if tt.size > 1 else window
    n_w = min(max(1, round(window / Ts)), tt.size)
    starts = np.arange(0, tt.size, n_w)
    counts = np.minimum(starts + n_w, tt.size) - starts
    scale = np.sqrt(np.mean(Y * Y, axis=0))
    with np.errstate(all="ignore"):
        rms = np.sqrt(np.add.reduceat(E * E, starts, axis=0) / counts[:, None])
        rel = np.where(scale > 0, rms / scale, np.nan)
    worst = np.nanmax(rel, axis=1) if rel.size else np.zeros(0)
    bad = worst > level
    return {
        "statistic": "RMS of y - h(x_hat) per window, relative to the RMS of y over the run (worst output)",
        "level": level,
        "windows": int(worst.size),
        "windows_above": int(np.count_nonzero(bad)),
        "median": float(np.nanmedian(worst)) if worst.size else None,
        "max": float(np.nanmax(worst)) if worst.size else None,
        "verdict": "does not reproduce" if np.count_nonzero(bad) > tolerance * worst.size else "reproduces",
    }
