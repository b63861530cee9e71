"""Time spans of a run as ranges of samples, and the error statistics over them in one pass.

The metrics of ``driveobs estimate`` are RMS and largest values of an error (an estimate minus a reference,
angles wrapped) over the study window, its observable part, each unobservable span and the zoom. On a
recording of ten million samples a boolean mask per statistic costs a gather of the whole array each time;
here every set of samples is a list of ranges ``[start, stop)`` of a regular, increasing time vector, and the
sums are taken by one compiled loop over the samples of the ranges, with the difference and the wrap of the
angle taken in the loop (no temporary array). Undefined (NaN) samples are left out, not counted as zeros
(:func:`driveobs.report.metrics.finite_rms` and :func:`~driveobs.report.metrics.finite_max_abs`, the same
numbers).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ...recording import span_slice

__all__ = [
    "SampleRanges",
    "Stats",
    "core_spans",
    "group_stats",
    "observable_ranges",
    "range_stats",
    "spans_in",
    "stats",
    "value_at",
    "vector_group_stats",
]

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.int64]
Span = tuple[float, float]


@dataclass(frozen=True, eq=False)
class SampleRanges:
    """Sets of samples ``[starts[k], stops[k])`` (sorted, not overlapping)."""

    starts: IndexArray
    stops: IndexArray

    @staticmethod
    def of_slices(slices: Sequence[slice]) -> SampleRanges:
        return SampleRanges(
            np.array([s.start for s in slices], dtype=np.int64),
            np.array([s.stop for s in slices], dtype=np.int64),
        )

    @staticmethod
    def of_spans(t: FloatArray, spans: Sequence[Span]) -> SampleRanges:
        """The samples with ``a <= t <= b`` of each span ``(a, b)`` (:func:`driveobs.recording.span_slice`)."""
        return SampleRanges.of_slices([span_slice(t, a, b) for a, b in spans])

    @staticmethod
    def of_mask(mask: NDArray[np.bool_]) -> SampleRanges:
        """The runs of ``True`` of ``mask``."""
        edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
        return SampleRanges(
            np.flatnonzero(edges == 1).astype(np.int64),
            np.flatnonzero(edges == -1).astype(np.int64),
        )

    @property
    def samples(self) -> int:
        return int(np.sum(self.stops - self.starts))


@dataclass(frozen=True)
class Stats:
    """RMS and largest absolute value of the finite samples (``None`` where there is none), and how many."""

    rms: float | None
    max: float | None
    count: int


@njit(cache=True, error_model="numpy")
def _range_sums(
    a: FloatArray,
    b: FloatArray,
    diff: bool,
    wrap: bool,
    starts: IndexArray,
    stops: IndexArray,
) -> tuple[FloatArray, IndexArray, FloatArray]:  # pragma: no cover - compiled
    """Per range: the sum of squares, the count and the largest magnitude of the finite values of
    ``a - b`` (``a`` alone unless ``diff``), wrapped to (-pi, pi] when ``wrap``."""
    k = starts.shape[0]
    sumsq = np.zeros(k)
    count = np.zeros(k, dtype=np.int64)
    peak = np.zeros(k)
    two_pi = 2.0 * math.pi
    for r in range(k):
        s, c, m = 0.0, 0, 0.0
        for i in range(starts[r], stops[r]):
            v = a[i] - b[i] if diff else a[i]
            if wrap:
                v = (v + math.pi) % two_pi - math.pi
                if v == -math.pi:
                    v = math.pi
            if math.isfinite(v):
                s += v * v
                c += 1
                av = abs(v)
                m = max(m, av)
        sumsq[r], count[r], peak[r] = s, c, m
    return sumsq, count, peak


@njit(cache=True, error_model="numpy")
def _vector_sums(
    a1: FloatArray,
    a2: FloatArray,
    b1: FloatArray,
    b2: FloatArray,
    of_difference: bool,
    starts: IndexArray,
    stops: IndexArray,
) -> tuple[FloatArray, IndexArray, FloatArray]:  # pragma: no cover - compiled
    """:func:`_range_sums` of ``|a - b|`` (``of_difference``) or ``|a| - |b|`` for the 2-vectors ``a = (a1, a2)``,
    ``b = (b1, b2)``."""
    k = starts.shape[0]
    sumsq = np.zeros(k)
    count = np.zeros(k, dtype=np.int64)
    peak = np.zeros(k)
    for r in range(k):
        s, c, m = 0.0, 0, 0.0
        for i in range(starts[r], stops[r]):
            if of_difference:
                v = math.hypot(a1[i] - b1[i], a2[i] - b2[i])
            else:
                v = math.hypot(a1[i], a2[i]) - math.hypot(b1[i], b2[i])
            if math.isfinite(v):
                s += v * v
                c += 1
                if abs(v) > m:
                    m = abs(v)
        sumsq[r], count[r], peak[r] = s, c, m
    return sumsq, count, peak


def _sums(
    a: FloatArray, ranges: SampleRanges, b: FloatArray | None, wrap: bool
) -> tuple[FloatArray, IndexArray, FloatArray]:
    x = np.asarray(a, dtype=np.float64)
    y = x if b is None else np.asarray(b, dtype=np.float64)
    if y.shape != x.shape:
        raise ValueError(f"the two signals differ in length: {x.shape} and {y.shape}")
    return _range_sums(x, y, b is not None, wrap, ranges.starts, ranges.stops)  # type: ignore[no-any-return]


def _stats(sumsq: float, count: int, peak: float) -> Stats:
    if count == 0:
        return Stats(None, None, 0)
    return Stats(math.sqrt(sumsq / count), peak, count)


def stats(
    a: FloatArray,
    ranges: SampleRanges,
    b: FloatArray | None = None,
    *,
    wrap: bool = False,
) -> Stats:
    """The statistics of ``a - b`` (``a`` when ``b`` is ``None``; wrapped when ``wrap``) over all ``ranges``."""
    sumsq, count, peak = _sums(a, ranges, b, wrap)
    return _stats(float(sumsq.sum()), int(count.sum()), float(peak.max()) if peak.size else 0.0)


def range_stats(
    a: FloatArray,
    ranges: SampleRanges,
    b: FloatArray | None = None,
    *,
    wrap: bool = False,
) -> list[Stats]:
    """The statistics of ``a - b`` over each range, in order."""
    sumsq, count, peak = _sums(a, ranges, b, wrap)
    return [_stats(float(s), int(c), float(m)) for s, c, m in zip(sumsq, count, peak, strict=True)]


def _joined(groups: Sequence[SampleRanges]) -> SampleRanges:
    return SampleRanges(
        np.concatenate([g.starts for g in groups]).astype(np.int64),
        np.concatenate([g.stops for g in groups]).astype(np.int64),
    )


def group_stats(
    a: FloatArray, groups: Sequence[SampleRanges], b: FloatArray | None = None, *, wrap: bool = False
) -> list[tuple[Stats, list[Stats]]]:
    """For each group of ranges, the statistics of ``a - b`` over the whole group and over each of its ranges:
    one pass over the samples of every group."""
    return _grouped(groups, *_sums(a, _joined(groups), b, wrap))


def vector_group_stats(
    a: tuple[FloatArray, FloatArray],
    b: tuple[FloatArray, FloatArray],
    groups: Sequence[SampleRanges],
    *,
    of_difference: bool,
) -> list[tuple[Stats, list[Stats]]]:
    """:func:`group_stats` of ``|a - b|`` (``of_difference``: the magnitude of the vectors' difference) or of
    ``|a| - |b|`` (the difference of their magnitudes) for 2-vectors given by their components."""
    arrays = [np.asarray(x, dtype=np.float64) for x in (*a, *b)]
    if len({x.shape for x in arrays}) != 1:
        raise ValueError("the vectors' components differ in length")
    a1, a2, b1, b2 = arrays
    joined = _joined(groups)
    return _grouped(groups, *_vector_sums(a1, a2, b1, b2, of_difference, joined.starts, joined.stops))


def _grouped(
    groups: Sequence[SampleRanges], sumsq: FloatArray, count: IndexArray, peak: FloatArray
) -> list[tuple[Stats, list[Stats]]]:
    out = []
    k = 0
    for g in groups:
        sl = slice(k, k + g.starts.size)
        k = sl.stop
        whole = _stats(float(sumsq[sl].sum()), int(count[sl].sum()), float(peak[sl].max()) if g.starts.size else 0.0)
        per = [_stats(float(x), int(c), float(m)) for x, c, m in zip(sumsq[sl], count[sl], peak[sl], strict=True)]
        out.append((whole, per))
    return out


def observable_ranges(t: FloatArray, spans: Sequence[Span], settle: float, window: Span) -> SampleRanges:
    """Samples in ``window``, out of every span, at least ``settle`` after the start and after every span."""
    mask = np.zeros(t.shape, dtype=bool)
    mask[span_slice(t, max(window[0], float(t[0]) + settle), window[1])] = True
    for a, b in spans:
        mask[span_slice(t, a, b + settle)] = False
    return SampleRanges.of_mask(mask)


@njit(cache=True, error_model="numpy")
def _centred_mean(q: FloatArray, size: int) -> FloatArray:  # pragma: no cover - compiled
    """The mean of the finite samples of ``q`` over a centred window of ``size`` (odd) samples, the edge
    samples repeated beyond the ends (``scipy.ndimage.uniform_filter1d``, mode ``"nearest"``); NaN where no
    sample of the window is finite."""
    n = q.shape[0]
    h = size // 2
    out = np.empty(n)
    total, count = 0.0, 0
    for j in range(-h, h + 1):  # the window of sample 0
        v = q[min(max(j, 0), n - 1)]
        if math.isfinite(v):
            total += v
            count += 1
    for i in range(n):
        out[i] = total / count if count > 0 else math.nan
        new, old = q[min(i + h + 1, n - 1)], q[max(i - h, 0)]
        if math.isfinite(new):
            total += new
            count += 1
        if math.isfinite(old):
            total -= old
            count -= 1
        if count == 0:
            total = 0.0  # no drift carried over a span without a finite sample
    return out


def core_spans(
    t: FloatArray,
    q: FloatArray,
    *,
    level: float,
    smoothing: float,
    min_duration: float,
    window: Span,
) -> list[Span]:
    """Spans where ``|q|`` averaged over ``smoothing`` s is below ``level``, at least ``min_duration`` long,
    within ``window`` (the cores of :class:`~driveobs.studies.estimate.config.AnalysisSpec`)."""
    Ts = float(t[1] - t[0])
    size = 2 * max(0, round(smoothing / Ts / 2)) + 1
    mean = _centred_mean(np.ascontiguousarray(q, dtype=np.float64), size)
    sel = span_slice(t, window[0], window[1])
    below = np.zeros(t.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        below[sel] = np.abs(mean[sel]) < level
    runs = SampleRanges.of_mask(below)
    return [
        (float(t[a]), float(t[b - 1]))
        for a, b in zip(runs.starts, runs.stops, strict=True)
        if t[b - 1] - t[a] >= min_duration
    ]


def value_at(t: FloatArray, v: FloatArray, at: float) -> float:
    """``v`` at the first sample at or after ``at`` (the last one after the end)."""
    k = int(np.clip(np.searchsorted(t, at), 0, t.size - 1))
    return float(v[k])


def spans_in(spans: Sequence[Sequence[float]], window: Span) -> list[Span]:
    """The spans that meet ``window``."""
    return [(float(a), float(b)) for a, b in spans if b >= window[0] and a <= window[1]]
