"""The summary of ``driveobs estimate`` (``summary.json``): a tree of frozen dataclasses with one JSON path.

:func:`to_json` turns any node into plain data with the conventions of :func:`driveobs.jsonfile.json_safe`: a
dataclass becomes an object of its fields in order (a field with ``metadata=OMIT_IF_NONE`` is left out while
it is ``None``, ``metadata={"json_name": ...}`` renames it), tuples become arrays, mappings objects; and one
more, for keys that depend on the model (``<speed>_error_vs_measured``) or on another module's record (the NIS
summary): a mapping field with ``metadata=FLATTEN`` has its items put into the parent object.
:meth:`EstimateSummary.to_json` is what ``summary.json`` holds (after :func:`driveobs.jsonfile.json_safe`:
NaN becomes ``null``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ...jsonfile import OMIT_IF_NONE
from .stages import StageTime

__all__ = [
    "ConsistencyCheck",
    "CoreMetrics",
    "DifferenceMetrics",
    "ErrorStats",
    "EstimateSummary",
    "FilterSummary",
    "InductionMetrics",
    "ModelSummary",
    "ObservableMetrics",
    "ObservableStats",
    "PredictionCheck",
    "ResidualCheck",
    "SpanStats",
    "SpeedBin",
    "SyncFilterMetrics",
    "SyncMetrics",
    "TruthCheck",
    "UndefinedIndicator",
    "WindowMetrics",
    "ZoomMetrics",
    "to_json",
]

Span = tuple[float, float]
OMIT = OMIT_IF_NONE
FLATTEN: Mapping[str, bool] = MappingProxyType({"json_flatten": True})


def to_json(value: Any) -> Any:
    """Plain data (dicts, lists, numbers, strings, ``None``) of a summary node (see the module docstring)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out: dict[str, Any] = {}
        for f in dataclasses.fields(value):
            v = getattr(value, f.name)
            if f.metadata.get("json_flatten"):
                out.update({str(k): to_json(x) for k, x in v.items()})
            elif v is not None or not f.metadata.get("json_omit_if_none"):
                out[f.metadata.get("json_name", f.name)] = to_json(v)
        return out
    if isinstance(value, Mapping):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


# ---------------------------------------------------------------------------------------------- the run
@dataclass(frozen=True)
class ModelSummary:
    """The filters' model: its name, variables and parameter values."""

    name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    parameters: Mapping[str, float]


@dataclass(frozen=True)
class FilterSummary:
    """One filter: its configuration as written (the keys of :meth:`FilterSpec.describe`), its model and the
    ``x0`` used (``"measured"`` read from the recording, plus the offsets)."""

    label: str
    outputs: list[str] | None
    Ts: float
    q_kind: str
    method: str
    Q: list[float] | list[list[float]]
    R: list[float] | list[list[float]]
    P0: list[float] | list[list[float]]
    x0: Mapping[str, float | str]
    x0_offset: Mapping[str, float]
    note: str
    model: str
    x0_used: tuple[float, ...]


# ---------------------------------------------------------------------------------------------- synchronous
@dataclass(frozen=True)
class WindowMetrics:
    """Position and speed errors on the study window."""

    t: Span
    theta_error_rms: float | None
    theta_error_max: float | None
    omega_error_rms: float | None
    omega_error_max: float | None


@dataclass(frozen=True)
class ObservableMetrics:
    """Position and speed errors where the machine is observable (see ``observable_ranges``)."""

    theta_error_rms: float | None
    omega_error_rms: float | None
    samples: int


@dataclass(frozen=True)
class CoreMetrics:
    """One core of an unobservable span: is the position error corrected there?"""

    t: Span
    duration: float
    theta_error_start: float
    theta_error_end: float
    theta_error_change: float
    theta_error_mean_abs: float
    theta_error_min_abs: float
    omega_error_rms: float | None
    omega_minus_omega_O_rms: float | None


@dataclass(frozen=True)
class SpeedBin:
    """The errors where ``|omega - omega_O|`` is in ``[lo, hi)`` (``hi`` ``None``: no upper bound)."""

    abs_omega_minus_omega_O: tuple[float, float | None]
    samples: int
    theta_error_rms: float | None
    omega_error_rms: float | None


@dataclass(frozen=True)
class ZoomMetrics:
    """The errors and ``omega - omega_O`` on the zoom window."""

    t: Span
    theta_error_rms: float | None
    theta_error_max: float | None
    omega_error_rms: float | None
    omega_minus_omega_O_rms: float | None


@dataclass(frozen=True)
class SyncFilterMetrics:
    """One filter's errors against the measured position and speed."""

    window: WindowMetrics
    observable: ObservableMetrics
    unobservable_cores: tuple[CoreMetrics, ...]
    theta_error_by_relative_speed: tuple[SpeedBin, ...]
    zoom: ZoomMetrics | None = field(default=None, metadata=OMIT)


@dataclass(frozen=True)
class SyncMetrics:
    """The synchronous machine's analysis (section 6.1)."""

    indicator_source: str
    unobservable_spans: tuple[Span, ...]
    unobservable_cores: tuple[Span, ...]
    filters: Mapping[str, SyncFilterMetrics]

    @property
    def flag_spans(self) -> tuple[Span, ...]:
        return self.unobservable_spans


