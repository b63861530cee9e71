"""``driveobs estimate``: the paper's experimental analyses (section 6) on a recording, measured or simulated.

``driveobs estimate RECORDING --mapping MAP.toml --machine wrsm|im | --model-file M.toml --config EKF.toml
--out DIR`` reads the recording (:mod:`driveobs.io`; the mapping names the columns), runs the EKF(s) of the
configuration open loop over it (:func:`driveobs.estimation.run_ekf`), computes the observability
indicators (:func:`driveobs.monitor.monitor_recording` for synchronous machines; for the induction machine the
monitor's definitions with ``derivatives = "model"`` evaluated here, block by block, about five times faster
than the monitor, which also evaluates ``Delta_y2``: the same numbers, tested) and writes, like
``driveobs reproduce``:

- ``DIR/recording.parquet``: the recording as read (SI units, the model's symbols);
- ``DIR/<label>/estimates.parquet``: ``t``, every estimated state, ``P_<state>`` (its variance);
- ``DIR/indicators.parquet`` (from the measured signals, when the recording has every state) and
  ``DIR/<label>/indicators.parquet`` (from each filter's estimates);
- ``DIR/figures/*.png`` and ``DIR/summary.json`` (the read report, the tunings, the metrics, the stages'
  wall times and peak memory: ``read``, ``ekf:<label>``, ``indicators``, ``self-checks``, ``write``; the Parquet
  files are written by two threads while the figures are drawn, all within ``write``).

Self-checks (``summary.json``: ``consistency``, ``prediction``, ``truth``, ``warnings``, ``untrusted_filters``):
every filter's normalised innovation squared per window against its chi-square bounds
(:mod:`driveobs.estimation.consistency`), the posterior residual ``y - h(x_hat)`` against ``R`` and against the
measured signal itself (independent of the tuning: the paper's ``R = 1e10 I`` makes the chi-square tests blind),
the forward-Euler bias at the recording's sample time (``rho Ts / 2`` per time constant, with what RK4 would give),
and, where the recording carries true states, every estimate against them (RMS and largest error, angles
wrapped; figure ``truth_errors``). A filter whose model does not fit the recording is warned on stderr and in
the summary, and ``driveobs estimate`` exits with 1 (the outputs are written).

Synchronous machines (section 6.1, WRSM): measured versus estimated speed and position, the position error,
``omega - omega_O`` (the image of the determinant), and the same three on a zoom window (the paper's
[5 s, 7 s]). The summary gives the spans where the monitor raises "observability not guaranteed", the
position and speed errors there (at the start, at the end, the change: is the error corrected?), and the
position error binned by ``|omega - omega_O|`` (does it follow the relative speed?).

Induction machine (section 6.2): two EKFs, with and without the speed measured; the one with the speed is
the reference for the flux and the torque, as in the paper (neither is measured). Figures of the stator
voltages, the rotor fluxes, the load torque and the speed on the study window (the paper's [5 s, 15 s]),
and the indicator; the summary gives the differences between the two filters in the zero-stator-frequency
spans and where the machine is observable.

The EKF runs on the regular grid ``t_0 + k Ts``; logged time stamps may deviate from it within the
mapping's tolerance (the summary says by how much). A recording whose sample time is not the filter's is
refused. Errors are :class:`~driveobs.errors.DriveObsError` (the CLI prints one line, exit code 2);
nothing is written before every filter has run, and every file is written to a temporary name first.

The configuration (``--config EKF.toml``; without it the built-in configuration of the machine, shipped as
``driveobs/configs/<machine>.toml`` and printed by ``--print-config``, :func:`default_config`; for a machine
without one ``--print-config`` prints a template of its states and outputs, :func:`config_template`)::

    [analysis]
    start = 2.5               # s: the filters start here (x0 "measured" is read here); default: the start
    window = [5.0, 15.0]      # study window, s (default: the whole recording; clipped to it, with a note)
    zoom = [5.0, 7.0]         # synchronous machines: the zoomed figures
    reference = "with-speed"  # induction machine: the filter whose flux and torque are the reference
    settle = 0.5              # s after the start and after each unobservable span before "observable"
    core_level = 1.0          # rad/s: the cores of the unobservable spans (see AnalysisSpec)
    core_smoothing = 0.01     # s
    core_min_duration = 0.1   # s

    [monitor]                 # driveobs.monitor.MonitorConfig (derivatives, threshold, release, tau,
                              # injection_frequency, window, window_threshold, window_release)
    threshold = 6.283185307179586
    tau = 0.02

    [[filter]]
    label = "ekf"
    outputs = ["i_sa", "i_sb", "i_f"]   # measured outputs (default: the model's)
    Ts = 1e-4
    q_kind = "discrete"                 # or "continuous" (Q_d = Q Ts)
    method = "euler"                    # or "rk4"
    Q = [1.0, 1.0, 1.0, 200.0, 5.0]     # a diagonal, or a full matrix as a list of rows
    R = [1.0, 1.0, 1.0]
    P0 = [1.0, 1.0, 1.0, 100.0, 10.0]
    x0 = { i_sa = "measured", i_sb = "measured", i_f = "measured", omega = 0.0, theta = 0.0 }
    x0_offset = { theta = 1.0 }         # optional: added to x0 (the measured value plus an offset)

    [paper]                   # optional: the paper's own tuning, shown side by side in the summary
    note = "..."

Every key is checked where it is read (type, sign, square matrices, unknown keys; a TOML date-time is
refused with the file, the table and the key); filter labels name folders and are checked with
:func:`driveobs.names.check_label`. The output folder is checked before the recording is read
(:func:`driveobs.outdir.check_output_folder`: not a file, writable, and no input file among the outputs).
The model's parameter values come from the library or the model file, ``--params FILE.toml`` and
``--param NAME=VALUE`` (:mod:`driveobs.params`); ``summary.json`` lists every value used with its unit and
source (``parameters``) and says when the library's (paper appendix) values are used. Where an indicator is
undefined (NaN) is said once, in ``summary.json`` (``undefined_indicators``, with the time spans).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import itertools
import json
import math
import os
import sys
import time
import tomllib
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import DriveObsError, EstimateError
from ..estimation import EKFConfig, Estimate, run_ekf
from ..flux import InductionRoles
from ..frames import wrap_angle
from ..io import ReadReport, RecordingMapping, read_recording_report
from ..jsonfile import json_safe, write_json
from ..model import Model
from ..modelfile import load_model
from ..names import check_identifier, check_label, check_text
from ..outdir import check_output_folder
from ..recording import Recording, span_slice, stack, write_parquet
from ..report.figures import Line, time_figure
from ..report.metrics import finite_max_abs, finite_rms

if TYPE_CHECKING:
    from ..monitor import MonitorConfig

__all__ = [
    "AnalysisSpec",
    "EstimateConfig",
    "EstimateError",
    "FilterSpec",
    "add_arguments",
    "default_config",
    "estimate",
    "run",
]

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------------------------- config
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
    q_kind: str
    method: str
    Q: tuple[Any, ...]
    R: tuple[Any, ...]
    P0: tuple[Any, ...]
    x0: tuple[tuple[str, float | str], ...]
    note: str = ""
    x0_offset: tuple[tuple[str, float], ...] = ()

    def describe(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "outputs": list(self.outputs) if self.outputs else None,
            "Ts": self.Ts,
            "q_kind": self.q_kind,
            "method": self.method,
            "Q": list(self.Q),
            "R": list(self.R),
            "P0": list(self.P0),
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


@dataclass(frozen=True)
class EstimateConfig:
    """A configuration file of ``driveobs estimate`` (see the module docstring).

    Attributes
    ----------
    source
        Where it comes from, for messages.
    analysis
        Windows, reference, monitor.
    filters
        The EKFs, in order.
    paper
        The ``[paper]`` table (the paper's tuning and a note), copied into the summary.
    machine
        The ``machine`` key of ``[analysis]`` (the library model the file is written for), or ``None``.
    """

    source: str
    analysis: AnalysisSpec
    filters: tuple[FilterSpec, ...]
    paper: dict[str, Any] = field(default_factory=dict)
    machine: str | None = None

    @classmethod
    def from_toml(cls, text: str, *, source: str = "<config>") -> EstimateConfig:
        """Parse a configuration file's text (errors name the file and the key)."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise EstimateError(f"{source}: not valid TOML ({exc})") from None
        return _parse_config(data, source)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> EstimateConfig:
        p = Path(path)
        if not p.is_file():
            raise EstimateError(f"{p}: no such configuration file")
        if p.stat().st_size > _MAX_CONFIG_BYTES:
            raise EstimateError(f"{p}: larger than {_MAX_CONFIG_BYTES} bytes; a configuration is a short file")
        try:
            text = p.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise EstimateError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        except OSError as exc:
            raise EstimateError(f"{p}: cannot be read ({exc.strerror or exc})") from None
        return cls.from_toml(text, source=str(p))


#: the largest configuration file read (a configuration is a few tables; full Q matrices of 100 states fit)
_MAX_CONFIG_BYTES = 1 << 20


def _number(source: str, where: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise EstimateError(f"{source}: {where}: expected a number, got {_kind(value)} {_shown(value)}")
    try:
        x = float(value)
    except OverflowError:
        raise EstimateError(f"{source}: {where}: the number is too large") from None
    if not math.isfinite(x):
        raise EstimateError(f"{source}: {where}: expected a finite number, got {value!r}")
    if positive and not x > 0:
        raise EstimateError(f"{source}: {where}: must be positive, got {value!r}")
    if nonnegative and not x >= 0:
        raise EstimateError(f"{source}: {where}: must not be negative, got {value!r}")
    return x


def _kind(value: Any) -> str:
    """The TOML type of a value, for messages (a TOML date-time is a ``datetime``)."""
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "an array",
        dict: "a table",
    }.get(type(value), f"a TOML {type(value).__name__}")


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _string(source: str, where: str, value: Any, *, choices: Sequence[str] = ()) -> str:
    if not isinstance(value, str):
        raise EstimateError(f"{source}: {where}: expected a string, got {_kind(value)} {_shown(value)}")
    if choices and value not in choices:
        raise EstimateError(f"{source}: {where}: one of {', '.join(repr(c) for c in choices)}, got {_shown(value)}")
    return check_text(value, f"{source}: {where}")


def _plain(source: str, where: str, value: Any, depth: int = 0) -> Any:
    """``value`` if it holds only strings, numbers, booleans, arrays and tables (a TOML date-time cannot go
    into ``summary.json``): the free ``[paper]`` table is copied into the summary."""
    if depth > 8:
        raise EstimateError(f"{source}: {where}: nested too deeply")
    if isinstance(value, dict):
        return {
            check_text(k, f"{source}: {where}"): _plain(source, f"{where}.{k}", v, depth + 1) for k, v in value.items()
        }
    if isinstance(value, list):
        return [_plain(source, f"{where}[{i}]", v, depth + 1) for i, v in enumerate(value)]
    if isinstance(value, str):
        return check_text(value, f"{source}: {where}")
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)):
        return _number(source, where, value)
    raise EstimateError(
        f"{source}: {where}: {_kind(value)} is not allowed here (strings, numbers, booleans, arrays and tables only)"
    )


