"""The induction machine's analysis (paper, section 6.2): the monitor's IM indicators along each filter's
estimates (and the measured states when the recording has them), and each filter's difference to the reference
filter (the one with the speed measured) on the study window, where observable and in the zero-frequency
cores."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ...errors import EstimateError
from ...estimation import Estimate
from ...flux import InductionRoles
from ...model import Model
from ...recording import Recording
from .config import EstimateConfig
from .context import Run
from .figures import im_figures
from .spans import SampleRanges, core_spans, group_stats, observable_ranges, spans_in, vector_group_stats
from .summary import DifferenceMetrics, InductionMetrics

if TYPE_CHECKING:
    from ...monitor import MonitorConfig

__all__ = ["im_indicators", "induction"]

FloatArray = NDArray[np.float64]
Span = tuple[float, float]


def induction(run: Run, config: EstimateConfig, window: Span, mcfg: MonitorConfig) -> InductionMetrics:
    """Indicators (along each filter's estimates; the flag and the voltage frequency from the reference filter;
    from the measured states too when the recording has them), each filter's difference to the reference
    filter, and the figures."""
    rec, t, est = run.rec, run.rec.t, run.estimates
    ref = config.analysis.reference or run.filters[0].spec.label
    if ref not in est:
        raise EstimateError(f"{config.source}: [analysis] reference {ref!r} is not a filter")
    base = next(f.model for f in run.filters if f.spec.label == ref)
    roles = base.flux
    if not isinstance(roles, InductionRoles):
        raise EstimateError(
            f"{config.source}: the induction machine's analysis needs the roles of the model "
            f'{base.name!r} ([flux] kind = "induction")'
        )
    _indicators(run, ref, base, mcfg)
    spans = spans_in(run.flags[ref]["spans"], window)
    a = config.analysis
    cores = core_spans(
        t,
        run.indicators[ref]["condition"],
        level=a.core_level,
        smoothing=a.core_smoothing,
        min_duration=a.core_min_duration,
        window=window,
    )
    fa, fb = roles.rotor_flux
    loads = tuple(n for n in base.state_names if n not in roles.role_names)  # the load (resistant torque) states
    names = (fa, fb, roles.speed, *loads)
    inw = SampleRanges.of_spans(t, [window])
    obs = observable_ranges(t, spans, a.settle, window)
    sets = _RangeSets(inw, obs, SampleRanges.of_spans(t, cores))
    per: dict[str, DifferenceMetrics] = {}
    for f in run.filters:
        lab = f.spec.label
        quantities = (*names, "psi_r", "psi_r_vector")
        if lab == ref:  # the reference against itself: zeros
            window_rms: dict[str, float | None] = dict.fromkeys(quantities, 0.0)
            obs_rms: dict[str, float | None] = dict.fromkeys(quantities, 0.0)
            rows = [{"t": [a, b], **dict.fromkeys(quantities, 0.0)} for a, b in cores]
        else:
            window_rms, obs_rms, rows = _differences(est[lab], est[ref], names, (fa, fb), cores, sets)
        vs: dict[str, dict[str, float | None]] = {}
        if roles.speed in rec:
            w, o, _ = sets.rms(est[lab].state(roles.speed), rec[roles.speed])
            vs[f"{roles.speed}_error_vs_measured"] = {"window": w, "observable": o}
        per[lab] = DifferenceMetrics(window_rms, obs_rms, tuple(rows), vs)
    state_units = {v.name: v.unit for v in base.states}
    run.figures.extend(im_figures(run, ref, window, spans, (fa, fb, roles.speed, loads)))
    return InductionMetrics(
        reference=ref,
        indicator_source=ref,
        zero_frequency_spans=tuple(spans),
        zero_frequency_cores=tuple(cores),
        observable_samples=obs.samples,
        difference_to_reference=per,
        units={
            **{n: state_units[n] for n in names},
            "psi_r": state_units[fa],
            "psi_r_vector": state_units[fa],
        },
        meaning="RMS of (estimate - reference estimate); psi_r: difference of the flux magnitudes, "
        "psi_r_vector: magnitude of the flux vectors' difference",
    )


@dataclasses.dataclass(frozen=True)
class _RangeSets:
    """The study window, its observable part and the cores."""

    window: SampleRanges
    observable: SampleRanges
    cores: SampleRanges

    def rms(
        self, a: FloatArray, b: FloatArray | None = None, *, vectors: tuple[Any, Any, bool] | None = None
    ) -> tuple[float | None, float | None, list[float | None]]:
        """The RMS of ``a - b`` on the window, where observable, and on each core (one pass); with ``vectors``
        ``(a, b, of_difference)``, of :func:`~.spans.vector_group_stats` instead."""
        groups = (self.window, self.observable, self.cores)
        if vectors is None:
            (w, _), (o, _), (_, cores) = group_stats(a, groups, b)
        else:
            (w, _), (o, _), (_, cores) = vector_group_stats(vectors[0], vectors[1], groups, of_difference=vectors[2])
        return w.rms, o.rms, [c.rms for c in cores]


def _differences(
    e: Estimate,
    r: Estimate,
    names: Sequence[str],
    flux: tuple[str, str],
    cores: Sequence[Span],
    sets: _RangeSets,
) -> tuple[dict[str, float | None], dict[str, float | None], list[dict[str, Any]]]:
    """RMS of each state's difference ``e - r`` and of the flux magnitudes' and vectors' differences."""
    fa, fb = flux
    window: dict[str, float | None] = {}
    observable: dict[str, float | None] = {}
    rows: list[dict[str, Any]] = [{"t": [a, b]} for a, b in cores]

    def put(name: str, result: tuple[float | None, float | None, list[float | None]]) -> None:
        window[name], observable[name], per_core = result
        for row, v in zip(rows, per_core, strict=True):
            row[name] = v

    for n in names:
        put(n, sets.rms(e.state(n), r.state(n)))
    flux_e, flux_r = (e.state(fa), e.state(fb)), (r.state(fa), r.state(fb))
    put("psi_r", sets.rms(flux_e[0], vectors=(flux_e, flux_r, False)))  # the magnitudes' difference
    put("psi_r_vector", sets.rms(flux_e[0], vectors=(flux_e, flux_r, True)))  # the difference's magnitude
    return window, observable, rows


