"""Scenario files: the paper's simulation studies (section 5) as TOML, loaded into frozen dataclasses.

A scenario names a plant (a library machine or a model file) and how it is driven (imposed speed, input
profiles, V/f voltage sources, PI current controllers, injections, measurement noise), the extended Kalman
filters run over the recording (model, initial state and one or more named tunings ``Q``, ``R``, ``P0`` with
their ``Q`` convention), the observability indicators, the named time windows of the metrics and the
figures. :func:`load_scenario` finds a scenario by name or path and turns it into simulation objects of
:mod:`driveobs.simulation` and :class:`~driveobs.estimation.EKFConfig` s; :mod:`driveobs.studies.reproduce` runs it.

Layout of a file (every key is checked; an unknown key is refused, with the file and the table named)::

    [scenario]            title, paper, description
    [plant]               model | model_file, parameters, t_end, Ts, substeps, seed, x0 = {state = value}
    [[drivers]]           type = imposed_speed | imposed_state | input | voltage_source | v_over_f
    [[controllers]]       type = current_pi | field_pi
    [[injections]]        target, signal
    [noise]               std, quantum, in_feedback
    [ekf.<label>]         model | model_file, parameters, method, x0, tuning, measurements
    [ekf.<label>.tunings.<name>]   q_kind, Q, R, P0, note
    [indicators]          kind = observability_vector | induction, model
    [[windows]]           name, t = [t0, t1], description
    [[figures]]           file, title, paper, t, shade, shade_label, [[figures.panels]]
    [[figures.panels]]    recording, states, errors, indicators, ekfs, ylabel, title, ylim, t, wrap, line

A profile (set-point, speed, load torque, frequency, amplitude) is a number or a table:
``{type = "piecewise_linear", points = [[t, v], ...]}``, ``{type = "sinusoid", amplitude, frequency, phase,
windows = [[t0, t1], ...]}``, ``{type = "sum", terms = [...]}`` or ``{type = "constant", value}``.
``Q``, ``R`` and ``P0`` are the diagonal (a list, in state or output order) or the full matrix (a list of
rows). Every value is in SI units; angles and speeds are electrical.

Where scenarios are found: the directories in ``$DRIVEOBS_SCENARIOS`` (separated by ``os.pathsep``), then
the repository's ``scenarios/`` folder, then the package's ``driveobs/scenarios`` (an installed copy). A
path to a ``.toml`` file is taken as it is. The scenario's name is the file's stem.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..errors import DriveObsError, ScenarioError
from ..estimation import EKFConfig
from ..machines import get_machine
from ..model import Model
from ..modelfile import load_model
from ..names import check_label, check_text
from ..recording import Recording
from ..report.figspec import FigureSpec, PanelSpec
from ..report.metrics import Window
from ..simulation import (
    Constant,
    Controller,
    CurrentPI,
    Driver,
    FieldPI,
    ImposedSpeed,
    ImposedState,
    Injection,
    InputProfile,
    MeasurementNoise,
    PiecewiseLinear,
    Profile,
    Sinusoid,
    Sum,
    VoltageSource,
    simulate,
    v_over_f,
)

__all__ = [
    "EKFSpec",
    "FigureSpec",
    "IndicatorSpec",
    "PanelSpec",
    "PlantSpec",
    "Scenario",
    "ScenarioError",
    "Tuning",
    "list_scenarios",
    "load_scenario",
    "scenario_dirs",
]

IndicatorKind = Literal["observability_vector", "induction"]
_REQUIRED = object()


# ---------------------------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class Tuning:
    """One EKF tuning (the paper's figure ``ekf``).

    Attributes
    ----------
    name
        E.g. ``"paper"``.
    q_kind
        ``"discrete"`` (``Q`` per sample, the paper's figure) or ``"continuous"`` (a spectral density,
        ``Q_d = Q Ts``), see DESIGN.md.
    Q, P0
        ``(n, n)`` in state units squared (per sample or per second for ``Q``).
    R
        ``(ny, ny)`` in output units squared.
    note
        Why this tuning (from the file).
    """

    name: str
    q_kind: Literal["discrete", "continuous"]
    Q: tuple[tuple[float, ...], ...]
    R: tuple[tuple[float, ...], ...]
    P0: tuple[tuple[float, ...], ...]
    note: str = ""

    def describe(self) -> dict[str, Any]:
        """JSON form: diagonals when the matrices are diagonal, full matrices otherwise."""

        def compact(m: tuple[tuple[float, ...], ...]) -> list[float] | list[list[float]]:
            a = np.array(m)
            if np.count_nonzero(a - np.diag(np.diag(a))) == 0:
                return [float(v) for v in np.diag(a)]
            return [list(map(float, row)) for row in m]

        return {
            "q_kind": self.q_kind,
            "Q": compact(self.Q),
            "R": compact(self.R),
            "P0": compact(self.P0),
            "note": self.note,
        }


@dataclass(frozen=True)
class EKFSpec:
    """An EKF of a scenario: its model, initial estimate and tunings, one of which is used.

    Attributes
    ----------
    label
        Name of the filter and of its result folder (``ekf``, ``with-speed``, ``without-speed``).
    model
        The observer's model.
    x0
        Initial estimate in state order, SI units.
    method
        Discretisation of the prediction, ``"euler"`` or ``"rk4"``.
    tuning
        Name of the tuning used.
    tunings
        Every tuning of the file (the paper's and, where it differs, the one used), by name.
    measurements
        ``(output, recording channel)`` pairs: where each measured output of the model is read.
    """

    label: str
    model: Model
    x0: tuple[float, ...]
    method: Literal["euler", "rk4"]
    tuning: str
    tunings: tuple[Tuning, ...]
    measurements: tuple[tuple[str, str], ...] = ()

    @property
    def used(self) -> Tuning:
        """The tuning in use."""
        for tu in self.tunings:
            if tu.name == self.tuning:
                return tu
        raise ScenarioError(f"EKF {self.label!r}: no tuning {self.tuning!r}")  # pragma: no cover - checked on load

    def config(self, Ts: float) -> EKFConfig:
        """The :class:`~driveobs.estimation.EKFConfig` of the tuning in use at the sample time ``Ts``."""
        tu = self.used
        return EKFConfig(
            Q=np.array(tu.Q),
            R=np.array(tu.R),
            P0=np.array(tu.P0),
            x0=np.array(self.x0),
            Ts=Ts,
            q_kind=tu.q_kind,
            method=self.method,
            label=self.label,
        )

    def measurement_channel(self, output: str, recording: Recording) -> str:
        """The recording channel holding ``output``: as given in the file, else ``<output>_meas`` when the
        recording has it (measurement noise), else ``<output>``."""
        given = dict(self.measurements)
        if output in given:
            return given[output]
        return f"{output}_meas" if f"{output}_meas" in recording else output


@dataclass(frozen=True)
class IndicatorSpec:
    """The observability indicators of a scenario.

    Attributes
    ----------
    kind
        ``"observability_vector"`` (synchronous machines, section 3.4: ``omega_O`` against ``omega``) or
        ``"induction"`` (section 4.4: ``omega_s``, ``d/dt arctan(tau_r omega_e)``, their sum, the
        determinant of eq. ``delta_im`` and the unobservability line).
    model
        The model whose states and inputs the indicators are written in.
    """

    kind: IndicatorKind
    model: Model


@dataclass(frozen=True)
class PlantSpec:
    """The simulated plant and everything that drives it (arguments of :func:`driveobs.simulation.simulate`)."""

    model: Model
    t_end: float
    Ts: float
    substeps: int
    x0: tuple[tuple[str, float], ...]
    drivers: tuple[Driver, ...]
    controllers: tuple[Controller, ...]
    injections: tuple[Injection, ...]
    noise: MeasurementNoise | None
    seed: int | None


@dataclass(frozen=True)
class Scenario:
    """A simulation study of the paper (section 5), loaded from ``source``.

    Attributes
    ----------
    name
        The file's stem, e.g. ``"wrsm-standstill-hf"``.
    source
        The scenario file.
    title, paper, description
        What it is, where it is in the paper, and the documented choices.
    plant
        The plant and its drivers.
    ekfs
        The filters, in file order.
    indicators
        The observability indicators, or ``None``.
    windows
        Named time windows of the metrics.
    figures
        The figures.
    """

    name: str
    source: Path
    title: str
    paper: str
    description: str
    plant: PlantSpec
    ekfs: tuple[EKFSpec, ...]
    indicators: IndicatorSpec | None
    windows: tuple[Window, ...]
    figures: tuple[FigureSpec, ...]

    def simulate(self) -> Recording:
        """Run the plant's simulation; the recording's metadata names the scenario.

        Raises
        ------
        ScenarioError
            If the simulation refuses the set-up or fails (the message names the file).
        """
        pl = self.plant
        try:
            return simulate(
                pl.model,
                t_end=pl.t_end,
                Ts=pl.Ts,
                substeps=pl.substeps,
                x0=dict(pl.x0),
                drivers=pl.drivers,
                controllers=pl.controllers,
                injections=pl.injections,
                noise=pl.noise,
                seed=pl.seed,
                metadata={"scenario": self.name, "scenario_file": str(self.source)},
            )
        except DriveObsError as exc:
            raise ScenarioError(f"{self.source}: [plant] {exc}") from None

    def ekf(self, label: str) -> EKFSpec:
        """The EKF called ``label``."""
        for e in self.ekfs:
            if e.label == label:
                return e
        raise ScenarioError(f"{self.source}: no EKF {label!r} (have: {', '.join(e.label for e in self.ekfs)})")


# ---------------------------------------------------------------------------------------------- discovery
def scenario_dirs() -> list[Path]:
    """Directories searched for scenarios by name, in order (see the module docstring)."""
    dirs: list[Path] = []
    env = os.environ.get("DRIVEOBS_SCENARIOS", "")
    dirs += [Path(p).expanduser() for p in env.split(os.pathsep) if p.strip()]
    here = Path(__file__).resolve()
    dirs.append(here.parents[3] / "scenarios")  # the repository: src/driveobs/studies/scenario.py -> scenarios/
    dirs.append(here.parents[1] / "scenarios")  # an installed copy (package data: driveobs/scenarios)
    seen: list[Path] = []
    for d in dirs:
        if d not in seen:
            seen.append(d)
    return seen


def list_scenarios() -> list[str]:
    """Names of the scenarios found (the first directory that has a name wins), sorted."""
    names: set[str] = set()
    for d in scenario_dirs():
        if d.is_dir():
            names |= {p.stem for p in d.glob("*.toml") if p.is_file()}
    return sorted(names)


def find_scenario(name_or_path: str | os.PathLike[str]) -> Path:
    """The file of a scenario given by name or by path.

    Raises
    ------
    ScenarioError
        If it is not found; the message lists the scenarios there are and where they were searched.
    """
    text = os.fspath(name_or_path)
    path = Path(text).expanduser()
    if text.endswith(".toml") or os.sep in text or (os.altsep and os.altsep in text):
        if not path.is_file():
            raise ScenarioError(f"{path}: no such scenario file")
        return path
    for d in scenario_dirs():
        candidate = d / f"{text}.toml"
        if candidate.is_file():
            return candidate
    where = ", ".join(str(d) for d in scenario_dirs())
    known = ", ".join(list_scenarios()) or "none"
    raise ScenarioError(f"unknown scenario {text!r}; the scenarios are: {known} (searched {where})")


def load_scenario(name_or_path: str | os.PathLike[str], *, tuning: str | None = None) -> Scenario:
    """Load a scenario by name (see :func:`scenario_dirs`) or from a ``.toml`` file.

    Parameters
    ----------
    name_or_path
        ``"wrsm-standstill-hf"``, ``"im-zero-frequency"`` or a path.
    tuning
        Use this tuning for every EKF instead of the one the file selects (e.g. ``"paper"``).

    Raises
    ------
    ScenarioError
        If the scenario is not found or its file is wrong (the message names the file and the field).
    """
    path = find_scenario(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    return _Loader(path).scenario(data, tuning)


# ---------------------------------------------------------------------------------------------- parsing
def _type_name(value: Any) -> str:
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "an array",
        dict: "a table",
    }.get(type(value), type(value).__name__)


class _Table:
    """A TOML table being read: typed access by key, unknown keys refused at :meth:`done`."""

    def __init__(self, data: Any, where: str, loader: _Loader) -> None:
        self.where = where
        self.loader = loader
        if not isinstance(data, dict):
            raise loader.error(where, None, f"expected a table, got {_type_name(data)}")
        self.data = dict(data)
        self.used: set[str] = set()

    def error(self, key: str | None, message: str) -> ScenarioError:
        return self.loader.error(self.where, key, message)

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            raise self.error(key, "is required")
        return default

    def number(self, key: str, default: Any = _REQUIRED, *, positive: bool = False, allow_inf: bool = False) -> Any:
        v = self.raw(key, default)
        if v is default and default is not _REQUIRED:
            return v
        return self.loader.number(self.where, key, v, positive=positive, allow_inf=allow_inf)

    def integer(self, key: str, default: Any = _REQUIRED, *, minimum: int | None = None) -> Any:
        v = self.raw(key, default)
        if v is default and default is not _REQUIRED:
            return v
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"expected an integer, got {_type_name(v)} {v!r}")
        if minimum is not None and v < minimum:
            raise self.error(key, f"must be at least {minimum}, got {v}")
        return v

    def string(self, key: str, default: Any = _REQUIRED, *, choices: Sequence[str] = ()) -> Any:
        v = self.raw(key, default)
        if v is default and default is not _REQUIRED:
            return v
        if not isinstance(v, str):
            raise self.error(key, f"expected a string, got {_type_name(v)} {v!r}")
        if choices and v not in choices:
            raise self.error(key, f"must be one of {', '.join(repr(c) for c in choices)}, got {v!r}")
        return v

    def boolean(self, key: str, default: Any = _REQUIRED) -> Any:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.error(key, f"expected true or false, got {_type_name(v)} {v!r}")
        return v

    def strings(self, key: str) -> tuple[str, ...]:
        v = self.raw(key, [])
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
            raise self.error(key, f"expected an array of strings, got {v!r}")
        return tuple(v)

    def numbers(self, key: str, size: int | None = None) -> tuple[float, ...]:
        v = self.raw(key, [])
        if not isinstance(v, list):
            raise self.error(key, f"expected an array of numbers, got {_type_name(v)} {v!r}")
        out = tuple(self.loader.number(self.where, f"{key}[{i}]", x) for i, x in enumerate(v))
        if size is not None and out and len(out) != size:
            raise self.error(key, f"expected {size} numbers, got {len(out)}")
        return out

    def table(self, key: str, default: Any = _REQUIRED) -> _Table | None:
        v = self.raw(key, default)
        if v is None:
            return None
        return _Table(v, f"{self.where}.{key}" if self.where else key, self.loader)

    def tables(self, key: str) -> list[_Table]:
        v = self.raw(key, [])
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self.error(key, f"expected an array of tables ([[{key}]]), got {v!r}")
        base = f"{self.where}.{key}" if self.where else key
        return [_Table(x, f"{base}[{i}]", self.loader) for i, x in enumerate(v)]

    def done(self) -> None:
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            raise self.error(unknown[0], "unknown key")


class _Loader:
    """Turns the parsed TOML of one file into a :class:`Scenario`; every error names the file and field."""

    def __init__(self, path: Path) -> None:
        self.path = path

    # -------------------------------------------------------------- helpers
    def error(self, where: str, key: str | None, message: str) -> ScenarioError:
        table = f"[{where}]" if where else "(top level)"
        field = f" {key}" if key else ""
        return ScenarioError(f"{self.path}: {table}{field}: {message}")

    def number(self, where: str, key: str, v: Any, *, positive: bool = False, allow_inf: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(where, key, f"expected a number, got {_type_name(v)} {v!r}")
        x = float(v)
        if math.isnan(x) or (math.isinf(x) and not allow_inf):
            raise self.error(where, key, f"must be finite, got {x!r}")
        if positive and not x > 0:
            raise self.error(where, key, f"must be positive, got {x!r}")
        return x

    def label(self, tab: _Table, key: str, value: str) -> str:
        """``value`` if it may name a file or folder of the output (:func:`driveobs.names.check_label`)."""
        try:
            return check_label(value, "label")
        except DriveObsError as exc:
            raise tab.error(key, str(exc).removeprefix("label: ")) from None

    def text(self, tab: _Table, key: str, value: str) -> str:
        """``value`` if it is printable text (:func:`driveobs.names.check_text`; line breaks allowed)."""
        try:
            for line in value.split("\n"):
                check_text(line, "text")
        except DriveObsError as exc:
            raise tab.error(key, str(exc).removeprefix("text: ")) from None
        return value

    def wrap(self, where: str, key: str | None, build: Any) -> Any:
        """Call ``build()``; a DriveObsError from the library becomes a ScenarioError naming the field."""
        try:
            return build()
        except ScenarioError:
            raise
        except DriveObsError as exc:
            raise self.error(where, key, str(exc)) from None

    def model(self, tab: _Table) -> Model:
        """``model = "<library name>"`` or ``model_file = "<path>"`` (relative to the scenario), plus
        ``parameters = {name = value}``."""
        if tab.has("model") == tab.has("model_file"):
            raise tab.error("model", "give either model (a library machine) or model_file (a TOML model file)")
        if tab.has("model"):
            name = tab.string("model")
            model = self.wrap(tab.where, "model", lambda: get_machine(name))
        else:
            file = Path(tab.string("model_file")).expanduser()
            file = file if file.is_absolute() else self.path.parent / file
            model = self.wrap(tab.where, "model_file", lambda: load_model(file))
        params = tab.table("parameters", None)
        if params is not None:
            values = {k: params.number(k) for k in list(params.data)}
            params.done()
            model = self.wrap(params.where, None, lambda: model.with_parameters(**values))
        return model

    def profile(self, where: str, key: str, v: Any) -> Profile:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return Constant(self.number(where, key, v))
        if not isinstance(v, dict):
            raise self.error(where, key, f"expected a number or a profile table, got {_type_name(v)} {v!r}")
        tab = _Table(v, f"{where}.{key}", self)
        kind = tab.string("type", choices=("constant", "piecewise_linear", "sinusoid", "sum"))
        prof: Profile
        if kind == "constant":
            value = tab.number("value")
            prof = Constant(value)
        elif kind == "piecewise_linear":
            pts = tab.raw("points")
            if not isinstance(pts, list) or not pts:
                raise tab.error("points", f"expected an array of [t, value] pairs, got {pts!r}")
            pairs = []
            for i, p in enumerate(pts):
                if not isinstance(p, list) or len(p) != 2:
                    raise tab.error(f"points[{i}]", f"expected [t, value], got {p!r}")
                pairs.append(
                    (self.number(tab.where, f"points[{i}][0]", p[0]), self.number(tab.where, f"points[{i}][1]", p[1]))
                )
            prof = self.wrap(tab.where, "points", lambda: PiecewiseLinear.from_points(pairs))
        elif kind == "sinusoid":
            amp, freq = tab.number("amplitude"), tab.number("frequency")
            phase = tab.number("phase", 0.0)
            wins = self.windows_list(tab, "windows")
            prof = self.wrap(tab.where, None, lambda: Sinusoid(amp, freq, phase, wins))
        else:
            terms = tab.raw("terms")
            if not isinstance(terms, list) or not terms:
                raise tab.error("terms", f"expected an array of profiles, got {terms!r}")
            parts = tuple(self.profile(tab.where, f"terms[{i}]", p) for i, p in enumerate(terms))
            prof = Sum(parts)
        tab.done()
        return prof

    def windows_list(self, tab: _Table, key: str) -> tuple[tuple[float, float], ...]:
        v = tab.raw(key, [])
        if not isinstance(v, list):
            raise tab.error(key, f"expected an array of [t0, t1] pairs, got {v!r}")
        out = []
        for i, w in enumerate(v):
            if not isinstance(w, list) or len(w) != 2:
                raise tab.error(f"{key}[{i}]", f"expected [t0, t1] in s, got {w!r}")
            a = self.number(tab.where, f"{key}[{i}][0]", w[0])
            b = self.number(tab.where, f"{key}[{i}][1]", w[1])
            if b <= a:
                raise tab.error(f"{key}[{i}]", f"end {b!r} s is not after start {a!r} s")
            out.append((a, b))
        return tuple(out)

    def matrix(self, tab: _Table, key: str, names: Sequence[str], what: str) -> tuple[tuple[float, ...], ...]:
        """A diagonal (array) or full matrix (array of rows) of size ``len(names)``."""
        v = tab.raw(key)
        n = len(names)
        order = f"({what} order: {', '.join(names)})"
        if not isinstance(v, list) or not v:
            raise tab.error(key, f"expected the diagonal ({n} numbers) or the {n} x {n} matrix {order}, got {v!r}")
        if all(isinstance(r, list) for r in v):
            if len(v) != n or any(len(r) != n for r in v):
                raise tab.error(key, f"expected a {n} x {n} matrix {order}")
            rows = tuple(
                tuple(self.number(tab.where, f"{key}[{i}][{j}]", x) for j, x in enumerate(r)) for i, r in enumerate(v)
            )
        else:
            if len(v) != n:
                raise tab.error(key, f"expected {n} diagonal entries {order}, got {len(v)}")
            diag = [self.number(tab.where, f"{key}[{i}]", x) for i, x in enumerate(v)]
            rows = tuple(tuple(diag[i] if i == j else 0.0 for j in range(n)) for i in range(n))
        a = np.array(rows)
        if not np.allclose(a, a.T, rtol=1e-12, atol=0.0):
            raise tab.error(key, "the matrix is not symmetric")
        if np.min(np.linalg.eigvalsh(a)) <= 0:
            raise tab.error(key, "the matrix is not positive definite")
        return rows

    def state_values(self, tab: _Table, model: Model, *, complete: bool) -> dict[str, float]:
        out: dict[str, float] = {}
        for k in list(tab.data):
            if k not in model.state_names:
                raise tab.error(k, f"not a state of model {model.name!r} (states: {', '.join(model.state_names)})")
            out[k] = tab.number(k)
        if complete:
            missing = [s for s in model.state_names if s not in out]
            if missing:
                raise tab.error(missing[0], f"is required (an initial value for every state of {model.name!r})")
        tab.done()
        return out

    # -------------------------------------------------------------- sections
    def scenario(self, data: dict[str, Any], tuning: str | None) -> Scenario:
        top = _Table(data, "", self)
        try:  # the scenario's name is its file's stem: ``reproduce all`` writes DIR/<name>
            check_label(self.path.stem, f"{self.path}: the scenario name (the file name)")
        except DriveObsError as exc:
            raise ScenarioError(str(exc)) from None
        head = top.table("scenario")
        assert head is not None
        title = self.text(head, "title", head.string("title"))
        paper = self.text(head, "paper", head.string("paper", ""))
        description = self.text(head, "description", head.string("description", ""))
        head.done()
        plant = self.plant(top)
        ekfs: list[EKFSpec] = []
        ekf_tab = top.table("ekf", None)
        if ekf_tab is not None:
            for label in list(ekf_tab.data):
                self.label(ekf_tab, label, label)  # the EKF's results folder DIR/<label>
                sub = ekf_tab.table(label)
                assert sub is not None
                ekfs.append(self.ekf(label, sub, tuning))
            ekf_tab.done()
        indicators = None
        ind = top.table("indicators", None)
        if ind is not None:
            kind = ind.string("kind", choices=("observability_vector", "induction"))
            indicators = IndicatorSpec(kind, self.model(ind))
            ind.done()
        windows = []
        for w in top.tables("windows"):
            name = self.text(w, "name", w.string("name"))
            span = w.numbers("t", 2)
            if len(span) != 2:
                raise w.error("t", "expected [t0, t1] in s")
            desc = self.text(w, "description", w.string("description", ""))
            windows.append(
                self.wrap(w.where, "t", lambda name=name, span=span, desc=desc: Window(name, span[0], span[1], desc))
            )
            w.done()
        names = [w.name for w in windows]
        dup = [n for n in names if names.count(n) > 1]
        if dup:
            raise self.error("windows", None, f"window name {dup[0]!r} is used twice")
        labels = {e.label for e in ekfs}
        figures = [self.figure(f, labels) for f in top.tables("figures")]
        files = [f.file for f in figures]
        dup = [n for n in files if files.count(n) > 1]
        if dup:
            raise self.error("figures", None, f"figure file {dup[0]!r} is used twice")
        top.done()
        return Scenario(
            self.path.stem,
            self.path,
            title,
            paper,
            description,
            plant,
            tuple(ekfs),
            indicators,
            tuple(windows),
            tuple(figures),
        )

    def plant(self, top: _Table) -> PlantSpec:
        tab = top.table("plant")
        assert tab is not None
        model = self.model(tab)
        t_end = tab.number("t_end", positive=True)
        Ts = tab.number("Ts", positive=True)
        substeps = tab.integer("substeps", 1, minimum=1)
        seed = tab.integer("seed", None, minimum=0)
        x0_tab = tab.table("x0", None)
        x0 = self.state_values(x0_tab, model, complete=False) if x0_tab is not None else {}
        tab.done()
        drivers = tuple(self.driver(d, model) for d in top.tables("drivers"))
        controllers = tuple(self.controller(c, model) for c in top.tables("controllers"))
        injections = []
        for inj in top.tables("injections"):
            target = inj.string("target")
            signal = self.profile(inj.where, "signal", inj.raw("signal"))
            injections.append(
                self.wrap(inj.where, None, lambda target=target, signal=signal: Injection(target, signal))
            )
            inj.done()
        noise = None
        ntab = top.table("noise", None)
        if ntab is not None:
            std = self.output_values(ntab, "std", model)
            quantum = self.output_values(ntab, "quantum", model)
            in_feedback = ntab.boolean("in_feedback", False)
            ntab.done()
            noise = MeasurementNoise(std, quantum, in_feedback)
            if seed is None:
                raise self.error("plant", "seed", "measurement noise needs a seed (for a reproducible run)")
        return PlantSpec(
            model, t_end, Ts, substeps, tuple(x0.items()), drivers, controllers, tuple(injections), noise, seed
        )

    def output_values(self, tab: _Table, key: str, model: Model) -> dict[str, float]:
        sub = tab.table(key, None)
        if sub is None:
            return {}
        out = {}
        for k in list(sub.data):
            if k not in model.output_names:
                raise sub.error(k, f"not an output of model {model.name!r} (outputs: {', '.join(model.output_names)})")
            v = sub.number(k)
            if v < 0:
                raise sub.error(k, f"must be non-negative, got {v!r}")
            out[k] = v
        sub.done()
        return out

    def _check_name(self, tab: _Table, key: str, name: str, names: Sequence[str], kind: str, model: Model) -> None:
        if name not in names:
            raise tab.error(key, f"{name!r} is not {kind} of model {model.name!r} ({kind}s: {', '.join(names)})")

    def driver(self, tab: _Table, model: Model) -> Driver:
        kind = tab.string("type", choices=("imposed_speed", "imposed_state", "input", "voltage_source", "v_over_f"))
        drv: Driver
        if kind in ("imposed_speed", "imposed_state"):
            state = tab.string("state", "omega" if kind == "imposed_speed" else _REQUIRED)
            self._check_name(tab, "state", state, model.state_names, "a state", model)
            prof = self.profile(tab.where, "profile", tab.raw("profile"))
            drv = ImposedSpeed(prof, state) if kind == "imposed_speed" else ImposedState(state, prof)
        elif kind == "input":
            name = tab.string("input")
            self._check_name(tab, "input", name, model.input_names, "an input", model)
            drv = InputProfile(name, self.profile(tab.where, "profile", tab.raw("profile")))
        else:
            inputs = tab.strings("inputs") or ("v_sa", "v_sb")
            if len(inputs) != 2:
                raise tab.error("inputs", f"expected the two voltage inputs [alpha, beta], got {list(inputs)!r}")
            for nm in inputs:
                self._check_name(tab, "inputs", nm, model.input_names, "an input", model)
            phase = tab.number("phase", 0.0)
            freq = self.profile(tab.where, "frequency", tab.raw("frequency"))
            pair = (inputs[0], inputs[1])
            if kind == "voltage_source":
                amp = self.profile(tab.where, "amplitude", tab.raw("amplitude"))
                drv = self.wrap(tab.where, None, lambda: VoltageSource(amp, freq, phase, pair))
            else:
                v_per_hz = tab.number("v_per_hz")
                v_boost = tab.number("v_boost", 0.0)
                v_max = tab.number("v_max", math.inf, allow_inf=True)
                drv = self.wrap(
                    tab.where,
                    None,
                    lambda: v_over_f(freq, v_per_hz=v_per_hz, v_boost=v_boost, v_max=v_max, phase=phase, inputs=pair),
                )
        tab.done()
        return drv

    def controller(self, tab: _Table, model: Model) -> Controller:
        kind = tab.string("type", choices=("current_pi", "field_pi"))
        aw = tab.string("anti_windup", "clamping", choices=("clamping", "back_calculation"))
        k_aw = tab.number("k_aw", None)
        v_max = tab.number("v_max", math.inf, allow_inf=True)
        ctl: Controller
        if kind == "current_pi":
            d_ref = self.profile(tab.where, "i_d_ref", tab.raw("i_d_ref"))
            q_ref = self.profile(tab.where, "i_q_ref", tab.raw("i_q_ref"))
            gains = {k: tab.number(k) for k in ("kp_d", "ki_d", "kp_q", "ki_q")}
            decoupling = tab.boolean("decoupling", False)
            L_d, L_q = tab.number("L_d", None), tab.number("L_q", None)
            M_f, psi_r = tab.number("M_f", 0.0), tab.number("psi_r", 0.0)
            v_init = tab.numbers("v_init", 2) or (0.0, 0.0)
            currents = tab.strings("currents") or ("i_sa", "i_sb")
            voltages = tab.strings("voltages") or ("v_sa", "v_sb")
            for key, pair, names, what in (
                ("currents", currents, model.state_names, "a state"),
                ("voltages", voltages, model.input_names, "an input"),
            ):
                if len(pair) != 2:
                    raise tab.error(key, f"expected two names [alpha, beta], got {list(pair)!r}")
                for nm in pair:
                    self._check_name(tab, key, nm, names, what, model)
            cur_pair, volt_pair = (currents[0], currents[1]), (voltages[0], voltages[1])
            angle = tab.string("angle", "theta")
            self._check_name(tab, "angle", angle, model.state_names, "a state", model)
            speed = tab.string("speed", "omega")
            fld = tab.string("field", "i_f")
            ctl = self.wrap(
                tab.where,
                None,
                lambda: CurrentPI(
                    d_ref,
                    q_ref,
                    gains["kp_d"],
                    gains["ki_d"],
                    gains["kp_q"],
                    gains["ki_q"],
                    v_max=v_max,
                    anti_windup=aw,
                    k_aw=k_aw,
                    decoupling=decoupling,
                    L_d=L_d,
                    L_q=L_q,
                    M_f=M_f,
                    psi_r=psi_r,
                    currents=cur_pair,
                    voltages=volt_pair,
                    angle=angle,
                    speed=speed,
                    field=fld,
                    v_init=(v_init[0], v_init[1]),
                ),
            )  # type: ignore[arg-type]
        else:
            ref = self.profile(tab.where, "i_ref", tab.raw("i_ref"))
            kp, ki = tab.number("kp"), tab.number("ki")
            v_min = tab.number("v_min", None, allow_inf=True)
            current = tab.string("current", "i_f")
            voltage = tab.string("voltage", "v_f")
            self._check_name(tab, "current", current, model.state_names, "a state", model)
            self._check_name(tab, "voltage", voltage, model.input_names, "an input", model)
            v_init_f = tab.number("v_init", 0.0)
            ctl = self.wrap(
                tab.where,
                None,
                lambda: FieldPI(
                    ref,
                    kp,
                    ki,
                    v_max=v_max,
                    v_min=v_min,
                    anti_windup=aw,
                    k_aw=k_aw,
                    current=current,
                    voltage=voltage,
                    v_init=v_init_f,
                ),
            )  # type: ignore[arg-type]
        tab.done()
        return ctl

    def ekf(self, label: str, tab: _Table, override: str | None) -> EKFSpec:
        model = self.model(tab)
        method = tab.string("method", "euler", choices=("euler", "rk4"))
        x0_tab = tab.table("x0")
        assert x0_tab is not None
        x0 = self.state_values(x0_tab, model, complete=True)
        chosen = tab.string("tuning")
        meas: list[tuple[str, str]] = []
        mtab = tab.table("measurements", None)
        if mtab is not None:
            for k in list(mtab.data):
                self._check_name(mtab, k, k, model.output_names, "an output", model)
                meas.append((k, mtab.string(k)))
            mtab.done()
        tun_tab = tab.table("tunings")
        assert tun_tab is not None
        tunings = []
        for name in list(tun_tab.data):
            t = tun_tab.table(name)
            assert t is not None
            q_kind = t.string("q_kind", choices=("discrete", "continuous"))
            Q = self.matrix(t, "Q", model.state_names, "state")
            R = self.matrix(t, "R", model.output_names, "output")
            P0 = self.matrix(t, "P0", model.state_names, "state")
            note = t.string("note", "")
            t.done()
            tunings.append(Tuning(name, q_kind, Q, R, P0, note))
        tun_tab.done()
        if not tunings:
            raise tun_tab.error(None, "at least one tuning is needed")
        names = [tu.name for tu in tunings]
        use = override if override is not None else chosen
        if use not in names:
            where = "tuning" if override is None else "tuning (asked for by the caller)"
            raise tab.error(where, f"no tuning {use!r}; the tunings are: {', '.join(names)}")
        tab.done()
        return EKFSpec(label, model, tuple(x0[s] for s in model.state_names), method, use, tuple(tunings), tuple(meas))

    def figure(self, tab: _Table, labels: set[str]) -> FigureSpec:
        file = self.label(tab, "file", tab.string("file"))
        title = tab.string("title")
        paper = tab.string("paper", "")
        t = tab.numbers("t", 2)
        shade = self.windows_list(tab, "shade")
        shade_label = tab.string("shade_label", "")
        panels = []
        for p in tab.tables("panels"):
            ekfs = p.strings("ekfs")
            for e in ekfs:
                if e not in labels:
                    raise p.error("ekfs", f"no EKF {e!r} in the scenario (have: {', '.join(sorted(labels))})")
            ylim = p.numbers("ylim", 2)
            panel = PanelSpec(
                recording=p.strings("recording"),
                states=p.strings("states"),
                errors=p.strings("errors"),
                indicators=p.strings("indicators"),
                ekfs=ekfs,
                ylabel=p.string("ylabel", ""),
                title=p.string("title", ""),
                ylim=ylim,
                t=p.numbers("t", 2),
                wrap=p.boolean("wrap", False),
                line=p.boolean("line", False),
            )
            if not (panel.recording or panel.states or panel.errors or panel.indicators or panel.line):
                raise p.error(None, "a panel needs signals (recording, states, errors or indicators) or line = true")
            p.done()
            panels.append(panel)
        if not panels:
            raise tab.error("panels", "a figure needs at least one panel ([[figures.panels]])")
        tab.done()
        return FigureSpec(file, title, paper, t, shade, shade_label, tuple(panels))


def scenario_summary(sc: Scenario) -> dict[str, Any]:
    """The scenario's set-up for ``summary.json``: plant, filters (every tuning and the one used)."""
    pl = sc.plant
    out: dict[str, Any] = {
        "plant": {
            "model": pl.model.name,
            "t_end_s": pl.t_end,
            "Ts_s": pl.Ts,
            "substeps": pl.substeps,
            "x0": dict(pl.x0),
            "seed": pl.seed,
            "noise": pl.noise.describe() if pl.noise else None,
        },
        "ekf": {},
    }
    for e in sc.ekfs:
        used = e.used
        out["ekf"][e.label] = {
            "model": e.model.name,
            "states": list(e.model.state_names),
            "outputs": list(e.model.output_names),
            "method": e.method,
            "Ts_s": pl.Ts,
            "x0": dict(zip(e.model.state_names, e.x0, strict=True)),
            "tuning": e.tuning,
            "q_kind": used.q_kind,
            "Q_convention": (
                "Q per sample (discrete, as in the paper's figure ekf)"
                if used.q_kind == "discrete"
                else "Q is a spectral density, Q_d = Q Ts"
            ),
            "tunings": {tu.name: tu.describe() for tu in e.tunings},
        }
    return out
