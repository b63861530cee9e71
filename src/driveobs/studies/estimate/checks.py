"""The filters' self-checks: the normalised innovation squared per window against its chi-square bounds, the
posterior residual ``y - h(x_hat)`` against ``R`` and against the measured signal (:mod:`driveobs.estimation
.consistency`), the accuracy of the discretised prediction at the recording's sample time, and every estimate
against the recording's true states where it has them. Each finding that makes a filter untrusted is a
warning; the rest are notes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ...frames import wrap_angle
from ...recording import span_slice, stack
from ...report.figures import TIME_FIGURE_POINTS, Line, thin
from .config import EstimateConfig
from .context import Run
from .figures import COLOURS, figure
from .prediction import prediction
from .prepare import Filter
from .spans import SampleRanges, group_stats, observable_ranges
from .summary import (
    ConsistencyCheck,
    ErrorStats,
    ObservableStats,
    PredictionCheck,
    ResidualCheck,
    SpanStats,
    TruthCheck,
)

__all__ = ["NIS_TOLERANCE", "SelfChecks", "self_checks"]

Span = tuple[float, float]
FloatArray = NDArray[np.float64]
#: a filter's NIS is called too large when more than this share of its windows is above the upper bound
NIS_TOLERANCE = 0.1
_RESIDUAL_KEYS = (
    "bounds",
    "windows",
    "windows_above",
    "mean",
    "median_window_mean",
    "max_window_mean",
    "spans_above",
)


@dataclass(frozen=True)
class SelfChecks:
    """The self-checks of every filter (``summary.json``: ``consistency``, ``untrusted_filters``,
    ``prediction``, ``truth``)."""

    consistency: dict[str, ConsistencyCheck]
    untrusted_filters: tuple[str, ...]
    prediction: dict[str, PredictionCheck]
    truth: dict[str, dict[str, TruthCheck]]


def self_checks(
    run: Run,
    config: EstimateConfig,
    window: Span,
    zoom: Span | None,
    spans: Sequence[Span],
) -> SelfChecks:
    """What the filters say about themselves (NIS, residuals, prediction accuracy) and, where the recording
    carries the true states, how far they are from them; the warnings and notes go into ``run``."""
    duration = float(run.rec.t[-1] - run.rec.t[0])
    window_s = max(config.analysis.monitor.get("tau", 0.02) * 5, duration / 200) if duration > 0 else 0.1
    consistency = {f.spec.label: _consistency(run, f, window_s) for f in run.filters}
    untrusted = tuple(label for label, row in consistency.items() if row.untrusted)
    return SelfChecks(
        consistency,
        untrusted,
        prediction(run),
        _truth(run, window, spans, config.analysis.settle, zoom),
    )


def _consistency(run: Run, f: Filter, window_s: float) -> ConsistencyCheck:
    """One filter's NIS per window and its posterior residuals, and the warnings and notes they imply."""
    from ...estimation.consistency import (
        nis_windows,
        output_errors,
        output_fit,
    )

    label = f.spec.label
    e = run.estimates[label]
    p = len(f.model.output_names)
    nis = nis_windows(e.t, e.nis, p, window=window_s).to_json(NIS_TOLERANCE)
    y = stack(run.rec, f.model.output_names)
    errors = output_errors(f.model, e.x_hat, y)
    rj = nis_windows(e.t, _residual_statistic(errors, f.config.R), p, window=window_s).to_json(NIS_TOLERANCE)
    fit = output_fit(e.t, errors, y, window=window_s, tolerance=NIS_TOLERANCE)
    residual = ResidualCheck(
        statistic="mean over a window of r^T R^-1 r, r = y - h(x_k|k) (at most p for a filter that fits)",
        **{k: rj[k] for k in _RESIDUAL_KEYS},
        verdict="too large" if rj["verdict"] == "too large" else "within R",
    )
    if fit["verdict"] == "does not reproduce":
        run.warnings.append(
            f"filter {label!r}: the estimates do not reproduce the measurements: y - h(x_hat) is more "
            f"than {100 * fit['level']:.0f} % of the measured signal in {fit['windows_above']} of "
            f"{fit['windows']} windows (median {100 * fit['median']:.3g} %), whatever R says: the model's "
            "parameters do not fit this recording (give your machine's with --param / --params), and its "
            "estimates are not to be trusted"
        )
    if residual.verdict == "too large":
        run.warnings.append(
            f"filter {label!r}: the estimates do not reproduce the measurements within R: the mean of "
            f"r^T R^-1 r (r = y - h(x_hat)) is above {rj['bounds'][1]:.3g} in {rj['windows_above']} of "
            f"{rj['windows']} windows (median {rj['median_window_mean']:.3g}, at most {p} for a filter that "
            "fits): the model's parameters do not fit this recording, and its estimates are not to be "
            "trusted"
        )
    _nis_findings(run, label, p, nis)
    return ConsistencyCheck(nis, fit, residual)