# ---------------------------------------------------------------------------------------------- induction
@dataclass(frozen=True)
class DifferenceMetrics:
    """One filter's RMS difference to the reference filter, per quantity (window, observable part, each
    zero-frequency core), and its speed error against the measured speed (key ``<speed>_error_vs_measured``)."""

    window: Mapping[str, float | None]
    observable: Mapping[str, float | None]
    zero_frequency_cores: tuple[Mapping[str, Any], ...]
    vs_measured: Mapping[str, Mapping[str, float | None]] = field(default_factory=dict, metadata=FLATTEN)


@dataclass(frozen=True)
class InductionMetrics:
    """The induction machine's analysis (section 6.2)."""

    reference: str
    indicator_source: str
    zero_frequency_spans: tuple[Span, ...]
    zero_frequency_cores: tuple[Span, ...]
    observable_samples: int
    difference_to_reference: Mapping[str, DifferenceMetrics]
    units: Mapping[str, str]
    meaning: str

    @property
    def flag_spans(self) -> tuple[Span, ...]:
        return self.zero_frequency_spans


# ---------------------------------------------------------------------------------------------- self-checks
@dataclass(frozen=True)
class ResidualCheck:
    """The posterior residual statistic ``r^T R^-1 r`` per window against its bound."""

    statistic: str
    bounds: Any
    windows: int
    windows_above: int
    mean: float | None
    median_window_mean: float | None
    max_window_mean: float | None
    spans_above: Any
    verdict: str


@dataclass(frozen=True)
class ConsistencyCheck:
    """One filter's NIS per window (:meth:`driveobs.estimation.NISSummary.to_json`), output fit and residual."""

    nis: Mapping[str, Any] = field(metadata=FLATTEN)
    output_fit: Mapping[str, Any] = field(default_factory=dict)
    output_residual: ResidualCheck | None = None

    @property
    def untrusted(self) -> bool:
        """Whether a check says that the filter's model does not fit the recording."""
        return (
            self.nis["verdict"] == "too large"
            or (self.output_residual is not None and self.output_residual.verdict == "too large")
            or self.output_fit.get("verdict") == "does not reproduce"
        )


@dataclass(frozen=True)
class PredictionCheck:
    """The discretised prediction's accuracy at the recording's sample time."""

    method: str
    rho: float
    rho_Ts: float
    samples: int
    meaning: str
    euler_error_per_step: float
    euler_error_per_time_constant: float
    rk4_error_per_step: float
    rk4_error_per_time_constant: float
    tolerance_per_time_constant: float


@dataclass(frozen=True)
class ErrorStats:
    rms: float | None
    max: float | None


@dataclass(frozen=True)
class ObservableStats:
    rms: float | None
    max: float | None
    samples: int


@dataclass(frozen=True)
class SpanStats:
    t: Span
    rms: float | None
    max: float | None


@dataclass(frozen=True)
class TruthCheck:
    """One estimated state against the recording's true value (angles wrapped)."""

    unit: str
    angle: bool
    window: ErrorStats
    observable: ObservableStats
    flag_spans: tuple[SpanStats, ...]
    zoom: ErrorStats | None = field(default=None, metadata=OMIT)
    reference: str | None = field(default=None, metadata=OMIT)


@dataclass(frozen=True)
class UndefinedIndicator:
    """Where an indicator is undefined (NaN): said once, with the longest spans."""

    source: str
    indicator: str
    samples: int
    of: int
    spans: tuple[Span, ...]
    n_spans: int
    reason: str


# ---------------------------------------------------------------------------------------------- the summary
@dataclass(frozen=True)
class EstimateSummary:
    """``summary.json`` of ``driveobs estimate`` (see :mod:`driveobs.studies.estimate`)."""

    command: str
    driveobs_version: str
    recording: Mapping[str, Any]
    model: ModelSummary
    parameters: tuple[Mapping[str, Any], ...]
    start: float | None
    config: str
    kind: str
    Ts: float
    window: Span
    zoom: Span | None
    filters: Mapping[str, FilterSummary]
    paper: Mapping[str, Any] | None
    notes: tuple[str, ...]
    metrics: SyncMetrics | InductionMetrics | None = field(default=None, metadata=OMIT)
    units: Mapping[str, str] | None = field(default=None, metadata=OMIT)
    observability_flag: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    undefined_indicators: tuple[UndefinedIndicator, ...] = ()
    warnings: tuple[str, ...] = ()
    consistency: Mapping[str, ConsistencyCheck] = field(default_factory=dict)
    untrusted_filters: tuple[str, ...] = ()
    prediction: Mapping[str, PredictionCheck] = field(default_factory=dict)
    truth: Mapping[str, Mapping[str, TruthCheck]] = field(default_factory=dict)
    figures_wall_s: float | None = field(default=None, metadata=OMIT)
    outputs: tuple[str, ...] = ()
    stages: tuple[StageTime, ...] = ()
    total_wall_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """The content of ``summary.json`` (before NaN becomes ``null``)."""
        out: dict[str, Any] = to_json(self)
        return out
