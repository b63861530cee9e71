"""The parts of a configuration of ``driveobs estimate``: one EKF (``[[filter]]``) and the analysis
(``[analysis]`` with ``[monitor]``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

__all__ = ["AnalysisSpec", "FilterSpec", "MatrixValue", "Method", "QKind", "matrix_json"]

QKind = Literal["discrete", "continuous"]
Method = Literal["euler", "rk4"]
#: a diagonal (numbers) or a square matrix (rows), as written in the file
MatrixValue = tuple[float, ...] | tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class FilterSpec:
    """One EKF of the configuration (a ``[[filter]]`` table).

    Attributes
    ----------
    label
        Name of the filter (the results folder ``DIR/<label>``).
    outputs
        Measured outputs; ``None`` for the model's outputs.
    Ts
        Sample time, s.
    q_kind, method
        See :class:`~driveobs.estimation.EKFConfig`.
    Q, R, P0
        Diagonals (1-D) or full matrices (2-D), as lists.
    x0
        Initial estimate: state -> value, or ``"measured"`` (the first sample of the recording's channel of
        that name, at ``[analysis] start``).
    note
        Free text (e.g. where the tuning comes from).
    x0_offset
        State -> offset added to its ``x0`` (e.g. ``"measured"`` plus a position error, to test convergence).
    """

    label: str
    outputs: tuple[str, ...] | None
    Ts: float
    q_kind: QKind
    method: Method
    Q: MatrixValue
    R: MatrixValue
    P0: MatrixValue
    x0: tuple[tuple[str, float | str], ...]
    note: str = ""
    x0_offset: tuple[tuple[str, float], ...] = ()

    def describe(self) -> dict[str, Any]:
        """The JSON form (``summary.json``, the estimates' Parquet metadata): the matrices as written."""
        return {
            "label": self.label,
            "outputs": list(self.outputs) if self.outputs else None,
            "Ts": self.Ts,
            "q_kind": self.q_kind,
            "method": self.method,
            "Q": matrix_json(self.Q),
            "R": matrix_json(self.R),
            "P0": matrix_json(self.P0),
            "x0": dict(self.x0),
            "x0_offset": dict(self.x0_offset),
            "note": self.note,
        }


@dataclass(frozen=True)
class AnalysisSpec:
    """The ``[analysis]`` and ``[monitor]`` tables.

    Attributes
    ----------
    window
        Study window, s, or ``None`` (the whole recording).
    zoom
        Zoom window of the synchronous-machine figures, s, or ``None``.
    reference
        Induction machine: the label of the filter whose estimates are the reference.
    settle
        Time after the start and after each unobservable span before samples count as observable, s.
    core_level, core_smoothing, core_min_duration
        The *cores* of the unobservable spans, where the metrics ask "is the error corrected?": the
        samples where the indicator (``omega - omega_O``, or the IM condition), averaged over a centred
        window of ``core_smoothing`` s, is below ``core_level`` rad/s in magnitude, for at least
        ``core_min_duration`` s.
    monitor
        Keyword arguments of :class:`driveobs.monitor.MonitorConfig` (without ``Ts``).
    start
        Time at which the filters start, s (the recording before it is not used; ``x0 = "measured"`` is read
        there), or ``None`` (the recording's start).
    """

    window: tuple[float, float] | None = None
    zoom: tuple[float, float] | None = None
    reference: str | None = None
    settle: float = 0.5
    core_level: float = 1.0
    core_smoothing: float = 0.01
    core_min_duration: float = 0.1
    monitor: dict[str, Any] = field(default_factory=dict)
    start: float | None = None


def matrix_json(values: MatrixValue) -> list[float] | list[list[float]]:
    """A diagonal as a list of numbers, a matrix as a list of rows (the form it was written in)."""
    if values and isinstance(values[0], tuple):
        return [[float(x) for x in r] for r in values]  # type: ignore[union-attr]
    return [float(x) for x in values]  # type: ignore[arg-type]
