"""The synchronous machine's analysis (paper, section 6.1): the monitor's indicators and flag, and each
filter's position and speed errors against the measured ones (study window, observable part, the cores of the
unobservable spans, binned by ``|omega - omega_O|``, zoom)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ...estimation import Estimate
from ...flux import SynchronousFlux
from ...frames import wrap_angle
from ...recording import Recording, span_slice
from ...report.metrics import finite_rms
from .config import EstimateConfig
from .context import Run
from .figures import sm_figures
from .spans import (
    SampleRanges,
    core_spans,
    observable_ranges,
    spans_in,
    stats,
    value_at,
)
from .specs import AnalysisSpec
from .summary import (
    CoreMetrics,
    ObservableMetrics,
    SpeedBin,
    SyncFilterMetrics,
    SyncMetrics,
    WindowMetrics,
    ZoomMetrics,
)

if TYPE_CHECKING:
    from ...monitor import MonitorConfig

__all__ = ["synchronous"]

Span = tuple[float, float]
#: the bins of |omega - omega_O| (rad/s) of the position error: does it follow the relative speed?
RELATIVE_SPEED_EDGES = (0.0, 2.0, 10.0, 30.0, math.inf)


def synchronous(
    run: Run,
    config: EstimateConfig,
    window: Span,
    zoom: Span | None,
    mcfg: MonitorConfig,
) -> SyncMetrics:
    """Indicators and flags (the monitor, from the measured states when the recording has them and along each
    filter's estimates), the error metrics against the measured position and speed, and the figures."""
    from ...monitor import monitor_recording

    rec, t = run.rec, run.rec.t
    base_model = run.filters[0].model
    measured = all(s in rec for s in base_model.state_names)
    if measured:
        res = monitor_recording(rec, base_model, mcfg)
        run.indicators["measured"] = res.indicators
        run.indicator_units.update(res.units)
        run.flags["measured"] = res.summary
    for f in run.filters:
        res = monitor_recording(rec, f.model, mcfg, estimate=run.estimates[f.spec.label])
        run.indicators[f.spec.label] = res.indicators
        run.indicator_units.update(res.units)
        run.flags[f.spec.label] = res.summary
    source = "measured" if measured else run.filters[0].spec.label
    spans = spans_in(run.flags[source]["spans"], window)
    q = run.indicators[source]["omega_minus_omega_O"]
    a = config.analysis
    cores = core_spans(
        t,
        q,
        level=a.core_level,
        smoothing=a.core_smoothing,
        min_duration=a.core_min_duration,
        window=window,
    )
    per_filter: dict[str, SyncFilterMetrics] = {}
    roles = base_model.flux
    if isinstance(roles, SynchronousFlux) and roles.angle in rec and roles.speed in rec:
        for f in run.filters:
            est = run.estimates[f.spec.label]
            per_filter[f.spec.label] = _errors(rec, est, roles, q, spans, cores, a, window, zoom)
    run.figures.extend(sm_figures(run, window, zoom, spans, measured))
    return SyncMetrics(source, tuple(spans), tuple(cores), per_filter)


def _errors(
    rec: Recording,
    e: Estimate,
    roles: SynchronousFlux,
    q: np.ndarray,
    spans: Sequence[Span],
    cores: Sequence[Span],
    analysis: AnalysisSpec,
    window: Span,
    zoom: Span | None,
) -> SyncFilterMetrics:
    """The position and speed errors of one filter against the measured ones."""
    t = rec.t
    e_th = wrap_angle(e.state(roles.angle) - rec[roles.angle])
    e_w = e.state(roles.speed) - rec[roles.speed]
    inw = SampleRanges.of_spans(t, [window])
    obs = observable_ranges(t, spans, analysis.settle, window)
    th, w = stats(e_th, inw), stats(e_w, inw)
    th_obs, w_obs = stats(e_th, obs), stats(e_w, obs)
    rows = []
    for a, b in cores:
        sm = span_slice(t, a, b)
        th0, th1 = value_at(t, e_th, a), value_at(t, e_th, b)
        rows.append(
            CoreMetrics(
                t=(a, b),
                duration=b - a,
                theta_error_start=th0,
                theta_error_end=th1,
                theta_error_change=float(wrap_angle(np.array(th1 - th0))),
                theta_error_mean_abs=float(np.mean(np.abs(e_th[sm]))),
                theta_error_min_abs=float(np.min(np.abs(e_th[sm]))),
                omega_error_rms=finite_rms(e_w[sm]),
                omega_minus_omega_O_rms=finite_rms(q[sm]),
            )
        )
    aq = np.abs(q)
    settled = np.zeros(t.shape, dtype=bool)
    settled[span_slice(t, max(window[0], float(t[0]) + analysis.settle), window[1])] = True
    bins = []
    for lo, hi in itertools.pairwise(RELATIVE_SPEED_EDGES):
        sel = SampleRanges.of_mask(settled & (aq >= lo) & (aq < hi))
        bins.append(
            SpeedBin(
                abs_omega_minus_omega_O=(lo, hi if math.isfinite(hi) else None),
                samples=sel.samples,
                theta_error_rms=stats(e_th, sel).rms,
                omega_error_rms=stats(e_w, sel).rms,
            )
        )
    zoomed = None
    if zoom is not None:
        zm = SampleRanges.of_spans(t, [zoom])
        th_z = stats(e_th, zm)
        zoomed = ZoomMetrics(zoom, th_z.rms, th_z.max, stats(e_w, zm).rms, stats(q, zm).rms)
    return SyncFilterMetrics(
        window=WindowMetrics(window, th.rms, th.max, w.rms, w.max),
        observable=ObservableMetrics(th_obs.rms, w_obs.rms, obs.samples),
        unobservable_cores=tuple(rows),
        theta_error_by_relative_speed=tuple(bins),
        zoom=zoomed,
    )
