"""Scenario files: the paper's simulation studies (section 5) as TOML, loaded into frozen dataclasses.

A scenario names a plant (a library machine or a model file) and how it is driven (imposed speed, input
profiles, V/f voltage sources, PI current controllers, injections, measurement noise), the extended Kalman
filters run over the recording (model, initial state and one or more named tunings ``Q``, ``R``, ``P0`` with
their ``Q`` convention), the observability indicators, the named time windows of the metrics and the
figures. :func:`load_scenario` finds a scenario by name or path and turns it into simulation objects of
:mod:`driveobs.simulation` and :class:`~driveobs.estimation.EKFConfig` s; :mod:`driveobs.studies.reproduce` runs it.

Layout of a file (every key is checked; an unknown key is refused, naming the file, the table and the line)::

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
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from ..errors import DriveObsError, ScenarioError
from ..estimation import EKFConfig
from ..machines import get_machine
from ..model import Model
from ..modelfile import load_model
from ..names import check_label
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
from ..tomltable import REQUIRED, Table, read_toml

__all__ = [
    "EKFSpec",
    "EKFSummary",
    "FigureSpec",
    "IndicatorSpec",
    "PanelSpec",
    "PlantSpec",
    "PlantSummary",
    "Scenario",
    "ScenarioError",
    "ScenarioSummary",
    "Tuning",
    "TuningSummary",
    "list_scenarios",
    "load_scenario",
    "scenario_dirs",
    "scenario_from_table",
]

IndicatorKind = Literal["observability_vector", "induction"]
_INDICATORS: tuple[IndicatorKind, ...] = ("observability_vector", "induction")
_METHODS: tuple[Literal["euler", "rk4"], ...] = ("euler", "rk4")
_Q_KINDS: tuple[Literal["discrete", "continuous"], ...] = ("discrete", "continuous")
_ANTI_WINDUP: tuple[Literal["clamping", "back_calculation"], ...] = ("clamping", "back_calculation")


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

    def simulate(self, *, seed: int | None = None, params: ArrayLike | None = None) -> Recording:
        """Run the plant's simulation; the recording's metadata names the scenario.

        Parameters
        ----------
        seed
            The noise seed instead of the file's (a Monte-Carlo run of the scenario).
        params
            The plant's parameter values in ``plant.model.parameter_names`` order instead of the model's own
            (numbers only: the compiled kernel is reused, see :func:`driveobs.simulation.simulate`).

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
                seed=pl.seed if seed is None else seed,
                params=params,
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
    return scenario_from_table(path, read_toml(path, "scenario file", ScenarioError, top_title="(top level)"), tuning)


def scenario_from_table(path: Path, top: Table, tuning: str | None = None) -> Scenario:
    """The scenario of the file ``path`` from its parsed top-level table ``top`` (e.g. the file's data edited
    in memory by a sweep: ``Table(data, TomlSource(str(path), text, ScenarioError, top_title="(top level)"),
    ())``); ``tuning`` as for :func:`load_scenario`.

    Raises
    ------
    ScenarioError
        If the table is not a valid scenario (the message names the file, the table, the key and its line).
    """
    return _Loader(path).scenario(top, tuning)


# ---------------------------------------------------------------------------------------------- parsing
_DRIVERS = ("imposed_speed", "imposed_state", "input", "voltage_source", "v_over_f")
_PROFILES = ("constant", "piecewise_linear", "sinusoid", "sum")