def _span(source: str, where: str, value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    if not (isinstance(value, list) and len(value) == 2):
        raise EstimateError(f"{source}: {where}: expected [t0, t1] in s, got {_shown(value)}")
    a, b = (_number(source, where, v) for v in value)
    if b <= a:
        raise EstimateError(f"{source}: {where}: the end {b!r} s is not after the start {a!r} s")
    return a, b


def _check_keys(source: str, where: str, table: Mapping[str, Any], allowed: Sequence[str]) -> None:
    extra = sorted(set(table) - set(allowed))
    if extra:
        key = extra[0] if extra[0].isascii() and extra[0].replace("_", "a").isalnum() else _shown(extra[0])
        raise EstimateError(f"{source}: [{where}] {key}: unknown key (allowed: {', '.join(allowed)})")


def _matrix(source: str, where: str, value: Any) -> tuple[Any, ...]:
    """A diagonal (list of numbers) or a square matrix (list of rows of equal length)."""
    if not isinstance(value, list) or not value:
        raise EstimateError(f"{source}: {where}: expected a list (diagonal) or a list of rows, got {_shown(value)}")
    if any(isinstance(r, list) for r in value):
        if not all(isinstance(r, list) for r in value):
            raise EstimateError(f"{source}: {where}: mixes numbers and rows; give a diagonal or a list of rows")
        n = len(value)
        for i, r in enumerate(value):
            if len(r) != n:
                raise EstimateError(
                    f"{source}: {where}: row {i + 1} has {len(r)} entries; a matrix of {n} rows needs "
                    f"{n} in each (square)"
                )
        return tuple(
            tuple(_number(source, f"{where}[{i}][{j}]", v) for j, v in enumerate(r)) for i, r in enumerate(value)
        )
    return tuple(_number(source, f"{where}[{i}]", v) for i, v in enumerate(value))


def _state_table(source: str, where: str, value: Any, *, measured: bool) -> list[tuple[str, float | str]]:
    """``{state = value}`` (with ``measured``, a value may be ``"measured"``); names are identifiers."""
    if not isinstance(value, dict):
        raise EstimateError(f"{source}: {where}: expected a table state = value, got {_kind(value)}")
    items: list[tuple[str, float | str]] = []
    for name, v in value.items():
        check_identifier(name, f"{source}: {where}")
        if measured and v == "measured":
            items.append((name, "measured"))
        elif isinstance(v, str):
            alt = ' or "measured"' if measured else ""
            raise EstimateError(f"{source}: {where}.{name}: expected a number{alt}, got {_shown(v)}")
        else:
            items.append((name, _number(source, f"{where}.{name}", v)))
    return items


_FILTER_KEYS = ("label", "outputs", "Ts", "q_kind", "method", "Q", "R", "P0", "x0", "x0_offset", "note")
_ANALYSIS_KEYS = (
    "machine",
    "window",
    "zoom",
    "reference",
    "settle",
    "start",
    "core_level",
    "core_smoothing",
    "core_min_duration",
    "description",
)
_MONITOR_NUMBERS = (
    "omega_c",
    "zeta",
    "threshold",
    "release",
    "tau",
    "injection_frequency",
    "window",
    "window_threshold",
    "window_release",
)


def _parse_config(data: dict[str, Any], source: str) -> EstimateConfig:
    _check_keys(source, "top level", data, ("analysis", "monitor", "filter", "paper"))
    an = data.get("analysis", {})
    if not isinstance(an, dict):
        raise EstimateError(f"{source}: [analysis] must be a table")
    _check_keys(source, "analysis", an, _ANALYSIS_KEYS)
    mon = data.get("monitor", {})
    if not isinstance(mon, dict):
        raise EstimateError(f"{source}: [monitor] must be a table")
    _check_keys(source, "monitor", mon, ("derivatives", *_MONITOR_NUMBERS))
    monitor: dict[str, Any] = {}
    for key, v in mon.items():
        if key == "derivatives":
            monitor[key] = _string(source, "[monitor] derivatives", v, choices=("filter", "model"))
        else:
            monitor[key] = _number(source, f"[monitor] {key}", v, positive=True)
    for key in ("machine", "description"):
        if key in an:
            _string(source, f"[analysis] {key}", an[key])
    reference = an.get("reference")
    if reference is not None:
        reference = _string(source, "[analysis] reference", reference)
    start = an.get("start")
    analysis = AnalysisSpec(
        window=_span(source, "[analysis] window", an.get("window")),
        zoom=_span(source, "[analysis] zoom", an.get("zoom")),
        reference=reference,
        settle=_number(source, "[analysis] settle", an.get("settle", 0.5), nonnegative=True),
        core_level=_number(source, "[analysis] core_level", an.get("core_level", 1.0), positive=True),
        core_smoothing=_number(source, "[analysis] core_smoothing", an.get("core_smoothing", 0.01), positive=True),
        core_min_duration=_number(
            source, "[analysis] core_min_duration", an.get("core_min_duration", 0.1), positive=True
        ),
        monitor=monitor,
        start=None if start is None else _number(source, "[analysis] start", start),
    )
    filters_data = data.get("filter")
    if not isinstance(filters_data, list) or not filters_data:
        raise EstimateError(f"{source}: no [[filter]] table: describe at least one EKF")
    filters: list[FilterSpec] = []
    for k, f in enumerate(filters_data):
        where = f"[[filter]] #{k + 1}"
        if not isinstance(f, dict):
            raise EstimateError(f"{source}: {where} must be a table")
        _check_keys(source, where, f, _FILTER_KEYS)
        if "label" not in f:
            raise EstimateError(f"{source}: {where} label: missing (it names the results folder DIR/<label>)")
        label = check_label(f["label"], f"{source}: {where} label")
        where = f"[[filter]] {label!r}"
        if any(x.label.lower() == label.lower() for x in filters):
            raise EstimateError(f"{source}: {where}: two filters have this label")
        for key in ("Ts", "Q", "R", "P0", "x0"):
            if key not in f:
                raise EstimateError(f"{source}: {where} {key}: missing")
        outputs = f.get("outputs")
        if outputs is not None:
            if not isinstance(outputs, list) or not outputs:
                raise EstimateError(
                    f"{source}: {where} outputs: expected a list of output names, got {_shown(outputs)}"
                )
            for o in outputs:
                check_identifier(o, f"{source}: {where} outputs")
            if len(set(outputs)) != len(outputs):
                raise EstimateError(f"{source}: {where} outputs: an output is listed twice")
        x0 = f["x0"]
        if isinstance(x0, list):
            x0_items: list[tuple[str, float | str]] = [
                (f"#{j}", _number(source, f"{where} x0[{j}]", v)) for j, v in enumerate(x0)
            ]
        elif isinstance(x0, dict):
            x0_items = _state_table(source, f"{where} x0", x0, measured=True)
        else:
            raise EstimateError(f"{source}: {where} x0: expected a list (state order) or a table state = value")
        offset = _state_table(source, f"{where} x0_offset", f.get("x0_offset", {}), measured=False)
        q_kind = _string(source, f"{where} q_kind", f.get("q_kind", "discrete"), choices=("discrete", "continuous"))
        method = _string(source, f"{where} method", f.get("method", "euler"), choices=("euler", "rk4"))
        filters.append(
            FilterSpec(
                label=label,
                outputs=tuple(outputs) if outputs else None,
                Ts=_number(source, f"{where} Ts", f["Ts"], positive=True),
                q_kind=q_kind,
                method=method,
                Q=_matrix(source, f"{where} Q", f["Q"]),
                R=_matrix(source, f"{where} R", f["R"]),
                P0=_matrix(source, f"{where} P0", f["P0"]),
                x0=tuple(x0_items),
                note=_string(source, f"{where} note", f.get("note", "")),
                x0_offset=tuple((n, float(v)) for n, v in offset),
            )
        )
    if analysis.reference is not None and analysis.reference not in [f.label for f in filters]:
        raise EstimateError(
            f"{source}: [analysis] reference: no filter labelled {analysis.reference!r} "
            f"(filters: {', '.join(f.label for f in filters)})"
        )
    paper = data.get("paper", {})
    if not isinstance(paper, dict):
        raise EstimateError(f"{source}: [paper] must be a table")
    paper = _plain(source, "[paper]", paper)
    machine = an.get("machine")
    return EstimateConfig(source, analysis, tuple(filters), dict(paper), machine if isinstance(machine, str) else None)


# ---------------------------------------------------------------------------------------------- defaults
#: the paper's section-6 tunings, verbatim
PAPER_WRSM = {"Ts": 1e-4, "Q": [1e10, 1e10, 0.02, 2.0, 1e-8], "R": [1e8, 1e8, 1.0]}
PAPER_IM = {
    "Ts": 5e-5,
    "Q": [1e5, 1e5, 1e-3, 1e-3, 1e4, 1e4],
    "R_with_speed": [1e10, 1e10, 1e5],
    "R_without_speed": [1e10, 1e10],
}


def _config_files() -> dict[str, Any]:
    """Machine name -> the shipped configuration file (package data ``driveobs/configs/<machine>.toml``)."""
    from importlib.resources import files

    folder = files("driveobs") / "configs"
    return {f.name.removesuffix(".toml"): f for f in folder.iterdir() if f.name.endswith(".toml")}


def builtin_machines() -> tuple[str, ...]:
    """The library machines with a built-in configuration (variants with the same states share one)."""
    return tuple(sorted(_config_files()))


def _config_key(machine: str) -> str | None:
    key = machine.strip().lower().replace("-", "_")
    have = _config_files()
    for k in (key, key.removesuffix("_paper"), key.removesuffix("_paper").removesuffix("_speed")):
        if k in have:
            return k
    return None


def default_config(machine: str) -> EstimateConfig:
    """The built-in configuration of ``driveobs estimate --machine NAME`` without ``--config``.

    Read from the shipped file ``driveobs/configs/<machine>.toml`` (``--print-config`` prints it). WRSM: the
    paper's section-5.1 tuning of the same EKF at the section-6.1 sample time (the section-6.1 matrices are
    kept in ``[paper]``; ``examples/configs/wrsm-6.1-paper.toml`` runs them). IM (also ``im_speed``): the
    paper's section-6.2 tuning and study window. HESM, IPMSM, SPMSM, SyRM: the WRSM's tuning per state, a
    starting point. Variants ``*_paper`` use their machine's file. Other machines: a clear error with the
    form of the file to write (:func:`config_template`).
    """
    key = _config_key(machine)
    if key is None:
        raise EstimateError(
            f"no built-in configuration for the machine {machine!r} (there is one for "
            f"{', '.join(builtin_machines())}): write one and give --config EKF.toml; "
            f"'driveobs estimate --machine {machine} --print-config' prints a template for its "
            "states and outputs"
        )
    text = _config_files()[key].read_text(encoding="utf-8")
    return EstimateConfig.from_toml(text, source=f"built-in configuration for {key}")


def config_template(model: Model) -> str:
    """The form of a configuration file for ``model``: its states and outputs in order, every value to be
    chosen (``Q``, ``R``, ``P0`` are written as ``nan``, which the parser refuses, so that the file cannot run
    before the user has tuned it)."""
    n, ny = len(model.state_names), len(model.output_names)
    units = {v.name: v.unit for v in model.states}
    states = ", ".join(f"{s} ({units[s] or '1'})" for s in model.state_names)
    x0 = ", ".join(f'{s} = "measured"' for s in model.state_names)
    return "\n".join(
        [
            f"# driveobs estimate: configuration for the model {model.name!r} -- replace every nan before running",
            f"# states, in the order of Q and P0: {states}",
            f"# outputs, in the order of R: {', '.join(model.output_names)}",
            "[analysis]",
            'settle = 0.5              # s after the start and after each unobservable span before "observable"',
            '# start = 0.0             # s: the filters start here (x0 "measured" is read here)',
            "",
            "[[filter]]",
            'label = "ekf"',
            f"outputs = [{', '.join(repr(o).replace(chr(39), chr(34)) for o in model.output_names)}]",
            "Ts = nan                  # s: the recording's sample time",
            'q_kind = "discrete"       # Q per sample, or "continuous" (a spectral density, Q_d = Q Ts)',
            'method = "euler"          # or "rk4"',
            f"Q = [{', '.join(['nan'] * n)}]",
            f"R = [{', '.join(['nan'] * ny)}]",
            f"P0 = [{', '.join(['nan'] * n)}]",
            f"x0 = {{ {x0} }}   # a number where the recording has no such channel",
            "# x0_offset = { theta = 0.5 }   # added to x0 (e.g. a position error to test convergence)",
            "",
        ]
    )


# ---------------------------------------------------------------------------------------------- stages
def _peak_rss() -> int | None:
    """Peak resident memory of this process since the last reset, bytes (Linux ``VmHWM``)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _reset_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


class _Stages:
    """Wall time, CPU time (all threads) and peak memory of each stage of a run (the peak is per stage where
    Linux lets us reset it)."""

    def __init__(self) -> None:
        self.items: list[dict[str, Any]] = []

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        reset = _reset_peak()
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            peak = _peak_rss()
            self.items.append(
                {
                    "stage": name,
                    "wall_s": time.perf_counter() - t0,
                    "cpu_s": time.process_time() - c0,
                    "peak_rss_bytes": peak,
                    "peak_is_per_stage": reset,
                }
            )


# ---------------------------------------------------------------------------------------------- running
@dataclass(frozen=True, eq=False)
class _Filter:
    spec: FilterSpec
    model: Model
    config: EKFConfig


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


def _x0(spec: FilterSpec, model: Model, rec: Recording, source: str) -> list[float]:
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


def _matrix_value(values: tuple[Any, ...]) -> Any:
    return [list(r) for r in values] if values and isinstance(values[0], tuple) else list(values)


def _prepare(base: Model, config: EstimateConfig, rec: Recording, report: ReadReport | None) -> list[_Filter]:
    models = [_filter_model(base, spec, config.source) for spec in config.filters]
    _check_channels(rec, list(zip(config.filters, models, strict=True)), report)
    out = []
    for spec, model in zip(config.filters, models, strict=True):
        where = f"{config.source}: [[filter]] {spec.label!r}"
        x0 = _x0(spec, model, rec, config.source)
        try:
            cfg = EKFConfig(
                Q=_matrix_value(spec.Q),
                R=_matrix_value(spec.R),
                P0=_matrix_value(spec.P0),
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
        out.append(_Filter(spec, model, cfg))
    return out


def _check_channels(rec: Recording, filters: Sequence[tuple[FilterSpec, Model]], report: ReadReport | None) -> None:
    src = report.path if report else "the recording"
    for spec, model in filters:
        for kind, names, vars_ in (("input", model.input_names, model.inputs), ("output", model.output_names, None)):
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


# ---------------------------------------------------------------------------------------------- metrics
def _clip_window(span: tuple[float, float] | None, t: FloatArray, what: str, notes: list[str]) -> tuple[float, float]:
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


def _observable_mask(
    t: FloatArray, spans: Sequence[tuple[float, float]], settle: float, window: tuple[float, float]
) -> NDArray[np.bool_]:
    """Samples in ``window``, out of every span, at least ``settle`` after the start and after every span."""
    mask = np.zeros(t.shape, dtype=bool)
    mask[span_slice(t, max(window[0], float(t[0]) + settle), window[1])] = True
    for a, b in spans:
        mask[span_slice(t, a, b + settle)] = False
    return mask


def _cores(t: FloatArray, q: FloatArray, spec: AnalysisSpec, window: tuple[float, float]) -> list[tuple[float, float]]:
    """Spans where ``|q|`` averaged over ``spec.core_smoothing`` s is below ``spec.core_level``, at least
    ``spec.core_min_duration`` long, within ``window`` (see :class:`AnalysisSpec`)."""
    from scipy.ndimage import uniform_filter1d

    Ts = float(t[1] - t[0])
    size = 2 * max(0, round(spec.core_smoothing / Ts / 2)) + 1
    # the mean of the defined samples only: an undefined indicator is not a zero one (NaN where none is defined)
    qq = np.asarray(q, dtype=np.float64)
    ok = np.isfinite(qq)
    total = uniform_filter1d(np.where(ok, qq, 0.0), size, mode="nearest")
    count = uniform_filter1d(ok.astype(np.float64), size, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0.5 / size, total / count, np.nan)
    below = (np.abs(mean) < spec.core_level) & (t >= window[0]) & (t <= window[1])
    edges = np.diff(np.concatenate([[0], below.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [
        (float(t[a]), float(t[b])) for a, b in zip(starts, ends, strict=True) if t[b] - t[a] >= spec.core_min_duration
    ]


def _value_at(t: FloatArray, v: FloatArray, at: float) -> float:
    k = int(np.clip(np.searchsorted(t, at), 0, t.size - 1))
    return float(v[k])


# ---------------------------------------------------------------------------------------------- analysis
@dataclass
class _Run:
    """Everything computed before anything is written."""

    rec: Recording
    report: ReadReport | None
    filters: list[_Filter]
    estimates: dict[str, Estimate]
    kind: str
    indicators: dict[str, dict[str, FloatArray]]
    indicator_units: dict[str, str]
    flags: dict[str, Any]
    summary: dict[str, Any]
    figures: list[tuple[str, Callable[[Path], Path]]]


def _machine_kind(model: Model) -> str:
    """The monitor's machine kind (:func:`driveobs.monitor.machine_kind`), ``"generic"`` for any other model."""
    from ..monitor import MonitorError, machine_kind

    try:
        return machine_kind(model)
    except MonitorError:
        return "generic"


def _monitor_config(config: EstimateConfig, Ts: float) -> MonitorConfig:
    from ..monitor import MonitorConfig

    try:
        return MonitorConfig(Ts=Ts, **config.analysis.monitor)
    except (TypeError, DriveObsError) as exc:
        raise EstimateError(f"{config.source}: [monitor]: {exc}") from None


def _spans_in(spans: Sequence[Sequence[float]], window: tuple[float, float]) -> list[tuple[float, float]]:
    return [(float(a), float(b)) for a, b in spans if b >= window[0] and a <= window[1]]


def _synchronous(
    run: _Run,
    config: EstimateConfig,
    window: tuple[float, float],
    zoom: tuple[float, float] | None,
    Ts: float,
    mcfg: MonitorConfig,
) -> None:
    """The synchronous machine's analysis: indicators and flags (the monitor, from the measured states when
    the recording has them and along each filter's estimates), error metrics against the measured position
    and speed (whole window, observable part, unobservable cores, by relative speed, zoom), figures."""
    from ..monitor import monitor_recording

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
    spans = _spans_in(run.flags[source]["spans"], window)
    q = run.indicators[source]["omega_minus_omega_O"]
    cores = _cores(t, q, config.analysis, window)
    metrics: dict[str, Any] = {
        "indicator_source": source,
        "unobservable_spans": [list(s) for s in spans],
        "unobservable_cores": [list(c) for c in cores],
    }
    per_filter: dict[str, Any] = {}
    if "theta" in rec and "omega" in rec:
        for f in run.filters:
            per_filter[f.spec.label] = _sm_errors(
                rec, run.estimates[f.spec.label], q, spans, cores, config.analysis, window, zoom
            )
    metrics["filters"] = per_filter
    run.summary["metrics"] = metrics
    run.figures.extend(_sm_figures(run, window, zoom, spans, measured))
    run.summary["units"] = {"theta": "rad", "omega": "rad/s"}


def _sm_errors(
    rec: Recording,
    e: Estimate,
    q: FloatArray,
    spans: Sequence[tuple[float, float]],
    cores: Sequence[tuple[float, float]],
    analysis: AnalysisSpec,
    window: tuple[float, float],
    zoom: tuple[float, float] | None,
) -> dict[str, Any]:
    """The position and speed errors of one filter against the measured ones: in the window, where observable,
    in each unobservable core, binned by ``|omega - omega_O|`` (``q``), and on the zoom."""
    t = rec.t
    e_th = wrap_angle(e.state("theta") - rec["theta"])
    e_w = e.state("omega") - rec["omega"]
    inw = (t >= window[0]) & (t <= window[1])
    obs = _observable_mask(t, spans, analysis.settle, window)
    out: dict[str, Any] = {
        "window": {
            "t": list(window),
            "theta_error_rms": finite_rms(e_th[inw]),
            "theta_error_max": finite_max_abs(e_th[inw]),
            "omega_error_rms": finite_rms(e_w[inw]),
            "omega_error_max": finite_max_abs(e_w[inw]),
        },
        "observable": {
            "theta_error_rms": finite_rms(e_th[obs]),
            "omega_error_rms": finite_rms(e_w[obs]),
            "samples": int(obs.sum()),
        },
    }
    span_rows = []
    for a, b in cores:
        sm = span_slice(t, a, b)
        th0, th1 = _value_at(t, e_th, a), _value_at(t, e_th, b)
        span_rows.append(
            {
                "t": [a, b],
                "duration": b - a,
                "theta_error_start": th0,
                "theta_error_end": th1,
                "theta_error_change": float(wrap_angle(np.array(th1 - th0))),
                "theta_error_mean_abs": float(np.mean(np.abs(e_th[sm]))),
                "theta_error_min_abs": float(np.min(np.abs(e_th[sm]))),
                "omega_error_rms": finite_rms(e_w[sm]),
                "omega_minus_omega_O_rms": finite_rms(q[sm]),
            }
        )
    out["unobservable_cores"] = span_rows
    # does the position error follow omega - omega_O? RMS of the error binned by |omega - omega_O|
    edges = [0.0, 2.0, 10.0, 30.0, math.inf]
    aq = np.abs(q)
    settled = inw & (t >= t[0] + analysis.settle)
    bins = []
    for lo, hi in itertools.pairwise(edges):
        sel = settled & (aq >= lo) & (aq < hi)
        bins.append(
            {
                "abs_omega_minus_omega_O": [lo, hi if math.isfinite(hi) else None],
                "samples": int(sel.sum()),
                "theta_error_rms": finite_rms(e_th[sel]),
                "omega_error_rms": finite_rms(e_w[sel]),
            }
        )
    out["theta_error_by_relative_speed"] = bins
    if zoom is not None:
        zm = (t >= zoom[0]) & (t <= zoom[1])
        out["zoom"] = {
            "t": list(zoom),
            "theta_error_rms": finite_rms(e_th[zm]),
            "theta_error_max": finite_max_abs(e_th[zm]),
            "omega_error_rms": finite_rms(e_w[zm]),
            "omega_minus_omega_O_rms": finite_rms(q[zm]),
        }
    return out


def _sm_figures(
    run: _Run,
    window: tuple[float, float],
    zoom: tuple[float, float] | None,
    spans: Sequence[tuple[float, float]],
    measured: bool,
) -> list[tuple[str, Callable[[Path], Path]]]:
    """The figures of the synchronous analysis (the paper's figures omega_est_exp_wrsm, theta_exp_wrsm,
    theta_er_exp_wrsm, omega_o_exp_wrsm and the zoom omega_er_exp_6_wrsm, theta_er_exp_6_wrsm, omega_o_6_wrsm;
    plus the dq currents i_dqf_exp_wrsm), to be drawn once everything has run."""
    rec, t, est = run.rec, run.rec.t, run.estimates
    colours = ["tab:blue", "tab:red", "tab:green", "tab:purple"]

    def lines_speed() -> list[Line]:
        out = [Line(t, rec["omega"], r"$\omega$ measured", "black", width=1.4)] if "omega" in rec else []
        out += [
            Line(t, est[f.spec.label].state("omega"), rf"$\hat\omega$ ({f.spec.label})", colours[k % 4], "--")
            for k, f in enumerate(run.filters)
        ]
        return out

    def lines_theta() -> list[Line]:
        if "theta" not in rec:
            return [
                Line(
                    t,
                    est[f.spec.label].state("theta"),
                    rf"$\hat\theta$ ({f.spec.label})",
                    colours[k % 4],
                    "--",
                    wrapped=True,
                )
                for k, f in enumerate(run.filters)
            ]
        shown = np.mod(rec["theta"], 2 * math.pi)
        out = [Line(t, shown, r"$\theta$ measured", "black", width=1.4, breaks=True)]
        # each estimate is drawn as the same angle taken within pi of the measured one (no wrap noise)
        out += [
            Line(
                t,
                shown + wrap_angle(est[f.spec.label].state("theta") - rec["theta"]),
                rf"$\hat\theta$ ({f.spec.label}), within $\pi$ of the measured",
                colours[k % 4],
                "--",
                breaks=True,
            )
            for k, f in enumerate(run.filters)
        ]
        return out

    def lines_error(state: str, symbol: str) -> list[Line]:
        if state not in rec:
            return []
        out = []
        for k, f in enumerate(run.filters):
            err = est[f.spec.label].state(state) - rec[state]
            if state == "theta":
                err = wrap_angle(err)
            out.append(Line(t, err, rf"{symbol} error ({f.spec.label})", colours[k % 4]))
        return out

    def lines_q() -> list[Line]:
        out = []
        for k, f in enumerate(run.filters):
            out.append(
                Line(
                    t,
                    run.indicators[f.spec.label]["omega_minus_omega_O"],
                    rf"$\hat\omega - \hat\omega_\mathcal{{O}}$ ({f.spec.label} estimates)",
                    colours[k % 4],
                    "-",
                    width=0.6,
                )
            )
        if measured:
            out.append(
                Line(
                    t,
                    run.indicators["measured"]["omega_minus_omega_O"],
                    r"$\omega - \omega_\mathcal{O}$ (measured signals)",
                    "black",
                    width=1.0,
                    zorder=3.0,
                )
            )
        return out

    shade_label = "observability not guaranteed (flag)"
    ylab_w, ylab_th = r"speed $\omega$ (rad/s, electrical)", r"position $\theta$ (rad, electrical, mod $2\pi$)"
    ylab_eth, ylab_ew = r"position error $\hat\theta - \theta$ (rad)", r"speed error $\hat\omega - \omega$ (rad/s)"
    ylab_q = r"$\omega - \omega_\mathcal{O}$ (rad/s)"
    figs: list[tuple[str, Callable[[Path], Path]]] = []

    def add(name: str, title: str, panels: list[tuple[str, list[Line]]], span: tuple[float, float]) -> None:
        panels = [p for p in panels if p[1]]
        if panels:
            figs.append(
                (
                    name,
                    functools.partial(
                        time_figure, title=title, panels=panels, span=span, shade=spans, shade_label=shade_label
                    ),
                )
            )

    if measured:
        i_d = run.indicators["measured"]["i_sd"]
        i_q = run.indicators["measured"]["i_sq"]
        cur = [Line(t, i_d, r"$i_{sd}$", "tab:blue"), Line(t, i_q, r"$i_{sq}$", "tab:orange")]
        if "i_f" in rec:
            cur.append(Line(t, rec["i_f"], r"$i_f$", "tab:green"))
        add(
            "currents_dq",
            "Measured currents in the dq frame (measured position; paper figure i_dqf_exp_wrsm)",
            [(r"current (A)", cur)],
            window,
        )
    add(
        "speed",
        "Rotor speed, measured and estimated (paper figure omega_est_exp_wrsm)",
        [(ylab_w, lines_speed())],
        window,
    )
    add(
        "position",
        "Rotor position, measured and estimated (paper figure theta_exp_wrsm)",
        [(ylab_th, lines_theta())],
        window,
    )
    add(
        "position_error",
        "Position estimation error (paper figure theta_er_exp_wrsm)",
        [(ylab_eth, lines_error("theta", r"$\theta$"))],
        window,
    )
    add(
        "omega_minus_omega_O",
        "Rotor speed minus the observability vector's (paper figure omega_o_exp_wrsm)",
        [(ylab_q, lines_q())],
        window,
    )
    if zoom is not None:
        z = f"[{zoom[0]:g} s, {zoom[1]:g} s]"
        add(
            "zoom_speed_error",
            f"Speed estimation error on {z} (paper figure omega_er_exp_6_wrsm)",
            [(ylab_ew, lines_error("omega", r"$\omega$"))],
            zoom,
        )
        add(
            "zoom_position_error",
            f"Position estimation error on {z} (paper figure theta_er_exp_6_wrsm)",
            [(ylab_eth, lines_error("theta", r"$\theta$"))],
            zoom,
        )
        add(
            "zoom_omega_minus_omega_O",
            f"Rotor speed minus the observability vector's on {z} (paper figure omega_o_6_wrsm)",
            [(ylab_q, lines_q())],
            zoom,
        )
        add(
            "zoom",
            f"Estimation errors and omega - omega_O on {z} (the paper's figure on [5 s, 7 s])",
            [
                (ylab_ew, lines_error("omega", r"$\omega$")),
                (ylab_eth, lines_error("theta", r"$\theta$")),
                (ylab_q, lines_q()),
            ],
            zoom,
        )
    return figs


def _induction(run: _Run, config: EstimateConfig, window: tuple[float, float], Ts: float, mcfg: MonitorConfig) -> None:
    """The induction machine's analysis: indicators (along each filter's estimates, the flag and the voltage
    frequency from the reference filter; from the measured states too when the recording has them), each
    filter's difference to the reference filter (window, observable part, zero-frequency cores), figures."""
    rec, t = run.rec, run.rec.t
    est = run.estimates
    ref = config.analysis.reference or run.filters[0].spec.label
    if ref not in est:
        raise EstimateError(f"{config.source}: [analysis] reference {ref!r} is not a filter")
    for f in run.filters:  # the flag (and the voltage frequency) of the reference only: its spans are used
        is_ref = f.spec.label == ref
        ind, flag = _im_indicators(f.model, est[f.spec.label], rec, mcfg, voltage=is_ref, flag=is_ref)
        run.indicators[f.spec.label] = ind
        if flag is not None:
            run.flags[f.spec.label] = flag
    # from the measured signals too, as for the synchronous machines, when the recording carries every state
    # (simulated data, a bench with sensors): the "measured" indicators and their flag
    base = next(f.model for f in run.filters if f.spec.label == ref)
    if all(s in rec for s in base.state_names):
        truth = Estimate(
            t=t,
            x_hat=np.stack([rec[s] for s in base.state_names], axis=1),
            P_diag=np.zeros((t.size, base.n)),
            state_names=base.state_names,
            label="measured",
        )
        ind, flag = _im_indicators(base, truth, rec, mcfg, voltage=True, flag=True)
        run.indicators["measured"] = ind
        if flag is not None:
            run.flags["measured"] = {**flag, "source": "recording states"}
    from ..monitor import INDICATOR_UNITS

    run.indicator_units.update({k: INDICATOR_UNITS[k] for k in run.indicators[ref]})
    spans = _spans_in(run.flags[ref]["spans"], window)
    cores = _cores(t, run.indicators[ref]["condition"], config.analysis, window)
    r = est[ref]
    roles = base.flux
    if not isinstance(roles, InductionRoles):
        raise EstimateError(
            f"{config.source}: the induction machine's analysis needs the roles of the model "
            f'{base.name!r} ([flux] kind = "induction")'
        )
    fa, fb = roles.rotor_flux
    speed = roles.speed
    loads = tuple(n for n in base.state_names if n not in roles.role_names)  # the load (resistant torque) states
    names = (fa, fb, speed, *loads)
    psi_ref = np.hypot(r.state(fa), r.state(fb))
    inw = (t >= window[0]) & (t <= window[1])
    obs = _observable_mask(t, spans, config.analysis.settle, window)
    metrics: dict[str, Any] = {
        "reference": ref,
        "indicator_source": ref,
        "zero_frequency_spans": [list(s) for s in spans],
        "zero_frequency_cores": [list(c) for c in cores],
        "observable_samples": int(obs.sum()),
    }
    per: dict[str, Any] = {}
    core_slices = [(a, b, span_slice(t, a, b)) for a, b in cores]
    for f in run.filters:
        lab = f.spec.label
        e = est[lab]
        out: dict[str, Any] = {"window": {}, "observable": {}}
        rows: list[dict[str, Any]] = [{"t": [a, b]} for a, b, _ in core_slices]

        def put(name: str, v: FloatArray, out: dict[str, Any] = out, rows: list[dict[str, Any]] = rows) -> None:
            out["window"][name] = finite_rms(v, inw)
            out["observable"][name] = finite_rms(v, obs)
            for row, (_, _, sl) in zip(rows, core_slices, strict=True):
                row[name] = finite_rms(v[sl])

        if lab == ref:  # the reference against itself: zeros
            zero = {"window": 0.0, "observable": 0.0}
            out = {k: dict.fromkeys([*names, "psi_r", "psi_r_vector"], zero[k]) for k in zero}
            rows = [{"t": [a, b], **dict.fromkeys([*names, "psi_r", "psi_r_vector"], 0.0)} for a, b, _ in core_slices]
        else:
            for n in names:
                put(n, e.state(n) - r.state(n))
            put("psi_r", np.hypot(e.state(fa), e.state(fb)) - psi_ref)
            put("psi_r_vector", np.hypot(e.state(fa) - r.state(fa), e.state(fb) - r.state(fb)))
        out["zero_frequency_cores"] = rows
        if speed in rec:
            ew = e.state(speed) - rec[speed]
            out[f"{speed}_error_vs_measured"] = {"window": finite_rms(ew, inw), "observable": finite_rms(ew, obs)}
        per[lab] = out
    metrics["difference_to_reference"] = per
    state_units = {v.name: v.unit for v in base.states}
    metrics["units"] = {**{n: state_units[n] for n in names}, "psi_r": state_units[fa], "psi_r_vector": state_units[fa]}
    metrics["meaning"] = (
        "RMS of (estimate - reference estimate); psi_r: difference of the flux magnitudes, "
        "psi_r_vector: magnitude of the flux vectors' difference"
    )
    run.summary["metrics"] = metrics
    run.figures.extend(_im_figures(run, ref, window, spans))


def _im_figures(
    run: _Run, ref: str, window: tuple[float, float], spans: Sequence[tuple[float, float]]
) -> list[tuple[str, Callable[[Path], Path]]]:
    """The figures of the induction analysis (the paper's v_sab_exp_im_30, psi_ra_est_exp_im, psi_rb_est_exp_im,
    cr_esti_exp_im, omega_est_exp_im; the stator frequency and the condition), drawn once everything has run."""
    rec, t, est = run.rec, run.rec.t, run.estimates
    colours = {f.spec.label: c for f, c in zip(run.filters, ["tab:blue", "tab:red", "tab:green", "tab:purple"])}
    styles = {f.spec.label: s for f, s in zip(run.filters, ["-", "--", ":", "-."])}

    def state_lines(name: str, symbol: str, measured: bool = False) -> list[Line]:
        out = [Line(t, rec[name], rf"{symbol} measured", "black", width=1.4)] if measured and name in rec else []
        out += [
            Line(
                t,
                est[f.spec.label].state(name),
                rf"$\hat{{{symbol.strip('$')}}}$ ({f.spec.label})",
                colours[f.spec.label],
                styles[f.spec.label],
            )
            for f in run.filters
        ]
        return out

    shade_label = "observability not guaranteed (flag)"
    figs: list[tuple[str, Callable[[Path], Path]]] = []

    def add(name: str, title: str, panels: list[tuple[str, list[Line]]]) -> None:
        panels = [p for p in panels if p[1]]
        if panels:
            figs.append(
                (
                    name,
                    functools.partial(
                        time_figure, title=title, panels=panels, span=window, shade=spans, shade_label=shade_label
                    ),
                )
            )

    if "v_sa" in rec and "v_sb" in rec:
        add(
            "voltages",
            "Stator voltages in the stationary frame (paper figure v_sab_exp_im_30)",
            [
                (
                    r"voltage (V)",
                    [
                        Line(t, rec["v_sa"], r"$v_{s\alpha}$", "tab:blue"),
                        Line(t, rec["v_sb"], r"$v_{s\beta}$", "tab:orange"),
                    ],
                )
            ],
        )
    add(
        "psi_ra",
        r"Rotor flux estimation, alpha axis (paper figure psi_ra_est_exp_im)",
        [(r"$\psi_{r\alpha}$ (Wb)", state_lines("psi_ra", r"$\psi_{r\alpha}$"))],
    )
    add(
        "psi_rb",
        r"Rotor flux estimation, beta axis (paper figure psi_rb_est_exp_im)",
        [(r"$\psi_{r\beta}$ (Wb)", state_lines("psi_rb", r"$\psi_{r\beta}$"))],
    )
    add(
        "load_torque",
        "Load (resistant) torque estimation (paper figure cr_esti_exp_im)",
        [(r"$T_r$ (N m)", state_lines("T_r", r"$T_r$"))],
    )
    add(
        "speed",
        "Rotor speed estimation (paper figure omega_est_exp_im)",
        [(r"$\omega_e$ (rad/s, electrical)", state_lines("omega_e", r"$\omega_e$", measured=True))],
    )
    ind_lines = [
        Line(
            t,
            run.indicators[ref]["omega_s_v"],
            r"$\omega_s$ from the voltage frequency",
            "0.6",
            "-",
            width=0.5,
            zorder=1.0,
        )
    ]
    for f in run.filters:
        ind = run.indicators[f.spec.label]
        ind_lines.append(
            Line(
                t,
                ind["omega_s"],
                rf"$\omega_s$ ({f.spec.label} estimates)",
                colours[f.spec.label],
                styles[f.spec.label],
            )
        )
    add(
        "omega_s",
        "Stator frequency (observability condition of the IM: omega_s != 0)",
        [
            (r"$\omega_s$ (rad/s)", ind_lines),
            (
                r"$\frac{d}{dt}\arctan(\tau_r\omega_e) + \omega_s$ (rad/s)",
                [
                    Line(
                        t,
                        run.indicators[f.spec.label]["condition"],
                        f"condition ({f.spec.label} estimates)",
                        colours[f.spec.label],
                        styles[f.spec.label],
                    )
                    for f in run.filters
                ],
            ),
        ],
    )
    return figs


def _im_indicators(
    model: Model,
    e: Estimate,
    rec: Recording,
    mcfg: MonitorConfig,
    *,
    voltage: bool,
    flag: bool = True,
    chunk: int = 1 << 14,
) -> tuple[dict[str, FloatArray], dict[str, Any] | None]:
    """The IM indicators of :mod:`driveobs.monitor` along an estimate (``derivatives = "model"``): the
    condition and its parts (:func:`~driveobs.monitor.induction_indicators`, in blocks of ``chunk`` samples),
    ``omega_s_v`` from the voltage frequency (``voltage``; :func:`~driveobs.monitor.voltage_frequency`), the
    level and the flag (:func:`~driveobs.monitor.flag_levels`) and the flag's summary
    (:func:`~driveobs.monitor.flag_summary`). Neither ``Delta_y2`` nor the windowed measure is evaluated."""
    from ..monitor import flag_levels, flag_summary, induction_indicators, voltage_frequency

    # the conditions depend on the dynamics only: filters that differ by their outputs share one derivation
    currents = tuple(o for o in model.outputs if o.name in ("i_sa", "i_sb")) or model.outputs[:1]
    conditions = dataclasses.replace(model, name="conditions", outputs=currents, description="")
    signals: dict[str, Any] = {s: e.x_hat[:, j] for j, s in enumerate(model.state_names)}
    signals.update({u: rec[u] for u in model.input_names})
    out = induction_indicators(
        conditions, signals, determinant=False, quantities=("omega_s", "darctan", "condition"), chunk=chunk
    )
    if voltage and {"v_sa", "v_sb"} <= set(rec.names):
        out["omega_s_v"] = voltage_frequency(rec["v_sa"], rec["v_sb"], mcfg.filter)
    if not flag:
        return out, None
    out["indicator"], out["flag"] = flag_levels(out["condition"], mcfg)
    skipped = {
        "sigma_min, sigma_window": "estimate evaluates the IM's condition (eq. cond_obsv_im) of the sensorless "
        "machine along the estimates; the windowed measure of a filter's own model "
        "is driveobs.monitor's"
    }
    summary = flag_summary(dataclasses.replace(mcfg, derivatives="model"), "condition", e.t, out["flag"], skipped)
    summary.setdefault("raised_fraction", None)
    summary["undefined"]["reason"] = "the condition is undefined where the rotor flux vanishes"
    summary.update(source="estimate", computed_by="driveobs.monitor (induction_indicators, flag_levels)")
    return out, summary


# ---------------------------------------------------------------------------------------------- self-checks
#: the Euler prediction is called biased when its relative error over one time constant, rho Ts / 2, exceeds this
EULER_TOLERANCE = 0.01
#: a filter's NIS is called too large when more than this share of its windows is above the upper bound
NIS_TOLERANCE = 0.1


def _consistency(run: _Run, window_s: float) -> dict[str, Any]:
    """NIS of every filter per window (:mod:`driveobs.estimation.consistency`) and the warnings it implies."""
    from ..estimation.consistency import nis_windows, output_errors, output_fit, residual_statistic

    out: dict[str, Any] = {}
    for f in run.filters:
        e = run.estimates[f.spec.label]
        p = len(f.model.output_names)
        s = nis_windows(e.t, e.nis, p, window=window_s)
        row = s.to_json(NIS_TOLERANCE)
        y = stack(run.rec, f.model.output_names)
        errors = output_errors(f.model, e.x_hat, y)
        res = residual_statistic(errors, f.config.R)
        rj = nis_windows(e.t, res, p, window=window_s).to_json(NIS_TOLERANCE)
        fit = output_fit(e.t, errors, y, window=window_s, tolerance=NIS_TOLERANCE)
        row["output_fit"] = fit
        if fit["verdict"] == "does not reproduce":
            run.summary["warnings"].append(
                f"filter {f.spec.label!r}: the estimates do not reproduce the measurements: y - h(x_hat) is more "
                f"than {100 * fit['level']:.0f} % of the measured signal in {fit['windows_above']} of "
                f"{fit['windows']} windows (median {100 * fit['median']:.3g} %), whatever R says: the model's "
                "parameters do not fit this recording (give your machine's with --param / --params), and its "
                "estimates are not to be trusted"
            )
        row["output_residual"] = {
            "statistic": "mean over a window of r^T R^-1 r, r = y - h(x_k|k) (at most p for a filter that fits)",
            **{
                k: rj[k]
                for k in (
                    "bounds",
                    "windows",
                    "windows_above",
                    "mean",
                    "median_window_mean",
                    "max_window_mean",
                    "spans_above",
                )
            },
            "verdict": "too large" if rj["verdict"] == "too large" else "within R",
        }
        out[f.spec.label] = row
        if row["output_residual"]["verdict"] == "too large":
            run.summary["warnings"].append(
                f"filter {f.spec.label!r}: the estimates do not reproduce the measurements within R: the mean of "
                f"r^T R^-1 r (r = y - h(x_hat)) is above {rj['bounds'][1]:.3g} in {rj['windows_above']} of "
                f"{rj['windows']} windows (median {rj['median_window_mean']:.3g}, at most {p} for a filter that "
                "fits): the model's parameters do not fit this recording, and its estimates are not to be "
                "trusted"
            )
        if row["verdict"] == "too large":
            run.summary["warnings"].append(
                f"filter {f.spec.label!r}: the innovations are inconsistent with R: the mean normalised innovation "
                f"squared is above its 95 % chi-square bound ({row['bounds'][1]:.3g} for {p} outputs over "
                f"{row['window_samples']} samples) in {row['windows_above']} of {row['windows']} windows "
                f"(median {row['median_window_mean']:.3g}, expected {p}): the model's parameters, R or Q do not fit "
                "this recording, and its estimates are not to be trusted"
            )
        elif row["verdict"] == "too small":
            run.summary["notes"].append(
                f"filter {f.spec.label!r}: the innovations are smaller than R and P say (mean NIS "
                f"{row['mean']:.3g} for an expected {p}; below the chi-square bound in {row['windows_below']} of "
                f"{row['windows']} windows): R or Q is a conservative tuning weight, and this test cannot tell "
                "whether the model fits the data; set R to the measurement noise's variance to make it "
                "tell"
            )
    return out


def _prediction(run: _Run, samples: int = 400) -> dict[str, Any]:
    """How accurate each filter's discretised prediction is at the recording's sample time.

    ``rho`` is the largest ``|lambda|`` of ``df/dx`` along the estimate (at ``samples`` evenly spread samples):
    forward Euler's local error is ``(rho Ts)^2 / 2`` per step (for a rotation at ``omega``: an amplitude
    growth of ``(omega Ts)^2 / 2`` and a phase lag of ``(omega Ts)^3 / 3`` per step), about ``rho Ts / 2``
    relative over one time constant (or one radian); RK4's, ``(rho Ts)^5 / 120`` per step, ``(rho Ts)^4 / 120``
    over one time constant."""
    from ..kernels import compile_model

    out: dict[str, Any] = {}
    for f in run.filters:
        e = run.estimates[f.spec.label]
        k = compile_model(f.model)
        idx = np.unique(np.linspace(0, e.t.size - 1, min(samples, e.t.size)).astype(np.int64))
        U = stack(run.rec, f.model.input_names) if f.model.input_names else np.zeros((e.t.size, 0))
        rho = 0.0
        for i in idx:
            A = k.dfdx(e.x_hat[i], U[i], k.params)
            if np.all(np.isfinite(A)):
                rho = max(rho, float(np.max(np.abs(np.linalg.eigvals(A)))))
        h = rho * f.config.Ts
        row = {
            "method": f.config.method,
            "rho": rho,
            "rho_Ts": h,
            "samples": int(idx.size),
            "meaning": "rho = max |eigenvalue of df/dx| along the estimate",
            "euler_error_per_step": h * h / 2,
            "euler_error_per_time_constant": h / 2,
            "rk4_error_per_step": h**5 / 120,
            "rk4_error_per_time_constant": h**4 / 120,
            "tolerance_per_time_constant": EULER_TOLERANCE,
        }
        out[f.spec.label] = row
        if f.config.method == "euler" and h / 2 > EULER_TOLERANCE:
            run.summary["warnings"].append(
                f"filter {f.spec.label!r}: the forward-Euler prediction is biased at Ts = {f.config.Ts:g} s: the "
                f"fastest mode of the model along the estimate is {rho:.4g} rad/s (rho Ts = {h:.3g}), so Euler is "
                f"off by about {100 * h / 2:.2g} % per time constant ((rho Ts)^2/2 = {h * h / 2:.2g} per step; for a "
                f'rotation an amplitude growth of (omega Ts)^2/2 per step); RK4 (method = "rk4") would make it '
                f"{h**4 / 120:.2g} ({h**5 / 120:.2g} per step)"
            )
    return out


def _truth(
    run: _Run,
    window: tuple[float, float],
    spans: Sequence[tuple[float, float]],
    settle: float,
    zoom: tuple[float, float] | None,
) -> dict[str, Any]:
    """Every estimated state that the recording also carries (simulated data, a bench with sensors), compared
    with it: RMS and largest error (angles wrapped) on the study window, where observable, in each span of
    the flag and on the zoom; and a figure of the errors."""
    rec, t = run.rec, run.rec.t
    out: dict[str, Any] = {}
    inw = (t >= window[0]) & (t <= window[1])
    obs = _observable_mask(t, spans, settle, window)
    panels: dict[str, list[Line]] = {}
    colours = ["tab:blue", "tab:red", "tab:green", "tab:purple"]
    for k, f in enumerate(run.filters):
        e = run.estimates[f.spec.label]
        rows: dict[str, Any] = {}
        for j, v in enumerate(f.model.states):
            if v.name not in rec:
                continue
            err = e.x_hat[:, j] - rec[v.name]
            if v.angle:
                err = wrap_angle(err)
            row: dict[str, Any] = {
                "unit": v.unit,
                "angle": bool(v.angle),
                "window": {"rms": finite_rms(err[inw]), "max": finite_max_abs(err[inw])},
                "observable": {
                    "rms": finite_rms(err[obs]),
                    "max": finite_max_abs(err[obs]) if obs.any() else None,
                    "samples": int(obs.sum()),
                },
                "flag_spans": [
                    {
                        "t": [a, b],
                        "rms": finite_rms(err[span_slice(t, a, b)]),
                        "max": finite_max_abs(err[span_slice(t, a, b)]),
                    }
                    for a, b in spans
                ],
            }
            if zoom is not None:
                zm = (t >= zoom[0]) & (t <= zoom[1])
                row["zoom"] = {"rms": finite_rms(err[zm]), "max": finite_max_abs(err[zm])}
            if v.name in f.model.output_names:
                row["reference"] = "the recorded (measured) output"
            rows[v.name] = row
            unit = f" ({v.unit})" if v.unit else ""
            panels.setdefault(f"{v.name} error{unit}", []).append(
                Line(t, err, f"{v.name}: estimate - truth ({f.spec.label})", colours[k % 4])
            )
        if rows:
            out[f.spec.label] = rows
    if panels:
        run.figures.append(
            (
                "truth_errors",
                functools.partial(
                    time_figure,
                    title="Estimation errors against the recording's true states (angles wrapped to (-pi, pi])",
                    panels=list(panels.items()),
                    span=window,
                    shade=list(spans),
                    shade_label="observability not guaranteed (flag)",
                ),
            )
        )
    return out


def _flag_spans(run: _Run, window: tuple[float, float]) -> list[tuple[float, float]]:
    """The flag's spans the metrics use (synchronous: ``unobservable_spans``; IM: ``zero_frequency_spans``)."""
    m = run.summary.get("metrics", {})
    spans = m.get("unobservable_spans", m.get("zero_frequency_spans", []))
    return _spans_in(spans, window)


def _self_checks(
    run: _Run,
    config: EstimateConfig,
    window: tuple[float, float],
    zoom: tuple[float, float] | None,
    spans: Sequence[tuple[float, float]],
) -> None:
    """What the filters say about themselves (NIS, prediction accuracy) and, where the recording carries the
    true states, how far they are from them: ``summary["consistency"]``, ``["prediction"]``, ``["truth"]``
    and ``["warnings"]``."""
    run.summary.setdefault("warnings", [])
    duration = float(run.rec.t[-1] - run.rec.t[0])
    window_s = max(config.analysis.monitor.get("tau", 0.02) * 5, duration / 200) if duration > 0 else 0.1
    run.summary["consistency"] = _consistency(run, window_s)
    run.summary["untrusted_filters"] = [
        label
        for label, row in run.summary["consistency"].items()
        if row["verdict"] == "too large"
        or row["output_residual"]["verdict"] == "too large"
        or row["output_fit"]["verdict"] == "does not reproduce"
    ]
    run.summary["prediction"] = _prediction(run)
    run.summary["truth"] = _truth(run, window, spans, config.analysis.settle, zoom)


def estimate(
    recording: str | os.PathLike[str] | Recording,
    *,
    model: Model,
    config: EstimateConfig,
    out: str | os.PathLike[str],
    mapping: RecordingMapping | str | os.PathLike[str] | None = None,
    window: tuple[float, float] | None = None,
    zoom: tuple[float, float] | None = None,
    write_recording: bool = True,
    figures: bool = True,
    inputs: Mapping[str, str | os.PathLike[str] | None] | None = None,
    parameters: Sequence[Mapping[str, Any]] | None = None,
    parameter_note: str | None = None,
) -> dict[str, Any]:
    """Run the analysis (see the module docstring) and write its outputs into ``out``.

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
    dict
        The summary (also ``out/summary.json``).

    Raises
    ------
    DriveObsError
        Bad configuration, mapping, recording, output folder (checked first: a file, not writable, or one of
        the inputs would be overwritten), or a filter that diverged; nothing is written then.
    """
    stages = _Stages()
    t_start = time.perf_counter()
    notes: list[str] = [parameter_note] if parameter_note else []
    planned, folders = _outputs(config, write_recording)
    target = check_output_folder(
        out, files=planned, folders=folders, inputs=_inputs_read(recording, mapping, config, inputs)
    )
    with stages("read"):
        rec, report = _read(recording, model, mapping)
    if config.analysis.start is not None:
        rec = _start(rec, config.analysis.start, config.source, notes)
    if len(rec) < 2:
        raise EstimateError("the recording has fewer than two samples")
    kind = _machine_kind(model)
    filters = _prepare(model, config, rec, report)
    Ts, grid = _grid(rec, filters, report, config, notes)
    # every check of the configuration before the filters run (nothing is written when one fails)
    win, zm = _windows(grid.t, window or config.analysis.window, zoom or config.analysis.zoom, notes)
    mcfg = _monitor_config(config, Ts)
    if kind == "induction" and mcfg.derivatives != "model":
        raise EstimateError(
            f"{config.source}: [monitor] derivatives: the induction machine's indicators are taken "
            'from the model along the estimates (derivatives = "model")'
        )
    estimates = _run_filters(filters, grid, config, stages)
    summary = _summary_head(rec, report, model, parameters, config, kind, Ts, win, zm, filters, notes)
    run = _Run(grid, report, filters, estimates, kind, {}, {}, {}, summary, [])
    with stages("indicators"):
        if kind == "synchronous":
            _synchronous(run, config, win, zm, Ts, mcfg)
        elif kind == "induction":
            _induction(run, config, win, Ts, mcfg)
    summary["observability_flag"] = run.flags
    # where an indicator is undefined (never a silent NaN): said once, in the summary, with the time spans
    summary["undefined_indicators"] = _undefined(run.indicators, grid.t)
    with stages("self-checks"):  # NIS, prediction accuracy, truth; their warnings
        _self_checks(run, config, win, zm, _flag_spans(run, win))
    # ------------------------------------------------------------------ writing: everything has run
    json.dumps(json_safe(summary), allow_nan=False)  # the summary can be written: fails before any file is
    summary["outputs"] = _write(run, target, Ts, rec if write_recording else None, figures=figures, stages=stages)
    summary["stages"] = stages.items
    summary["total_wall_s"] = time.perf_counter() - t_start
    write_json(target / "summary.json", summary)
    return summary


def _inputs_read(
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


def _summary_head(
    rec: Recording,
    report: ReadReport | None,
    model: Model,
    parameters: Sequence[Mapping[str, Any]] | None,
    config: EstimateConfig,
    kind: str,
    Ts: float,
    win: tuple[float, float],
    zm: tuple[float, float] | None,
    filters: Sequence[_Filter],
    notes: list[str],
) -> dict[str, Any]:
    """The summary's description of the run (inputs, model, parameters, windows, filters, notes)."""
    return {
        "command": "estimate",
        "recording": report.to_json() if report else {"samples": len(rec)},
        "model": {
            "name": model.name,
            "states": list(model.state_names),
            "inputs": list(model.input_names),
            "outputs": list(model.output_names),
            "parameters": model.parameter_values,
        },
        "parameters": [dict(r) for r in parameters]
        if parameters is not None
        else [{"name": p.name, "value": p.value, "unit": p.unit, "source": "model"} for p in model.parameters],
        "start": config.analysis.start,
        "config": config.source,
        "kind": kind,
        "Ts": Ts,
        "window": list(win),
        "zoom": list(zm) if zm else None,
        "filters": {
            f.spec.label: {**f.spec.describe(), "model": f.model.name, "x0_used": f.config.x0.tolist()} for f in filters
        },
        "paper": config.paper or None,
        "notes": notes,
    }


def _read(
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


def _grid(
    rec: Recording, filters: Sequence[_Filter], report: ReadReport | None, config: EstimateConfig, notes: list[str]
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


def _windows(
    t: FloatArray, window: tuple[float, float] | None, zoom: tuple[float, float] | None, notes: list[str]
) -> tuple[tuple[float, float], tuple[float, float] | None]:
    """The study window and the zoom, clipped to the recording (a zoom that misses it is dropped, with a note)."""
    win = _clip_window(window, t, "window", notes)
    zm = zoom
    if zm is not None and (zm[1] < t[0] or zm[0] > t[-1]):
        notes.append(f"the zoom [{zm[0]:g}, {zm[1]:g}] s does not meet the recording: no zoomed figures")
        zm = None
    return win, (_clip_window(zm, t, "zoom", notes) if zm is not None else None)


def _run_filters(
    filters: Sequence[_Filter], grid: Recording, config: EstimateConfig, stages: _Stages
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
    for f in filters:
        with stages(f"ekf:{f.spec.label}"):
            u = stack(grid, f.model.input_names)
            y = stack(grid, f.model.output_names)
            try:
                estimates[f.spec.label] = run_ekf(f.model, grid.t, u, y, f.config)
            except DriveObsError as exc:
                raise EstimateError(f"{config.source}: {exc}") from None
            del u, y
    return estimates


def _write(run: _Run, target: Path, Ts: float, rec: Recording | None, *, figures: bool, stages: _Stages) -> list[str]:
    """Write the Parquet files (two threads: pyarrow releases the GIL) while the figures are drawn, and the
    recording as read (``rec``, its own time stamps) unless ``None``; the paths written."""
    from concurrent.futures import ThreadPoolExecutor

    grid, filters, estimates, summary = run.rec, run.filters, run.estimates, run.summary
    written: list[str] = []
    jobs: list[dict[str, Any]] = []
    if rec is not None:
        jobs.append(
            {
                "path": target / "recording.parquet",
                "t": rec.t,
                "columns": dict(rec.channels),
                "units": dict(rec.units),
                "metadata": dict(rec.metadata),
            }
        )
    for f in filters:
        e = estimates[f.spec.label]
        units = {v.name: v.unit for v in f.model.states}
        ch_units = {**units, **{f"P_{s}": f"({units[s]})^2" if units[s] else "" for s in e.state_names}, "nis": "1"}
        meta = {
            "filter": f.spec.describe(),
            "model": f.model.name,
            "Ts": Ts,
            "nis": "normalised innovation squared nu^T S^-1 nu of each correction (chi-square, "
            f"{len(f.model.output_names)} degrees of freedom, for a filter that fits)",
        }
        blocks = [
            (list(e.state_names), e.x_hat),
            ([f"P_{s}" for s in e.state_names], e.P_diag),
            (["nis"], e.nis[:, None]),
        ]
        jobs.append(
            {
                "path": target / f.spec.label / "estimates.parquet",
                "t": e.t,
                "columns": {},
                "units": ch_units,
                "metadata": meta,
                "blocks": blocks,
            }
        )
    for label, ind in run.indicators.items():
        path = target / "indicators.parquet" if label == "measured" else target / label / "indicators.parquet"
        meta = {
            "source": "measured signals" if label == "measured" else f"estimates of {label}",
            "observability_flag": run.flags.get(label),
        }
        jobs.append({"path": path, "t": grid.t, "columns": ind, "units": run.indicator_units, "metadata": meta})
    with stages("write"), ThreadPoolExecutor(max_workers=2) as pool:
        futures = [
            pool.submit(
                write_parquet, **{**job, "metadata": json_safe(job["metadata"])}, compression="lz4", dictionary=False
            )
            for job in jobs
        ]
        if figures:
            t_fig = time.perf_counter()
            for name, draw in run.figures:
                written.append(str(draw(target / "figures" / f"{name}.png")))
            summary["figures_wall_s"] = time.perf_counter() - t_fig
        written[:0] = [str(fut.result()) for fut in futures]
    return written


def _outputs(config: EstimateConfig, write_recording: bool) -> tuple[list[str], list[str]]:
    """The files and folders :func:`estimate` writes, relative to its output folder."""
    files = ["summary.json", "indicators.parquet", *(["recording.parquet"] if write_recording else [])]
    for f in config.filters:
        files += [f"{f.label}/estimates.parquet", f"{f.label}/indicators.parquet"]
    return files, ["figures"]


def _start(rec: Recording, start: float, source: str, notes: list[str]) -> Recording:
    """The recording from ``start`` s on (``[analysis] start``)."""
    t0, t1 = float(rec.t[0]), float(rec.t[-1])
    if not t0 <= start < t1:
        raise EstimateError(f"{source}: [analysis] start = {start:g} s: the recording spans [{t0:g}, {t1:g}] s")
    if start > t0:
        notes.append(f"the filters start at {start:g} s ([analysis] start); the recording starts at {t0:g} s")
    return rec.window(start, t1)


def _undefined(indicators: Mapping[str, Mapping[str, FloatArray]], t: FloatArray) -> list[dict[str, Any]]:
    """Where each indicator is NaN: source, name, count, and the spans ``[t_first, t_last]`` of the runs of
    undefined samples (at most 20, the longest kept; :func:`driveobs.monitor.flag_runs`)."""
    from ..monitor import flag_runs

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
                {
                    "source": label,
                    "indicator": name,
                    "samples": n_bad,
                    "of": int(values.size),
                    "spans": [list(sp) for sp in spans],
                    "n_spans": int(starts.size),
                    "reason": "a quantity it divides by or takes the angle of vanishes there (e.g. zero flux at "
                    "the start)",
                }
            )
    return rows


# ---------------------------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``driveobs estimate``."""
    from ..params import add_parameter_arguments

    parser.add_argument(
        "recording", nargs="?", help="the recorded file: CSV (or .csv.gz), Parquet, MAT (v5 or v7.3) or HDF5"
    )
    parser.add_argument(
        "--mapping",
        help="TOML mapping file: which column is which signal, units, time (not needed for files written by driveobs)",
    )
    parser.add_argument(
        "--machine",
        help="library model of the filters (any machine of 'driveobs machines'; "
        f"built-in configurations for {', '.join(builtin_machines())}, the "
        "others need --config)",
    )
    parser.add_argument("--model-file", help="a TOML model file instead of --machine (needs --config)")
    parser.add_argument(
        "--config",
        help="EKF configuration (TOML); default: the built-in one of --machine; "
        "--print-config prints it, or a template for any model",
    )
    parser.add_argument(
        "--print-config",
        action="store_true",
        help="print the built-in configuration of --machine (or a template for the model's states "
        "and outputs) and exit",
    )
    add_parameter_arguments(parser)
    parser.add_argument("--out", help="output folder (required unless --print-config)")
    parser.add_argument("--window", nargs=2, type=float, metavar=("T0", "T1"), help="study window, s")
    parser.add_argument("--zoom", nargs=2, type=float, metavar=("T0", "T1"), help="zoom window, s (synchronous)")
    parser.add_argument("--no-figures", action="store_true", help="skip the figures")
    parser.add_argument("--no-recording", action="store_true", help="do not write DIR/recording.parquet")


def _span_arg(value: Sequence[float] | None, name: str) -> tuple[float, float] | None:
    if value is None:
        return None
    a, b = float(value[0]), float(value[1])
    if not (math.isfinite(a) and math.isfinite(b) and b > a):
        raise EstimateError(f"--{name} {a:g} {b:g}: expected T0 < T1, finite")
    return a, b


def run(args: argparse.Namespace) -> int:
    """``driveobs estimate``: prints one line per output group; returns 0, or 1 when a filter's self-check says
    that its model does not fit the recording (``summary["untrusted_filters"]``; the warnings on stderr)."""
    from ..machines import get_machine
    from ..params import (
        LIBRARY_SOURCE,
        MODEL_FILE_SOURCE,
        apply_parameters,
        library_note,
        parameter_record,
        read_parameter_options,
    )

    if bool(args.machine) == bool(args.model_file):
        raise EstimateError("give the filters' model: --machine NAME (see 'driveobs machines') or --model-file M.toml")
    base = load_model(args.model_file) if args.model_file else get_machine(args.machine)
    given = read_parameter_options(args.param, args.params)
    model = apply_parameters(base, given)
    if args.print_config:
        if args.config:
            raise EstimateError("--print-config prints the built-in configuration: do not give --config")
        if args.machine and _config_key(args.machine) is not None:
            print(_config_files()[_config_key(args.machine)].read_text(encoding="utf-8"), end="")  # type: ignore[index]
        else:
            print(config_template(model), end="")
        return 0
    if not args.recording:
        raise EstimateError("name the recording: driveobs estimate RECORDING --machine NAME --out DIR")
    if not args.out:
        raise EstimateError("--out DIR is required: the output folder")
    if args.config:
        config = EstimateConfig.load(args.config)
    elif args.machine:
        config = default_config(args.machine)
    else:
        raise EstimateError(
            "--model-file needs --config EKF.toml (there is no built-in tuning for a model file; "
            "--print-config prints a template for the model)"
        )
    if config.machine and args.machine:
        try:
            written_for = get_machine(config.machine)
        except DriveObsError:
            raise EstimateError(
                f"{config.source}: [analysis] machine: {config.machine!r} is not a library machine"
            ) from None
        if written_for.state_names != model.state_names:
            raise EstimateError(
                f"{config.source} is written for the machine {config.machine!r}, not {args.machine!r} "
                f"(states {', '.join(written_for.state_names)} against "
                f"{', '.join(model.state_names)})"
            )
    note = library_note(model, given) if args.machine else None
    base_source = MODEL_FILE_SOURCE if args.model_file else LIBRARY_SOURCE
    summary = estimate(
        args.recording,
        model=model,
        config=config,
        out=args.out,
        mapping=args.mapping,
        window=_span_arg(args.window, "window"),
        zoom=_span_arg(args.zoom, "zoom"),
        write_recording=not args.no_recording,
        figures=not args.no_figures,
        inputs={"the model file": args.model_file, **given.files()},
        parameters=parameter_record(model, given, base=base_source, base_file=args.model_file),
        parameter_note=note,
    )
    n_fig = sum(1 for p in summary["outputs"] if p.endswith(".png"))
    print(
        f"{args.recording}: {summary['recording'].get('samples')} samples, {len(summary['filters'])} EKF(s), "
        f"{n_fig} figures -> {args.out} ({summary['total_wall_s']:.1f} s)"
    )
    for text in summary["notes"]:
        if text != note:  # said on stderr below
            print(f"note: {text}")
    if note:  # after the run, so that an error stays the only line on stderr
        print(f"driveobs: note: {note}", file=sys.stderr)
    for text in summary.get("warnings", []):  # the filters' self-checks (NIS, prediction accuracy)
        print(f"driveobs: warning: {text}", file=sys.stderr)
    if summary.get("untrusted_filters"):  # the outputs are written, but the estimates do not fit the data
        return 1
    return 0  # where an indicator is undefined is said once, in summary.json (undefined_indicators)