def _indicators(run: Run, ref: str, base: Model, mcfg: MonitorConfig) -> None:
    """The IM indicators of every filter (the flag and the voltage frequency of the reference only: its spans
    are used) and, when the recording carries every state (simulated data, a bench with sensors), of the
    measured signals with their flag."""
    from ...monitor import INDICATOR_UNITS, stator_voltages, voltage_frequency

    rec, t = run.rec, run.rec.t
    measured = all(s in rec for s in base.state_names)
    omega_s_v = None
    va, vb = stator_voltages(base)  # the inputs that drive the stator currents (from the equations)
    if {va, vb} <= set(rec.names):  # the same for the reference and the measured signals: once
        omega_s_v = voltage_frequency(rec[va], rec[vb], mcfg.filter)
    for f in run.filters:
        is_ref = f.spec.label == ref
        ind, flag = im_indicators(
            f.model,
            run.estimates[f.spec.label],
            rec,
            mcfg,
            omega_s_v if is_ref else None,
            is_ref,
        )
        run.indicators[f.spec.label] = ind
        if flag is not None:
            run.flags[f.spec.label] = flag
    if measured:
        truth = Estimate(
            t=t,
            x_hat=np.stack([rec[s] for s in base.state_names], axis=1),
            P_diag=np.zeros((t.size, base.n)),
            state_names=base.state_names,
            label="measured",
        )
        ind, flag = im_indicators(base, truth, rec, mcfg, omega_s_v, True)
        run.indicators["measured"] = ind
        if flag is not None:
            run.flags["measured"] = {**flag, "source": "recording states"}
    run.indicator_units.update({k: INDICATOR_UNITS[k] for k in run.indicators[ref]})


def im_indicators(
    model: Model,
    e: Estimate,
    rec: Recording,
    mcfg: MonitorConfig,
    omega_s_v: FloatArray | None,
    flag: bool,
    *,
    chunk: int = 1 << 14,
) -> tuple[dict[str, FloatArray], dict[str, Any] | None]:
    """The IM indicators of :mod:`driveobs.monitor` along an estimate (``derivatives = "model"``): the
    condition and its parts (:func:`~driveobs.monitor.induction_indicators`, in blocks of ``chunk`` samples),
    ``omega_s_v`` from the voltage frequency when given (:func:`~driveobs.monitor.voltage_frequency`), and with
    ``flag`` the level and the flag (:func:`~driveobs.monitor.flag_levels`) and the flag's summary
    (:func:`~driveobs.monitor.flag_summary`). Neither ``Delta_y2`` nor the windowed measure is evaluated."""
    from ...monitor import flag_levels, flag_summary, induction_indicators

    # the conditions depend on the dynamics only: filters that differ by their outputs share one derivation
    # (the outputs that measure the stator currents the model declares, found from their expressions)
    stator = {model.sym(n) for n in model.flux.stator} if isinstance(model.flux, InductionRoles) else set()
    currents = tuple(o for o in model.outputs if o.expr in stator) or model.outputs[:1]
    conditions = dataclasses.replace(model, name="conditions", outputs=currents, description="")
    signals: dict[str, Any] = {s: e.x_hat[:, j] for j, s in enumerate(model.state_names)}
    signals.update({u: rec[u] for u in model.input_names})
    out = induction_indicators(
        conditions,
        signals,
        determinant=False,
        quantities=("omega_s", "darctan", "condition"),
        chunk=chunk,
    )
    if omega_s_v is not None:
        out["omega_s_v"] = omega_s_v
    if not flag:
        return out, None
    out["indicator"], out["flag"] = flag_levels(out["condition"], mcfg)
    skipped = {
        "sigma_min, sigma_window": "estimate evaluates the IM's condition (eq. cond_obsv_im) of the sensorless "
        "machine along the estimates; the windowed measure of a filter's own model "
        "is driveobs.monitor's"
    }
    summary = flag_summary(
        dataclasses.replace(mcfg, derivatives="model"),
        "condition",
        e.t,
        out["flag"],
        skipped,
    )
    summary.setdefault("raised_fraction", None)
    summary["undefined"]["reason"] = "the condition is undefined where the rotor flux vanishes"
    summary.update(
        source="estimate",
        computed_by="driveobs.monitor (induction_indicators, flag_levels)",
    )
    return out, summary