def _residual_statistic(errors: FloatArray, R: FloatArray) -> FloatArray:
    """``r_k^T R^-1 r_k`` of the residuals ``errors`` ``(N, p)``
    (:func:`driveobs.estimation.consistency.residual_statistic`, one compiled pass without temporaries)."""
    L_inv = np.linalg.inv(np.linalg.cholesky(np.asarray(R, dtype=np.float64)))
    return _quadratic_form(np.ascontiguousarray(errors, dtype=np.float64), np.ascontiguousarray(L_inv))  # type: ignore[no-any-return]


@njit(cache=True, error_model="numpy")
def _quadratic_form(E: FloatArray, L_inv: FloatArray) -> FloatArray:  # pragma: no cover - compiled
    """``|L_inv r_k|^2`` for each row ``r_k`` of ``E``."""
    n, p = E.shape
    out = np.empty(n)
    for k in range(n):
        total = 0.0
        for i in range(p):
            z = 0.0
            for j in range(i + 1):  # L_inv is lower triangular
                z += L_inv[i, j] * E[k, j]
            total += z * z
        out[k] = total
    return out


def _nis_findings(run: Run, label: str, p: int, row: dict[str, object]) -> None:
    """The warning (NIS too large) or the note (too small) of one filter's NIS."""
    if row["verdict"] == "too large":
        bounds = row["bounds"]
        assert isinstance(bounds, (list, tuple))
        run.warnings.append(
            f"filter {label!r}: the innovations are inconsistent with R: the mean normalised innovation "
            f"squared is above its 95 % chi-square bound ({bounds[1]:.3g} for {p} outputs over "
            f"{row['window_samples']} samples) in {row['windows_above']} of {row['windows']} windows "
            f"(median {row['median_window_mean']:.3g}, expected {p}): the model's parameters, R or Q do not fit "
            "this recording, and its estimates are not to be trusted"
        )
    elif row["verdict"] == "too small":
        run.notes.append(
            f"filter {label!r}: the innovations are smaller than R and P say (mean NIS "
            f"{row['mean']:.3g} for an expected {p}; below the chi-square bound in {row['windows_below']} of "
            f"{row['windows']} windows): R or Q is a conservative tuning weight, and this test cannot tell "
            "whether the model fits the data; set R to the measurement noise's variance to make it "
            "tell"
        )


def _truth(
    run: Run, window: Span, spans: Sequence[Span], settle: float, zoom: Span | None
) -> dict[str, dict[str, TruthCheck]]:
    """Every estimated state that the recording also carries (simulated data, a bench with sensors), compared
    with it: RMS and largest error (angles wrapped) on the study window, where observable, in each span of
    the flag and on the zoom (one pass each); and a figure of the errors."""
    rec, t = run.rec, run.rec.t
    inw = SampleRanges.of_spans(t, [window])
    obs = observable_ranges(t, spans, settle, window)
    flagged = SampleRanges.of_spans(t, spans)
    groups = [
        inw,
        obs,
        flagged,
        *([SampleRanges.of_spans(t, [zoom])] if zoom is not None else []),
    ]
    shown = span_slice(t, window[0], window[1])
    out: dict[str, dict[str, TruthCheck]] = {}
    panels: dict[str, list[Line]] = {}
    for k, f in enumerate(run.filters):
        e = run.estimates[f.spec.label]
        rows: dict[str, TruthCheck] = {}
        for j, v in enumerate(f.model.states):
            if v.name not in rec:
                continue
            res = group_stats(e.x_hat[:, j], groups, rec[v.name], wrap=v.angle)
            (w, _), (o, _), (_, per_span) = res[:3]
            rows[v.name] = TruthCheck(
                unit=v.unit,
                angle=bool(v.angle),
                window=ErrorStats(w.rms, w.max),
                observable=ObservableStats(o.rms, o.max, obs.samples),
                flag_spans=tuple(SpanStats(sp, s.rms, s.max) for sp, s in zip(spans, per_span, strict=True)),
                zoom=ErrorStats(res[3][0].rms, res[3][0].max) if zoom is not None else None,
                reference="the recorded (measured) output" if v.name in f.model.output_names else None,
            )
            err = e.x_hat[shown, j] - rec[v.name][shown]  # the figure's samples only, thinned at once
            tt, yy = thin(t[shown], wrap_angle(err) if v.angle else err, TIME_FIGURE_POINTS)
            unit = f" ({v.unit})" if v.unit else ""
            label = f"{v.name}: estimate - truth ({f.spec.label})"
            panels.setdefault(f"{v.name} error{unit}", []).append(Line(tt, yy, label, COLOURS[k % len(COLOURS)]))
        if rows:
            out[f.spec.label] = rows
    title = "Estimation errors against the recording's true states (angles wrapped to (-pi, pi])"
    run.figures.extend(figure("truth_errors", title, list(panels.items()), window, spans))
    return out
