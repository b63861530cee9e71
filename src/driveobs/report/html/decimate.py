"""Min/max decimation of a signal for the browser: the extremes of every bucket survive.

A 10 M-sample recording cannot go into a web page sample by sample. The samples are cut into ``buckets``
runs of consecutive samples, and of each run the sample with the smallest and the one with the largest
value are kept, in time order: every peak, every step and every spike of the original is on the plot at
its own time, and a zoom shows the envelope of what is between. A NaN in a run is kept (it shows as a gap)
rather than dropped.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: buckets per trace by default: up to twice as many points, more than a screen's width of pixels
DEFAULT_BUCKETS = 2000


def minmax_indices(y: npt.ArrayLike, buckets: int = DEFAULT_BUCKETS) -> npt.NDArray[np.intp]:
    """Indices of the samples that the decimation keeps, sorted.

    Parameters
    ----------
    y
        The signal, one-dimensional.
    buckets
        Number of runs of consecutive samples; at most ``2 * buckets`` indices are returned. A signal of at
        most ``2 * buckets`` samples is kept whole.

    Returns
    -------
    numpy.ndarray
        Increasing indices into ``y``, including the first and the last sample and, for every run, the
        index of its minimum and of its maximum (of its first NaN if it has one).
    """
    values = np.asarray(y, dtype=np.float64)
    if values.ndim != 1:
        raise ValueError(f"decimation needs a one-dimensional signal, got shape {values.shape}")
    if buckets < 1:
        raise ValueError(f"decimation needs at least one bucket, got {buckets}")
    n = values.size
    if n <= 2 * buckets:
        return np.arange(n, dtype=np.intp)
    size = -(-n // buckets)  # ceil: runs of equal length, the last one shorter
    full = n // size
    body = values[: full * size].reshape(full, size)
    starts = np.arange(full, dtype=np.intp) * size
    picks = [starts + np.argmin(body, axis=1), starts + np.argmax(body, axis=1)]
    if full * size < n:
        rest = values[full * size :]
        picks.append(np.array([full * size + np.argmin(rest), full * size + np.argmax(rest)], dtype=np.intp))
    picks.append(np.array([0, n - 1], dtype=np.intp))
    return np.unique(np.concatenate(picks))


def decimate(t: npt.ArrayLike, y: npt.ArrayLike, buckets: int = DEFAULT_BUCKETS) -> tuple[FloatArray, FloatArray]:
    """``(t, y)`` reduced to the minimum and maximum of each bucket (:func:`minmax_indices`).

    Raises
    ------
    ValueError
        If ``t`` and ``y`` are not one-dimensional arrays of the same length.
    """
    tt = np.asarray(t, dtype=np.float64)
    yy = np.asarray(y, dtype=np.float64)
    if tt.shape != yy.shape:
        raise ValueError(f"time and signal differ in shape: {tt.shape} and {yy.shape}")
    keep = minmax_indices(yy, buckets)
    return tt[keep], yy[keep]
