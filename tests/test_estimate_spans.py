"""The one-pass statistics of ``driveobs estimate`` (:mod:`driveobs.studies.estimate.spans`, the residual
statistic of the self-checks, the plot thinning) give the numbers of the numpy definitions they replace, at
random points, with undefined (NaN) samples and wrapped angles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.ndimage import uniform_filter1d

from driveobs.estimation.consistency import residual_statistic
from driveobs.frames import wrap_angle
from driveobs.recording import span_slice
from driveobs.report.figures import thin
from driveobs.report.metrics import finite_max_abs, finite_rms
from driveobs.studies.estimate.checks import _residual_statistic
from driveobs.studies.estimate.spans import (
    SampleRanges,
    core_spans,
    group_stats,
    observable_ranges,
    range_stats,
    stats,
    vector_group_stats,
)

SEEDS = range(6)


def _signals(seed: int, n: int = 5000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    a = rng.normal(0.0, 3.0, n)
    b = rng.normal(0.0, 3.0, n)
    a[rng.integers(0, n, n // 50)] = np.nan  # undefined samples are left out, not counted as zeros
    return t, a, b


def _spans(seed: int, t: np.ndarray, k: int = 5) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed + 100)
    edges = np.sort(rng.uniform(t[0], t[-1], 2 * k))
    return [(float(edges[2 * i]), float(edges[2 * i + 1])) for i in range(k)]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("wrap", [False, True])
def test_range_statistics_are_the_masked_ones(seed: int, wrap: bool) -> None:
    t, a, b = _signals(seed)
    spans = _spans(seed, t)
    err = a - b
    if wrap:
        err = wrap_angle(err)
    for (lo, hi), s in zip(spans, range_stats(a, SampleRanges.of_spans(t, spans), b, wrap=wrap), strict=True):
        sel = err[span_slice(t, lo, hi)]
        assert s.rms == pytest.approx(finite_rms(sel), rel=1e-12)
        assert s.max == pytest.approx(finite_max_abs(sel), rel=1e-12)
        assert s.count == np.count_nonzero(np.isfinite(sel))
    mask = np.zeros(t.shape, dtype=bool)
    for lo, hi in spans:
        mask[span_slice(t, lo, hi)] = True
    whole = stats(a, SampleRanges.of_mask(mask), b, wrap=wrap)
    assert whole.rms == pytest.approx(finite_rms(err, mask), rel=1e-12)
    assert whole.max == pytest.approx(finite_max_abs(err[mask]), rel=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_group_and_vector_statistics(seed: int) -> None:
    t, a, b = _signals(seed)
    rng = np.random.default_rng(seed)
    c, d = rng.normal(size=t.size), rng.normal(size=t.size)
    window = (float(t[500]), float(t[4000]))
    spans = _spans(seed, t, 3)
    obs = observable_ranges(t, spans, 0.1, window)
    groups = [SampleRanges.of_spans(t, [window]), obs, SampleRanges.of_spans(t, spans)]
    obs_mask = np.zeros(t.shape, dtype=bool)
    obs_mask[span_slice(t, max(window[0], t[0] + 0.1), window[1])] = True
    for lo, hi in spans:
        obs_mask[span_slice(t, lo, hi + 0.1)] = False
    assert obs.samples == np.count_nonzero(obs_mask)
    for values, result in (
        (a - b, group_stats(a, groups, b)),
        (np.hypot(a, c) - np.hypot(b, d), vector_group_stats((a, c), (b, d), groups, of_difference=False)),
        (np.hypot(a - b, c - d), vector_group_stats((a, c), (b, d), groups, of_difference=True)),
    ):
        (w, _), (o, _), (_, per) = result
        assert w.rms == pytest.approx(finite_rms(values[span_slice(t, *window)]), rel=1e-12)
        assert o.rms == pytest.approx(finite_rms(values, obs_mask), rel=1e-12)
        for (lo, hi), s in zip(spans, per, strict=True):
            assert s.rms == pytest.approx(finite_rms(values[span_slice(t, lo, hi)]), rel=1e-12)


def test_no_finite_sample_gives_none() -> None:
    t = np.arange(10.0)
    a = np.full(10, np.nan)
    s = stats(a, SampleRanges.of_spans(t, [(2.0, 5.0)]))
    assert s.rms is None and s.max is None and s.count == 0
    assert stats(np.ones(10), SampleRanges.of_slices([])).rms is None


@pytest.mark.parametrize("seed", SEEDS)
def test_cores_are_those_of_the_centred_mean(seed: int) -> None:
    """The cores: where the centred mean of the defined samples is below the level (scipy's uniform filter,
    mode "nearest", of the finite samples only), at least the minimum duration long."""
    rng = np.random.default_rng(seed)
    n, Ts = 4000, 1e-3
    t = np.arange(n) * Ts
    q = np.cumsum(rng.normal(0.0, 0.3, n))
    q[rng.integers(0, n, 40)] = np.nan
    level, smoothing, min_duration = 2.0, 0.02, 0.05
    window = (float(t[100]), float(t[3900]))
    size = 2 * max(0, round(smoothing / Ts / 2)) + 1
    ok = np.isfinite(q)
    total = uniform_filter1d(np.where(ok, q, 0.0), size, mode="nearest")
    count = uniform_filter1d(ok.astype(float), size, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0.5 / size, total / count, np.nan)
    below = (np.abs(mean) < level) & (t >= window[0]) & (t <= window[1])
    edges = np.diff(np.concatenate([[0], below.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    expected = [(t[a], t[b]) for a, b in zip(starts, ends, strict=True) if t[b] - t[a] >= min_duration]
    got = core_spans(t, q, level=level, smoothing=smoothing, min_duration=min_duration, window=window)
    assert got == [(float(a), float(b)) for a, b in expected]


@pytest.mark.parametrize("p", [1, 2, 3, 5])
def test_residual_statistic_is_the_library_one(p: int) -> None:
    rng = np.random.default_rng(p)
    E = rng.normal(size=(2000, p))
    A = rng.normal(size=(p, p))
    R = A @ A.T + p * np.eye(p)
    assert np.allclose(_residual_statistic(E, R), residual_statistic(E, R), rtol=1e-12, atol=0.0)


def _thin_reference(t: np.ndarray, y: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """The numpy definition of :func:`driveobs.report.figures.thin`."""
    n = y.size
    if n <= max_points:
        return t, y
    if not np.isfinite(y).all():
        step = max(1, n // (4 * max_points))
        return t[::step], y[::step]
    bins = max(1, max_points // 2)
    width = n // bins
    used = bins * width
    blocks = np.ascontiguousarray(y[:used]).reshape(bins, width)
    base = np.arange(bins) * width
    i, j = base + np.argmin(blocks, axis=1), base + np.argmax(blocks, axis=1)
    keep = np.unique(np.concatenate([[0], i, j, np.arange(used, n), [n - 1]]))
    return t[keep], y[keep]


@pytest.mark.parametrize("n", [10, 1801, 5003, 40_000])
def test_thinning_keeps_the_extremes_of_a_strided_column(n: int) -> None:
    rng = np.random.default_rng(n)
    x = rng.normal(size=(n, 3))
    x[:, 2] = np.round(x[:, 2])  # ties: the first extreme of a block is kept
    t = np.arange(n) * 1e-3
    for column in (x[:, 0], x[:, 2], np.where(x[:, 1] > 2.5, math.nan, x[:, 1])):
        got, want = thin(t, column, 1800), _thin_reference(t, column, 1800)
        assert all(np.array_equal(g, w, equal_nan=True) for g, w in zip(got, want, strict=True))
