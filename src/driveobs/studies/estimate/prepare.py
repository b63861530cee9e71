"""What runs before the filters: the recording read, its start and its regular grid, each filter's model,
initial estimate and EKF configuration, the windows; every check of the inputs before anything runs."""

from __future__ import annotations

import math
import os
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import DriveObsError, EstimateError
from ...estimation import EKFConfig
from ...io import ReadReport, RecordingMapping, read_recording_report
from ...model import Model
from ...recording import Recording
from .config import EstimateConfig
from .specs import FilterSpec, matrix_json

__all__ = [
    "Filter",
    "clip_window",
    "inputs_read",
    "planned_outputs",
    "prepare",
    "read",
    "regular_grid",
    "start_at",
    "windows",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Filter:
    """One EKF of the run: its specification, its model (with the outputs it measures) and its configuration."""

    spec: FilterSpec
    model: Model
    config: EKFConfig


def read(
    recording: str | os.PathLike[str] | Recording,
    model: Model,
    mapping: RecordingMapping | str | os.PathLike[str] | None,
) -> tuple[Recording, ReadReport | None]:
    """The recording (read with ``mapping`` into the model's units unless it is one already) and its report."""
    if isinstance(recording, Recording):
        return recording, None
    units = {v.name: v.unit for v in (*model.states, *model.inputs)}
    units.update({o.name: o.unit for o in model.outputs})
    return read_recording_report(recording, mapping, expected_units=units)


def inputs_read(
    recording: str | os.PathLike[str] | Recording,
    mapping: RecordingMapping | str | os.PathLike[str] | None,
    config: EstimateConfig,
    inputs: Mapping[str, str | os.PathLike[str] | None] | None,
) -> dict[str, Any]:
    """The files the run reads (none of them may be an output)."""
    return {
        "the recording": None if isinstance(recording, Recording) else recording,
        "the mapping": mapping if isinstance(mapping, (str, os.PathLike)) else None,
        "the configuration": config.source if Path(config.source).is_file() else None,
        **(inputs or {}),
    }


def planned_outputs(config: EstimateConfig, write_recording: bool) -> tuple[list[str], list[str]]:
    """The files and folders :func:`estimate` writes, relative to its output folder."""
    files = [
        "summary.json",
        "indicators.parquet",
        *(["recording.parquet"] if write_recording else []),
    ]
    for f in config.filters:
        files += [f"{f.label}/estimates.parquet", f"{f.label}/indicators.parquet"]
    return files, ["figures"]


def start_at(rec: Recording, start: float, source: str, notes: list[str]) -> Recording:
    """The recording from ``start`` s on (``[analysis] start``)."""
    t0, t1 = float(rec.t[0]), float(rec.t[-1])
    if not t0 <= start < t1:
        raise EstimateError(f"{source}: [analysis] start = {start:g} s: the recording spans [{t0:g}, {t1:g}] s")
    if start > t0:
        notes.append(f"the filters start at {start:g} s ([analysis] start); the recording starts at {t0:g} s")
    return rec.window(start, t1)


def _filter_model(base: Model, spec: FilterSpec, source: str) -> Model:
    if spec.outputs is None or tuple(spec.outputs) == base.output_names:
        return base
    for o in spec.outputs:
        if o not in base.output_names and o not in base.state_names:
            raise EstimateError(
                f"{source}: [[filter]] {spec.label!r} outputs: {o!r} is neither an output nor a state "
                f"of model {base.name!r} (outputs {', '.join(base.output_names)}; states "
                f"{', '.join(base.state_names)})"
            )
    exprs = {o: next((str(x.expr) for x in base.outputs if x.name == o), o) for o in spec.outputs}
    # the variant's name is an identifier (it reaches generated code): the base name and the outputs
    name = f"{base.name}_y_{'_'.join(spec.outputs)}"
    if len(name) > 64:
        name = f"{base.name[:40]}_y{len(spec.outputs)}_{zlib.crc32(','.join(spec.outputs).encode()):08x}"
    return base.with_outputs(exprs, replace_all=True, name=name)


def _initial_state(spec: FilterSpec, model: Model, rec: Recording, source: str) -> list[float]:
    """The initial estimate: ``x0`` (numbers, or ``"measured"``: the recording's first sample, i.e. at
    ``[analysis] start``) plus ``x0_offset``."""
    names = model.state_names
    where = f"{source}: [[filter]] {spec.label!r}"
    items = dict(spec.x0)
    for k, _ in spec.x0_offset:
        if k not in names:
            raise EstimateError(f"{where} x0_offset: {k!r} is not a state of {model.name!r} ({', '.join(names)})")
    offset = dict(spec.x0_offset)
    if all(k.startswith("#") for k in items):
        if len(items) != len(names):
            raise EstimateError(
                f"{where} x0: {len(items)} values, the model has {len(names)} states ({', '.join(names)})"
            )
        return [float(v) + offset.get(n, 0.0) for n, v in zip(names, items.values(), strict=True)]  # type: ignore[arg-type]
    unknown = [k for k in items if k not in names]
    if unknown:
        raise EstimateError(f"{where} x0: {unknown[0]!r} is not a state of {model.name!r} ({', '.join(names)})")
    missing = [n for n in names if n not in items]
    if missing:
        raise EstimateError(f"{where} x0: no value for the state {missing[0]!r}")
    out = []
    for n in names:
        v = items[n]
        if v == "measured":
            if n not in rec:
                raise EstimateError(
                    f'{where} x0.{n} = "measured", but the recording has no channel {n!r} (it has '
                    f"{', '.join(rec.names)}): give a number"
                )
            value = float(rec[n][0])
        else:
            value = float(v)
        out.append(value + offset.get(n, 0.0))
    return out


def prepare(base: Model, config: EstimateConfig, rec: Recording, report: ReadReport | None) -> list[Filter]:
    models = [_filter_model(base, spec, config.source) for spec in config.filters]
    _check_channels(rec, list(zip(config.filters, models, strict=True)), report)
    out = []
    for spec, model in zip(config.filters, models, strict=True):
        where = f"{config.source}: [[filter]] {spec.label!r}"
        x0 = _initial_state(spec, model, rec, config.source)
        try:
            cfg = EKFConfig(
                Q=matrix_json(spec.Q),
                R=matrix_json(spec.R),
                P0=matrix_json(spec.P0),
                x0=x0,
                Ts=spec.Ts,
                q_kind=spec.q_kind,  # type: ignore[arg-type]
                method=spec.method,  # type: ignore[arg-type]
                label=spec.label,
            )
        except DriveObsError as exc:
            raise EstimateError(f"{where}: {exc}") from None
        n, ny = len(model.state_names), len(model.output_names)
        if cfg.x0.shape[0] != n or cfg.Q.shape != (n, n) or cfg.P0.shape != (n, n) or cfg.R.shape != (ny, ny):
            raise EstimateError(
                f"{where}: Q and P0 must be {n} x {n} and x0 {n} long (states "
                f"{', '.join(model.state_names)}), R {ny} x {ny} (outputs "
                f"{', '.join(model.output_names)}); got Q {cfg.Q.shape[0]}, P0 {cfg.P0.shape[0]}, "
                f"x0 {cfg.x0.shape[0]}, R {cfg.R.shape[0]}"
            )
        out.append(Filter(spec, model, cfg))
    return out


def _check_channels(
    rec: Recording,
    filters: Sequence[tuple[FilterSpec, Model]],
    report: ReadReport | None,
) -> None:
    src = report.path if report else "the recording"
    for spec, model in filters:
        for kind, names, vars_ in (
            ("input", model.input_names, model.inputs),
            ("output", model.output_names, None),
        ):
            for k, name in enumerate(names):
                if name not in rec:
                    raise EstimateError(
                        f"{src}: no channel {name!r} ({kind} of the model {model.name!r} used by "
                        f"filter {spec.label!r}); the recording has {', '.join(rec.names)}: "
                        "map it in the mapping file"
                    )
                want = vars_[k].unit if vars_ is not None else model.outputs[k].unit
                have = rec.unit(name)
                if want and have and want != have:
                    raise EstimateError(
                        f"{src}: channel {name!r} is in {have!r}, but the {kind} {name!r} of model "
                        f"{model.name!r} is in {want!r}: check the mapping's unit"
                    )


def _sample_time(rec: Recording) -> float:
    ts = rec.metadata.get("Ts")
    if isinstance(ts, (int, float)) and math.isfinite(float(ts)) and ts > 0:
        return float(ts)
    if len(rec) < 2:
        raise EstimateError("the recording has a single sample")
    return float(np.median(np.diff(rec.t)))


def _regular(rec: Recording, Ts: float) -> Recording:
    """The recording on the grid ``t_0 + k Ts`` (the channels are shared, not copied)."""
    t = rec.t[0] + np.arange(len(rec), dtype=np.float64) * Ts
    return Recording.adopt(t, dict(rec.channels), dict(rec.units), dict(rec.metadata))


def regular_grid(
    rec: Recording,
    filters: Sequence[Filter],
    report: ReadReport | None,
    config: EstimateConfig,
    notes: list[str],
) -> tuple[float, Recording]:
    """The sample time (that of every filter, or refused) and the recording on the regular grid ``t0 + k Ts``."""
    Ts = _sample_time(rec)
    for f in filters:
        if abs(Ts - f.config.Ts) > 1e-6 * f.config.Ts:
            where = report.path if report else "the recording"
            raise EstimateError(
                f"{where}: the sample time is {Ts!r} s, but the filter {f.spec.label!r} of "
                f"{config.source} runs at Ts = {f.config.Ts!r} s: resample the recording or set the "
                "filter's Ts"
            )
    deviation = float(np.max(np.abs(np.diff(rec.t) - Ts)) / Ts)
    if deviation <= 1e-9:
        return Ts, rec
    notes.append(
        f"the filters run on the regular grid t0 + k Ts; the recording's time stamps deviate from it by "
        f"up to {deviation:.3g} Ts between samples"
    )
    return Ts, _regular(rec, Ts)


def clip_window(span: tuple[float, float] | None, t: FloatArray, what: str, notes: list[str]) -> tuple[float, float]:
    lo, hi = float(t[0]), float(t[-1])
    if span is None:
        return lo, hi
    a, b = span
    if b < lo or a > hi:
        raise EstimateError(
            f"the {what} [{a:g}, {b:g}] s does not meet the recording, which spans [{lo:g}, {hi:g}] s; "
            f"set [analysis] {what} in the configuration or --{what} T0 T1"
        )
    if a < lo or b > hi:
        notes.append(f"the {what} [{a:g}, {b:g}] s is clipped to the recording: [{max(a, lo):g}, {min(b, hi):g}] s")
    return max(a, lo), min(b, hi)


def windows(
    t: FloatArray,
    window: tuple[float, float] | None,
    zoom: tuple[float, float] | None,
    notes: list[str],
) -> tuple[tuple[float, float], tuple[float, float] | None]:
    """The study window and the zoom, clipped to the recording (a zoom that misses it is dropped, with a note)."""
    win = clip_window(window, t, "window", notes)
    zm = zoom
    if zm is not None and (zm[1] < t[0] or zm[0] > t[-1]):
        notes.append(f"the zoom [{zm[0]:g}, {zm[1]:g}] s does not meet the recording: no zoomed figures")
        zm = None
    return win, (clip_window(zm, t, "zoom", notes) if zm is not None else None)