class _Loader:
    """Turns the top-level table of one file into a :class:`Scenario`; every error names the file, the
    table, the key and its line (:mod:`driveobs.tomltable`)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    # -------------------------------------------------------------- helpers
    def model(self, tab: Table) -> Model:
        """``model = "<library name>"`` or ``model_file = "<path>"`` (relative to the scenario), plus
        ``parameters = {name = value}``."""
        if tab.has("model") == tab.has("model_file"):
            raise tab.error("model", "give either model (a library machine) or model_file (a TOML model file)")
        if tab.has("model"):
            name = tab.string("model")
            model = tab.wrap("model", lambda: get_machine(name))
        else:
            file = Path(tab.string("model_file")).expanduser()
            file = file if file.is_absolute() else self.path.parent / file
            model = tab.wrap("model_file", lambda: load_model(file))
        params = tab.table("parameters", None)
        if params is not None:
            values = {k: params.number(k) for k in params}
            params.done()
            return params.wrap(None, lambda: model.with_parameters(**values))
        return model

    def profile(self, tab: Table, key: str, v: Any, at: tuple[int, ...] = ()) -> Profile:
        """A number or a profile table (see the module docstring), read from ``key`` (element ``at``)."""
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return Constant(tab.value_number(key, v, at=at))
        if not isinstance(v, dict):
            raise tab.error(key, f"expected a number or a profile table, got {tab.source.describe(v)}", at=at)
        sub = tab.subtable(key, v, at=at)
        kind = sub.choice("type", _PROFILES)
        prof: Profile
        if kind == "constant":
            prof = Constant(sub.number("value"))
        elif kind == "piecewise_linear":
            pts = sub.raw("points")
            if not isinstance(pts, list) or not pts:
                raise sub.error("points", f"expected an array of [t, value] pairs, got {sub.source.describe(pts)}")
            pairs = []
            for i, p in enumerate(pts):
                if not isinstance(p, list) or len(p) != 2:
                    raise sub.error("points", f"expected [t, value], got {sub.source.describe(p)}", at=(i,))
                pairs.append((sub.value_number("points", p[0], at=(i, 0)), sub.value_number("points", p[1], at=(i, 1))))
            prof = sub.wrap("points", lambda: PiecewiseLinear.from_points(pairs))
        elif kind == "sinusoid":
            amp, freq = sub.number("amplitude"), sub.number("frequency")
            phase = sub.number("phase", 0.0)
            wins = sub.spans("windows")
            prof = sub.wrap(None, lambda: Sinusoid(amp, freq, phase, wins))
        else:
            terms = sub.raw("terms")
            if not isinstance(terms, list) or not terms:
                raise sub.error("terms", f"expected an array of profiles, got {sub.source.describe(terms)}")
            prof = Sum(tuple(self.profile(sub, "terms", p, (i,)) for i, p in enumerate(terms)))
        sub.done()
        return prof

    def state_values(self, tab: Table, model: Model, *, complete: bool) -> dict[str, float]:
        out: dict[str, float] = {}
        for k in tab:
            if k not in model.state_names:
                raise tab.error(k, f"not a state of model {model.name!r} (states: {', '.join(model.state_names)})")
            out[k] = tab.number(k)
        if complete:
            missing = [s for s in model.state_names if s not in out]
            if missing:
                raise tab.error(missing[0], f"is required (an initial value for every state of {model.name!r})")
        tab.done()
        return out

    def output_values(self, tab: Table, key: str, model: Model) -> dict[str, float]:
        sub = tab.table(key, None)
        if sub is None:
            return {}
        out = {}
        for k in sub:
            if k not in model.output_names:
                raise sub.error(k, f"not an output of model {model.name!r} (outputs: {', '.join(model.output_names)})")
            out[k] = sub.number(k, nonnegative=True)
        sub.done()
        return out

    @staticmethod
    def name_in(tab: Table, key: str, name: str, names: Sequence[str], kind: str, model: Model) -> str:
        """``name`` if it is one of ``names`` (``kind``: "a state", "an input", ...) of ``model``."""
        if name not in names:
            raise tab.error(key, f"{name!r} is not {kind} of model {model.name!r} ({kind}s: {', '.join(names)})")
        return name

    def names_in(
        self,
        tab: Table,
        key: str,
        default: tuple[str, str],
        names: Sequence[str],
        kind: str,
        model: Model,
        what: str = "two names",
    ) -> tuple[str, str]:
        """Two names ``[alpha, beta]`` of ``names`` (default ``default``)."""
        pair = tab.strings(key, ()) or default
        if len(pair) != 2:
            raise tab.error(key, f"expected {what} [alpha, beta], got {list(pair)!r}")
        return (
            self.name_in(tab, key, pair[0], names, kind, model),
            self.name_in(tab, key, pair[1], names, kind, model),
        )

    # -------------------------------------------------------------- sections
    def scenario(self, top: Table, tuning: str | None) -> Scenario:
        try:  # the scenario's name is its file's stem: ``reproduce all`` writes DIR/<name>
            check_label(self.path.stem, f"{self.path}: the scenario name (the file name)")
        except DriveObsError as exc:
            raise ScenarioError(str(exc)) from None
        head = top.table("scenario")
        title = head.string("title", multiline=True)
        paper = head.string("paper", "", multiline=True)
        description = head.string("description", "", multiline=True)
        head.done()
        plant = self.plant(top)
        ekfs: list[EKFSpec] = []
        ekf_tab = top.table("ekf", None)
        if ekf_tab is not None:
            for label in ekf_tab:
                ekf_tab.checked(label, label, check_label, "label")  # the EKF's results folder DIR/<label>
                ekfs.append(self.ekf(label, ekf_tab.table(label), tuning))
            ekf_tab.done()
        indicators = None
        ind = top.table("indicators", None)
        if ind is not None:
            kind = ind.choice("kind", _INDICATORS)
            indicators = IndicatorSpec(kind, self.model(ind))
            ind.done()
        windows = self.windows(top)
        labels = {e.label for e in ekfs}
        figures = [self.figure(f, labels) for f in top.tables("figures")]
        files = [f.file for f in figures]
        dup = [n for n in files if files.count(n) > 1]
        if dup:
            raise top.child_error("figures", f"figure file {dup[0]!r} is used twice")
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
            windows,
            tuple(figures),
        )

    def windows(self, top: Table) -> tuple[Window, ...]:
        windows = []
        for w in top.tables("windows"):
            name = w.string("name", multiline=True)
            t0, t1 = w.numbers("t", size=2)
            desc = w.string("description", "", multiline=True)
            windows.append(w.wrap("t", partial(Window, name, t0, t1, desc)))
            w.done()
        names = [w.name for w in windows]
        dup = [n for n in names if names.count(n) > 1]
        if dup:
            raise top.child_error("windows", f"window name {dup[0]!r} is used twice")
        return tuple(windows)

    def plant(self, top: Table) -> PlantSpec:
        tab = top.table("plant")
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
            signal = self.profile(inj, "signal", inj.raw("signal"))
            injections.append(inj.wrap(None, partial(Injection, target, signal)))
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
                raise tab.error("seed", "measurement noise needs a seed (for a reproducible run)")
        return PlantSpec(
            model, t_end, Ts, substeps, tuple(x0.items()), drivers, controllers, tuple(injections), noise, seed
        )

    def driver(self, tab: Table, model: Model) -> Driver:
        kind = tab.choice("type", _DRIVERS)
        drv: Driver
        if kind in ("imposed_speed", "imposed_state"):
            state = tab.string("state", "omega" if kind == "imposed_speed" else REQUIRED)
            self.name_in(tab, "state", state, model.state_names, "a state", model)
            prof = self.profile(tab, "profile", tab.raw("profile"))
            drv = ImposedSpeed(prof, state) if kind == "imposed_speed" else ImposedState(state, prof)
        elif kind == "input":
            name = self.name_in(tab, "input", tab.string("input"), model.input_names, "an input", model)
            drv = InputProfile(name, self.profile(tab, "profile", tab.raw("profile")))
        else:
            inputs = model.input_names
            pair = self.names_in(tab, "inputs", ("v_sa", "v_sb"), inputs, "an input", model, "the two voltage inputs")
            phase = tab.number("phase", 0.0)
            freq = self.profile(tab, "frequency", tab.raw("frequency"))
            if kind == "voltage_source":
                amp = self.profile(tab, "amplitude", tab.raw("amplitude"))
                drv = tab.wrap(None, lambda: VoltageSource(amp, freq, phase, pair))
            else:
                v_per_hz = tab.number("v_per_hz")
                v_boost = tab.number("v_boost", 0.0)
                v_max = tab.number("v_max", math.inf, allow_inf=True)
                drv = tab.wrap(
                    None,
                    lambda: v_over_f(freq, v_per_hz=v_per_hz, v_boost=v_boost, v_max=v_max, phase=phase, inputs=pair),
                )
        tab.done()
        return drv

    def controller(self, tab: Table, model: Model) -> Controller:
        kind = tab.choice("type", ("current_pi", "field_pi"))
        ctl = self.current_pi(tab, model) if kind == "current_pi" else self.field_pi(tab, model)
        tab.done()
        return ctl

    def _anti_windup(self, tab: Table) -> dict[str, Any]:
        """The keys every PI controller has: ``anti_windup``, ``k_aw``, ``v_max``."""
        return {
            "anti_windup": tab.choice("anti_windup", _ANTI_WINDUP, "clamping"),
            "k_aw": tab.number("k_aw", None),
            "v_max": tab.number("v_max", math.inf, allow_inf=True),
        }

    def current_pi(self, tab: Table, model: Model) -> Controller:
        common = self._anti_windup(tab)
        d_ref = self.profile(tab, "i_d_ref", tab.raw("i_d_ref"))
        q_ref = self.profile(tab, "i_q_ref", tab.raw("i_q_ref"))
        gains = {k: tab.number(k) for k in ("kp_d", "ki_d", "kp_q", "ki_q")}
        options: dict[str, Any] = {
            "decoupling": tab.boolean("decoupling", False),
            "L_d": tab.number("L_d", None),
            "L_q": tab.number("L_q", None),
            "M_f": tab.number("M_f", 0.0),
            "psi_r": tab.number("psi_r", 0.0),
        }
        v_init = tab.numbers("v_init", (0.0, 0.0), size=2)
        currents = self.names_in(tab, "currents", ("i_sa", "i_sb"), model.state_names, "a state", model)
        voltages = self.names_in(tab, "voltages", ("v_sa", "v_sb"), model.input_names, "an input", model)
        angle = self.name_in(tab, "angle", tab.string("angle", "theta"), model.state_names, "a state", model)
        speed = tab.string("speed", "omega")
        fld = tab.string("field", "i_f")
        return tab.wrap(
            None,
            lambda: CurrentPI(
                d_ref,
                q_ref,
                gains["kp_d"],
                gains["ki_d"],
                gains["kp_q"],
                gains["ki_q"],
                **common,
                **options,
                currents=currents,
                voltages=voltages,
                angle=angle,
                speed=speed,
                field=fld,
                v_init=(v_init[0], v_init[1]),
            ),
        )

    def field_pi(self, tab: Table, model: Model) -> Controller:
        common = self._anti_windup(tab)
        ref = self.profile(tab, "i_ref", tab.raw("i_ref"))
        kp, ki = tab.number("kp"), tab.number("ki")
        v_min = tab.number("v_min", None, allow_inf=True)
        current = self.name_in(tab, "current", tab.string("current", "i_f"), model.state_names, "a state", model)
        voltage = self.name_in(tab, "voltage", tab.string("voltage", "v_f"), model.input_names, "an input", model)
        v_init = tab.number("v_init", 0.0)
        return tab.wrap(
            None,
            lambda: FieldPI(ref, kp, ki, **common, v_min=v_min, current=current, voltage=voltage, v_init=v_init),
        )

    def ekf(self, label: str, tab: Table, override: str | None) -> EKFSpec:
        model = self.model(tab)
        method = tab.choice("method", _METHODS, "euler")
        x0 = self.state_values(tab.table("x0"), model, complete=True)
        chosen = tab.string("tuning")
        meas: list[tuple[str, str]] = []
        mtab = tab.table("measurements", None)
        if mtab is not None:
            for k in mtab:
                meas.append((self.name_in(mtab, k, k, model.output_names, "an output", model), mtab.string(k)))
            mtab.done()
        tun_tab = tab.table("tunings")
        tunings = [self.tuning(name, tun_tab.table(name), model) for name in tun_tab]
        tun_tab.done()
        if not tunings:
            raise tun_tab.error(None, "at least one tuning is needed")
        names = [tu.name for tu in tunings]
        use = override if override is not None else chosen
        if use not in names:
            where = "tuning" if override is None else "tuning (asked for by the caller)"
            raise tab.error(where, f"no tuning {use!r}; the tunings are: {', '.join(names)}")
        tab.done()
        return EKFSpec(
            label,
            model,
            tuple(x0[s] for s in model.state_names),
            method,
            use,
            tuple(tunings),
            tuple(meas),
        )

    @staticmethod
    def tuning(name: str, t: Table, model: Model) -> Tuning:
        def matrix(key: str, names: Sequence[str], what: str) -> tuple[tuple[float, ...], ...]:
            order = f"({what} order: {', '.join(names)})"
            return t.matrix(key, len(names), order=order, positive_definite=True)

        q_kind = t.choice("q_kind", _Q_KINDS)
        Q = matrix("Q", model.state_names, "state")
        R = matrix("R", model.output_names, "output")
        P0 = matrix("P0", model.state_names, "state")
        note = t.string("note", "", multiline=True)
        t.done()
        return Tuning(name, q_kind, Q, R, P0, note)

    def figure(self, tab: Table, labels: set[str]) -> FigureSpec:
        file = tab.checked("file", tab.string("file"), check_label, "label")
        title = tab.string("title")
        paper = tab.string("paper", "")
        t = tab.numbers("t", (), size=2)
        shade = tab.spans("shade")
        shade_label = tab.string("shade_label", "")
        panels = [self.panel(p, labels) for p in tab.tables("panels")]
        if not panels:
            raise tab.error("panels", "a figure needs at least one panel ([[figures.panels]])")
        tab.done()
        return FigureSpec(file, title, paper, t, shade, shade_label, tuple(panels))

    @staticmethod
    def panel(p: Table, labels: set[str]) -> PanelSpec:
        ekfs = p.strings("ekfs", ())
        for e in ekfs:
            if e not in labels:
                raise p.error("ekfs", f"no EKF {e!r} in the scenario (have: {', '.join(sorted(labels))})")
        panel = PanelSpec(
            recording=p.strings("recording", ()),
            states=p.strings("states", ()),
            errors=p.strings("errors", ()),
            indicators=p.strings("indicators", ()),
            ekfs=ekfs,
            ylabel=p.string("ylabel", ""),
            title=p.string("title", ""),
            ylim=p.numbers("ylim", (), size=2),
            t=p.numbers("t", (), size=2),
            wrap=p.boolean("wrap", False),
            line=p.boolean("line", False),
        )
        if not (panel.recording or panel.states or panel.errors or panel.indicators or panel.line):
            raise p.error(None, "a panel needs signals (recording, states, errors or indicators) or line = true")
        p.done()
        return panel


# ---------------------------------------------------------------------------------------------- summary
@dataclass(frozen=True)
class TuningSummary:
    """A tuning in ``summary.json``: diagonals when the matrices are diagonal, full matrices otherwise."""

    q_kind: str
    Q: list[float] | list[list[float]]
    R: list[float] | list[list[float]]
    P0: list[float] | list[list[float]]
    note: str

    @classmethod
    def of(cls, tu: Tuning) -> TuningSummary:
        def compact(m: tuple[tuple[float, ...], ...]) -> list[float] | list[list[float]]:
            a = np.array(m)
            if np.count_nonzero(a - np.diag(np.diag(a))) == 0:
                return [float(v) for v in np.diag(a)]
            return [list(map(float, row)) for row in m]

        return cls(tu.q_kind, compact(tu.Q), compact(tu.R), compact(tu.P0), tu.note)


@dataclass(frozen=True)
class PlantSummary:
    """The simulated plant in ``summary.json`` (times in s)."""

    model: str
    t_end_s: float
    Ts_s: float
    substeps: int
    x0: dict[str, float]
    seed: int | None
    noise: dict[str, Any] | None


@dataclass(frozen=True)
class EKFSummary:
    """One filter in ``summary.json``: its model, discretisation, initial estimate and tunings."""

    model: str
    states: list[str]
    outputs: list[str]
    method: str
    Ts_s: float
    x0: dict[str, float]
    tuning: str
    q_kind: str
    Q_convention: str
    tunings: dict[str, TuningSummary]


@dataclass(frozen=True)
class ScenarioSummary:
    """The scenario's set-up for ``summary.json``: the plant and every filter (each tuning and the one used)."""

    plant: PlantSummary
    ekf: dict[str, EKFSummary]


def scenario_summary(sc: Scenario) -> ScenarioSummary:
    """The scenario's set-up for ``summary.json`` (:func:`driveobs.jsonfile.json_safe` writes it)."""
    pl = sc.plant
    plant = PlantSummary(
        pl.model.name, pl.t_end, pl.Ts, pl.substeps, dict(pl.x0), pl.seed, pl.noise.describe() if pl.noise else None
    )
    ekf = {}
    for e in sc.ekfs:
        used = e.used
        ekf[e.label] = EKFSummary(
            model=e.model.name,
            states=list(e.model.state_names),
            outputs=list(e.model.output_names),
            method=e.method,
            Ts_s=pl.Ts,
            x0=dict(zip(e.model.state_names, e.x0, strict=True)),
            tuning=e.tuning,
            q_kind=used.q_kind,
            Q_convention=(
                "Q per sample (discrete, as in the paper's figure ekf)"
                if used.q_kind == "discrete"
                else "Q is a spectral density, Q_d = Q Ts"
            ),
            tunings={tu.name: TuningSummary.of(tu) for tu in e.tunings},
        )
    return ScenarioSummary(plant, ekf)
