"""One run of ``driveobs estimate``: read, prepare, run the filters, the indicators and the self-checks, then
write everything (nothing is written before every filter and check has run)."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ...errors import DriveObsError, EstimateError
from ...estimation import Estimate, run_ekf
from ...io import ReadReport, RecordingMapping
from ...jsonfile import json_safe, write_json
from ...model import Model
from ...outdir import check_output_folder
from ...recording import Recording, stack
from ...version import __version__
from .checks import self_checks
from .config import EstimateConfig
from .context import Run
from .induction import induction
from .prepare import (
    Filter,
    inputs_read,
    planned_outputs,
    prepare,
    read,
    regular_grid,
    start_at,
    windows,
)
from .spans import spans_in
from .stages import Stages
from .summary import (
    EstimateSummary,
    FilterSummary,
    InductionMetrics,
    ModelSummary,
    SyncMetrics,
    UndefinedIndicator,
)
from .synchronous import synchronous
from .write import Staging, Written, estimates_job, recording_job, write_outputs

if TYPE_CHECKING:
    from ...monitor import MonitorConfig

__all__ = ["estimate"]

FloatArray = NDArray[np.float64]
Span = tuple[float, float]


def estimate(
    recording: str | os.PathLike[str] | Recording,
    *,
    model: Model,
    config: EstimateConfig,
    out: str | os.PathLike[str],
    mapping: RecordingMapping | str | os.PathLike[str] | None = None,
    window: Span | None = None,
    zoom: Span | None = None,
    write_recording: bool = True,
    figures: bool = True,
    inputs: Mapping[str, str | os.PathLike[str] | None] | None = None,
    parameters: Sequence[Mapping[str, Any]] | None = None,
    parameter_note: str | None = None,
) -> EstimateSummary:
    """Run the analysis (see :mod:`driveobs.studies.estimate`) and write its outputs into ``out``.

    Parameters
    ----------
    recording
        A file (read with ``mapping``) or a :class:`Recording`.
    model
        The filters' model (library machine or model file); each filter may pick its outputs.
    config
        The configuration (:class:`EstimateConfig` or :func:`default_config`).
    out
        Output folder.
    mapping
        Mapping file for ``recording`` (see :mod:`driveobs.io.mapping`).
    window, zoom
        Override the configuration's study and zoom windows, s.
    write_recording
        Also write ``out/recording.parquet``.
    figures
        Draw the figures.
    inputs
        Further files the run reads (model file, parameter files): none of them may be an output
        (:func:`driveobs.outdir.check_output_folder`; the recording, the mapping and the configuration are
        checked anyway).
    parameters
        Every parameter value of the model with its unit and source (:func:`driveobs.params.parameter_record`),
        copied into the summary; default: the model's values, source ``"model"``.
    parameter_note
        A note on the parameters (e.g. that the library's values are used), put into the summary's notes.

    Returns
    -------
    EstimateSummary
        The summary (``out/summary.json`` holds its :meth:`~EstimateSummary.to_json`).

    Raises
    ------
    DriveObsError
        Bad configuration, mapping, recording, output folder (checked first: a file, not writable, or one of
        the inputs would be overwritten), or a filter that diverged; nothing is written then.
    """
    stages = Stages()
    t_start = time.perf_counter()
    notes: list[str] = [parameter_note] if parameter_note else []
    planned, folders = planned_outputs(config, write_recording)
    target = check_output_folder(
        out,
        files=planned,
        folders=folders,
        inputs=inputs_read(recording, mapping, config, inputs),
    )
    with stages("read"):
        rec, report = read(recording, model, mapping)
    if config.analysis.start is not None:
        rec = start_at(rec, config.analysis.start, config.source, notes)
    if len(rec) < 2:
        raise EstimateError("the recording has fewer than two samples")
    kind = _machine_kind(model)
    filters = prepare(model, config, rec, report)
    Ts, grid = regular_grid(rec, filters, report, config, notes)
    # every check of the configuration before the filters run (nothing is written when one fails)
    win, zm = windows(grid.t, window or config.analysis.window, zoom or config.analysis.zoom, notes)
    mcfg = _monitor_config(config, Ts, kind)
    estimates = _run_filters(filters, grid, config, stages)
    head = _head(rec, report, model, parameters, config, kind, Ts, win, zm, filters)
    run = Run(grid, report, filters, estimates, kind, notes)
    summary, written = _analyse_and_write(
        run, config, head, (win, zm), mcfg, stages, target, rec if write_recording else None, figures=figures
    )
    summary = dataclasses.replace(
        summary,
        figures_wall_s=written.figures_wall_s,
        outputs=written.paths,
        stages=tuple(stages.items),
        total_wall_s=time.perf_counter() - t_start,
    )
    write_json(target / "summary.json", summary.to_json())
    return summary


def _analyse_and_write(
    run: Run,
    config: EstimateConfig,
    head: dict[str, Any],
    windows: tuple[Span, Span | None],
    mcfg: MonitorConfig,
    stages: Stages,
    target: Path,
    rec: Recording | None,
    *,
    figures: bool,
) -> tuple[EstimateSummary, Written]:
    """The analysis and the outputs: the recording as read (``rec``, unless ``None``) and the estimates are
    written in the background while the analysis runs, everything else once it has; a failure (or an
    interruption) removes what was written."""
    staging = Staging(target)
    try:
        if rec is not None:
            staging.submit(recording_job(target, rec))
        for f in run.filters:
            staging.submit(estimates_job(target, f, run.estimates[f.spec.label], head["Ts"]))
        summary = EstimateSummary(**head, **_analyse(run, config, *windows, mcfg, stages))
        json.dumps(json_safe(summary.to_json()), allow_nan=False)  # the summary can be written: fails before any file
        with stages("write"):
            return summary, write_outputs(run, target, staging, figures=figures)
    except BaseException:
        staging.discard()
        raise


def _analyse(
    run: Run, config: EstimateConfig, win: Span, zm: Span | None, mcfg: MonitorConfig, stages: Stages
) -> dict[str, Any]:
    """The stages ``indicators`` (the machine's analysis) and ``self-checks``: the summary's findings."""
    with stages("indicators"):
        metrics: SyncMetrics | InductionMetrics | None = None
        if run.kind == "synchronous":
            metrics = synchronous(run, config, win, zm, mcfg)
        elif run.kind == "induction":
            metrics = induction(run, config, win, mcfg)
    # where an indicator is undefined (never a silent NaN): said once, in the summary, with the time spans
    undefined = _undefined(run.indicators, run.rec.t)
    with stages("self-checks"):  # NIS, prediction accuracy, truth; their warnings
        checks = self_checks(run, config, win, zm, spans_in(metrics.flag_spans, win) if metrics else [])
    return {
        "notes": tuple(run.notes),
        "metrics": metrics,
        "units": {"theta": "rad", "omega": "rad/s"} if run.kind == "synchronous" else None,
        "observability_flag": run.flags,
        "undefined_indicators": undefined,
        "warnings": tuple(run.warnings),
        "consistency": checks.consistency,
        "untrusted_filters": checks.untrusted_filters,
        "prediction": checks.prediction,
        "truth": checks.truth,
    }


def _machine_kind(model: Model) -> str:
    """The monitor's machine kind (:func:`driveobs.monitor.machine_kind`), ``"generic"`` for any other model."""
    from ...monitor import MonitorError, machine_kind

    try:
        return machine_kind(model)
    except MonitorError:
        return "generic"


def _monitor_config(config: EstimateConfig, Ts: float, kind: str) -> MonitorConfig:
    """The monitor's configuration (``[monitor]`` at the filters' sample time)."""
    from ...monitor import MonitorConfig

    try:
        mcfg = MonitorConfig(Ts=Ts, **config.analysis.monitor)
    except (TypeError, DriveObsError) as exc:
        raise EstimateError(f"{config.source}: [monitor]: {exc}") from None
    if kind == "induction" and mcfg.derivatives != "model":
        raise EstimateError(
            f"{config.source}: [monitor] derivatives: the induction machine's indicators are taken "
            'from the model along the estimates (derivatives = "model")'
        )
    return mcfg


def _head(
    rec: Recording,
    report: ReadReport | None,
    model: Model,
    parameters: Sequence[Mapping[str, Any]] | None,
    config: EstimateConfig,
    kind: str,
    Ts: float,
    win: Span,
    zm: Span | None,
    filters: Sequence[Filter],
) -> dict[str, Any]:
    """The summary's description of the run (inputs, model, parameters, windows, filters)."""
    return {
        "command": "estimate",
        "driveobs_version": __version__,
        "recording": report.to_json() if report else {"samples": len(rec)},
        "model": ModelSummary(
            model.name,
            model.state_names,
            model.input_names,
            model.output_names,
            model.parameter_values,
        ),
        "parameters": tuple(dict(r) for r in parameters)
        if parameters is not None
        else tuple({"name": p.name, "value": p.value, "unit": p.unit, "source": "model"} for p in model.parameters),
        "start": config.analysis.start,
        "config": config.source,
        "kind": kind,
        "Ts": Ts,
        "window": win,
        "zoom": zm,
        "filters": {
            f.spec.label: FilterSummary(**f.spec.describe(), model=f.model.name, x0_used=tuple(f.config.x0.tolist()))
            for f in filters
        },
        "paper": config.paper or None,
    }


def _run_filters(
    filters: Sequence[Filter], grid: Recording, config: EstimateConfig, stages: Stages
) -> dict[str, Estimate]:
    """Every filter over the recording (first on two samples, so that the EKF stages time the EKF, not the
    loading or compiling of its kernel)."""
    with stages("setup"):
        for f in filters:
            names = (*f.model.input_names, *f.model.output_names)
            head = Recording.adopt(grid.t[:2], {n: grid[n][:2] for n in names})
            u0, y0 = stack(head, f.model.input_names), stack(head, f.model.output_names)
            with contextlib.suppress(DriveObsError):  # a filter failing here fails again below, with its message
                run_ekf(f.model, head.t, u0, y0, f.config)
    estimates: dict[str, Estimate] = {}
    inputs: dict[tuple[str, ...], FloatArray] = {}  # filters of one model share their inputs: stacked once
    for f in filters:
        with stages(f"ekf:{f.spec.label}"):
            names = tuple(f.model.input_names)
            u = inputs.get(names)
            if u is None:
                u = inputs[names] = stack(grid, names)
            y = stack(grid, f.model.output_names)
            try:
                estimates[f.spec.label] = run_ekf(f.model, grid.t, u, y, f.config)
            except DriveObsError as exc:
                raise EstimateError(f"{config.source}: {exc}") from None
            del u, y
    return estimates


def _undefined(indicators: Mapping[str, Mapping[str, FloatArray]], t: FloatArray) -> tuple[UndefinedIndicator, ...]:
    """Where each indicator is NaN: source, name, count, and the spans ``[t_first, t_last]`` of the runs of
    undefined samples (at most 20, the longest kept; :func:`driveobs.monitor.flag_runs`)."""
    from ...monitor import flag_runs

    rows = []
    for label, ind in indicators.items():
        for name, values in ind.items():
            bad = ~np.isfinite(values)
            n_bad = int(np.count_nonzero(bad))
            if not n_bad:
                continue
            starts, stops = flag_runs(bad)
            ends = stops - 1
            order = np.argsort(starts - ends, kind="stable")[:20]  # the longest runs first
            spans = sorted((float(t[starts[k]]), float(t[ends[k]])) for k in order)
            rows.append(
                UndefinedIndicator(
                    source=label,
                    indicator=name,
                    samples=n_bad,
                    of=int(values.size),
                    spans=tuple(spans),
                    n_spans=int(starts.size),
                    reason="a quantity it divides by or takes the angle of vanishes there (e.g. zero flux at "
                    "the start)",
                )
            )
    return tuple(rows)
