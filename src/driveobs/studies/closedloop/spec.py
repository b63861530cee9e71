"""Closed-loop scenario files: sensorless speed control of a plant, one run per observer.

A closed-loop scenario is a TOML file in the scenario folders (:func:`driveobs.studies.scenario.scenario_dirs`)
with a ``[closed_loop]`` table (that table is what marks it). Every key is checked; an unknown key is refused
naming the file, the table and the line (:mod:`driveobs.tomltable`)::

    [scenario]       title, paper, description
    [plant]          model | model_file, parameters, t_end, Ts, substeps
    [plant.x0]       initial states of the plant (optional; a state not given starts at 0)
    [closed_loop]    model | model_file, parameters: the controller's model (its gains come from its equations,
                     :func:`driveobs.simulation.sensorless.speed_control_tuning`); current_bandwidth,
                     speed_bandwidth (rad/s), i_max (A), v_max (V), decoupling (default true), speed_ref (a
                     profile, rad/s); an induction machine: flux (Wb, optional: the nominal of the model's
                     rotor-flux state); a synchronous machine: i_d (A, the d-current reference, default 0)
    [closed_loop.field]   the field-current controller of a machine with a rotor circuit (required for one,
                     refused for the others): i_ref (a profile, A), bandwidth (rad/s), v_max (V, default
                     none), v_min (V, default -v_max). A PI (simulation.control.FieldPI) on the plant's declared
                     rotor-circuit current, on the input that drives that circuit's flux linkage; its gains by
                     internal-model control from the controller model's equations (see :mod:`.run`)
    [load]           name: the plant's load torque, an input (driven by a profile) or a constant state
                     (``d/dt = 0``, the ``*_mech`` models' ``T_l``: imposed from the profile), found from the
                     plant; it must oppose the speed (``d f[speed]/d load < 0``). ``input`` (older files) is
                     the same for an input only. Then exactly one of
                     ``torque`` (a profile, N m) or ``per_line`` (an induction machine only: a profile in units
                     of the torque of the unobservability line at the largest speed reference and the rated
                     flux, ``T_l = r T_line``; r = 1 puts the operating point on the line, r < 0 is motoring)
    [noise]          optional measurement noise on the plant's outputs, which the controller and the observers
                     see (simulation.noise.MeasurementNoise with in_feedback): std = {output = sigma},
                     quantum = {output = LSB}, seed (an integer; required)
    [[injections]]   target (a set-point such as the field controller's ``<current>_ref``, or an open-loop
                     input), signal (a profile), runs (optional: the labels of the runs that get it,
                     ``sensored`` or observers; default every run)
    [lost_control]   angle (rad), speed_fraction, rated_speed (rad/s), min_duration (s)
    [monitor]        model: the model the observability monitor watches (:mod:`driveobs.monitor`)
    [observers.<label>]   kind (a key of :data:`~.registry.OBSERVER_KINDS`) and the kind's settings
    [[windows]]      name, t = [t0, t1], description

Profiles are written as in the other scenarios (a number or ``{type = "piecewise_linear", points = ...}``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Literal

import sympy as sp

from ...errors import DriveObsError, ScenarioError
from ...flux import InductionRoles, SynchronousFlux
from ...model import Model
from ...names import check_label
from ...report.metrics import Window
from ...simulation import Injection, MeasurementNoise, Profile
from ...tomltable import Table, read_toml
from ..scenario import _Loader, find_scenario
from .registry import ObserverSpec, read_observer

__all__ = [
    "ClosedLoopScenario",
    "ControllerSpec",
    "FieldSpec",
    "InjectionSpec",
    "LoadSpec",
    "LostControlRule",
    "NoiseSpec",
    "closed_loop_from_table",
    "is_closed_loop",
    "load_closed_loop",
]

#: the top-level table that marks a closed-loop scenario
MARK = "closed_loop"
#: the label of the sensored reference run (also a valid entry of ``[[injections]] runs``)
SENSORED = "sensored"


@dataclass(frozen=True)
class LostControlRule:
    """When a run has lost control: ``|angle_error| > angle`` or ``|omega_e - omega_ref| > speed_fraction *
    rated_speed``, sustained for at least ``min_duration`` seconds.

    Attributes
    ----------
    angle
        Angle-error limit, rad electrical (pi/4: 45 degrees).
    speed_fraction
        Speed-error limit as a fraction of ``rated_speed``.
    rated_speed
        The drive's rated electrical speed, rad/s (a rating: a model does not hold it).
    min_duration
        How long a violation must last, s.
    """

    angle: float
    speed_fraction: float
    rated_speed: float
    min_duration: float

    def __post_init__(self) -> None:
        for name in ("angle", "speed_fraction", "rated_speed", "min_duration"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ScenarioError(f"LostControlRule.{name}: must be a positive number, got {v!r}")
        if self.angle > math.pi:
            raise ScenarioError(f"LostControlRule.angle: at most pi rad, got {self.angle!r}")

    @property
    def speed_limit(self) -> float:
        """The speed-error limit, rad/s."""
        return self.speed_fraction * self.rated_speed


@dataclass(frozen=True)
class FieldSpec:
    """The field-current controller ``[closed_loop.field]``: its reference (A), bandwidth (rad/s) and voltage
    range (V); the current, the voltage and the gains are derived by :mod:`.run` from the models."""

    i_ref: Profile
    bandwidth: float
    v_max: float
    v_min: float | None


@dataclass(frozen=True)
class ControllerSpec:
    """The speed controller: its model (the source of its gains), bandwidths, limits and reference; the d
    current of a synchronous machine and the field controller of a machine with a rotor circuit."""

    model: Model
    current_bandwidth: float
    speed_bandwidth: float
    i_max: float
    v_max: float
    flux: float | None
    decoupling: bool
    speed_ref: Profile
    i_d: float = 0.0
    field: FieldSpec | None = None


@dataclass(frozen=True)
class LoadSpec:
    """The load torque ``[load]``: the plant's symbol, whether it is an ``"input"`` or a constant ``"state"``,
    and its profile, in N m (``unit = "N m"``) or in units of the line torque (``unit = "per_line"``)."""

    name: str
    kind: Literal["input", "state"]
    profile: Profile
    unit: Literal["N m", "per_line"]


@dataclass(frozen=True)
class NoiseSpec:
    """Measurement noise ``[noise]`` on the plant's outputs (seen by the controller and the observers)."""

    noise: MeasurementNoise
    seed: int


@dataclass(frozen=True)
class InjectionSpec:
    """A signal added to a set-point or an open-loop input; ``runs``: the run labels that get it (``None``:
    every run)."""

    injection: Injection
    runs: tuple[str, ...] | None

    def applies_to(self, label: str) -> bool:
        """Whether the run ``label`` gets this injection."""
        return self.runs is None or label in self.runs


@dataclass(frozen=True)
class ClosedLoopScenario:
    """A closed-loop scenario file (see the module docstring)."""

    name: str
    source: Path
    title: str
    paper: str
    description: str
    plant: Model
    t_end: float
    Ts: float
    substeps: int
    controller: ControllerSpec
    load: LoadSpec
    lost_control: LostControlRule
    monitor_model: Model
    observers: tuple[ObserverSpec, ...]
    windows: tuple[Window, ...]
    x0: tuple[tuple[str, float], ...] = ()
    noise: NoiseSpec | None = None
    injections: tuple[InjectionSpec, ...] = ()

    @property
    def load_input(self) -> str:
        """The plant's load-torque symbol (an input or a constant state)."""
        return self.load.name

    def shortened(self, t_end: float) -> ClosedLoopScenario:
        """The same scenario up to ``t_end`` (windows cut, those starting after it dropped)."""
        import dataclasses

        wins = tuple(
            Window(w.name, w.t0, min(w.t1, t_end), w.description) for w in self.windows if w.t0 < t_end - self.Ts
        )
        return dataclasses.replace(self, t_end=t_end, windows=wins)


def is_closed_loop(name_or_path: str | os.PathLike[str]) -> bool:
    """Whether the scenario (by name or path) is a closed-loop one (its file has a ``[closed_loop]`` table)."""
    path = find_scenario(name_or_path)
    top = read_toml(path, "scenario file", ScenarioError, top_title="(top level)")
    return top.has(MARK)


def load_closed_loop(name_or_path: str | os.PathLike[str]) -> ClosedLoopScenario:
    """Load a closed-loop scenario by name or path.

    Raises
    ------
    ScenarioError
        If the file is not found or wrong (the message names the file, the table, the key and its line).
    """
    path = find_scenario(name_or_path)
    top = read_toml(path, "scenario file", ScenarioError, top_title="(top level)")
    try:
        check_label(path.stem, f"{path}: the scenario name (the file name)")
    except DriveObsError as exc:
        raise ScenarioError(str(exc)) from None
    return _read(path, top)


def closed_loop_from_table(path: Path, top: Table) -> ClosedLoopScenario:
    """A closed-loop scenario from its parsed top-level table (``path``: the file it names in errors), e.g. a
    scenario file edited in memory by a sweep (:mod:`driveobs.studies.sweep`)."""
    return _read(path, top)


def _read(path: Path, top: Table) -> ClosedLoopScenario:
    loader = _Loader(path)
    head = top.table("scenario")
    title = head.string("title", multiline=True)
    paper = head.string("paper", "", multiline=True)
    description = head.string("description", "", multiline=True)
    head.done()
    pt = top.table("plant")
    plant = loader.model(pt)
    t_end = pt.number("t_end", positive=True)
    Ts = pt.number("Ts", positive=True)
    substeps = pt.integer("substeps", 1, minimum=1)
    x0_tab = pt.table("x0", None)
    x0 = loader.state_values(x0_tab, plant, complete=False) if x0_tab is not None else {}
    pt.done()
    controller = _controller(top.table(MARK), loader, plant)
    load = _load(top.table("load"), loader, plant)
    noise = _noise(top.table("noise", None), loader, plant)
    lc = top.table("lost_control")
    rule = lc.wrap(
        None,
        lambda: LostControlRule(
            lc.number("angle", positive=True),
            lc.number("speed_fraction", positive=True),
            lc.number("rated_speed", positive=True),
            lc.number("min_duration", positive=True),
        ),
    )
    lc.done()
    mt = top.table("monitor")
    monitor_model = loader.model(mt)
    mt.done()
    ot = top.table("observers")
    observers = []
    for label in ot:
        ot.checked(label, label, check_label, "label")
        if label == SENSORED:
            raise ot.error(label, f"the label {SENSORED!r} is the sensored reference run's")
        observers.append(read_observer(label, ot.table(label), loader))
    ot.done()
    if not observers:
        raise ot.error(None, "at least one observer is needed")
    injections = _injections(top, loader, {SENSORED, *(o.label for o in observers)})
    windows = loader.windows(top)
    top.done()
    return ClosedLoopScenario(
        path.stem,
        path,
        title,
        paper,
        description,
        plant,
        t_end,
        Ts,
        substeps,
        controller,
        load,
        rule,
        monitor_model,
        tuple(observers),
        windows,
        tuple(x0.items()),
        noise,
        injections,
    )


def _controller(ct: Table, loader: _Loader, plant: Model) -> ControllerSpec:
    model = loader.model(ct)
    roles = model.flux
    induction = isinstance(roles, InductionRoles)
    if ct.has("flux") and not induction:
        raise ct.error("flux", f"only an induction machine has a rotor-flux level (model {model.name!r})")
    if ct.has("i_d") and induction:
        raise ct.error("i_d", f"the d current of the induction machine {model.name!r} follows from its flux")
    plant_rotor = plant.flux.rotor_currents if isinstance(plant.flux, SynchronousFlux) else ()
    field_tab = ct.table("field", None)
    if plant_rotor and field_tab is None:
        raise ct.child_error(
            "field", f"the plant {plant.name!r} has the rotor circuit {plant_rotor[0]!r}: a field controller is needed"
        )
    if field_tab is not None and not plant_rotor:
        raise ct.child_error("field", f"the plant {plant.name!r} declares no rotor circuit to control")
    field = None
    if field_tab is not None:
        field = FieldSpec(
            loader.profile(field_tab, "i_ref", field_tab.raw("i_ref")),
            field_tab.number("bandwidth", positive=True),
            field_tab.number("v_max", math.inf, positive=True, allow_inf=True),
            field_tab.number("v_min", None),
        )
        if field.v_min is not None and not field.v_min < field.v_max:
            raise field_tab.error("v_min", f"must be below v_max = {field.v_max!r}, got {field.v_min!r}")
        field_tab.done()
    spec = ControllerSpec(
        model,
        ct.number("current_bandwidth", positive=True),
        ct.number("speed_bandwidth", positive=True),
        ct.number("i_max", positive=True),
        ct.number("v_max", positive=True, allow_inf=True),
        ct.number("flux", None, positive=True),
        ct.boolean("decoupling", True),
        loader.profile(ct, "speed_ref", ct.raw("speed_ref")),
        ct.number("i_d", 0.0),
        field,
    )
    ct.done()
    return spec


def _load(lt: Table, loader: _Loader, plant: Model) -> LoadSpec:
    """``[load]``: the load's symbol found among the plant's inputs or constant states, and its profile."""
    if lt.has("name") == lt.has("input"):
        raise lt.error("name", "give the load torque's symbol as name (an input or a constant state of the plant)")
    kind: Literal["input", "state"]
    if lt.has("input"):
        key, name, kind = "input", lt.string("input"), "input"
        loader.name_in(lt, "input", name, plant.input_names, "an input", plant)
    else:
        key, name = "name", lt.string("name")
        kind = "input" if name in plant.input_names else "state"
        if name not in plant.input_names and name not in _constant_states(plant):
            raise lt.error(
                "name",
                f"{name!r} is neither an input nor a constant state (d/dt = 0) of model {plant.name!r} (inputs: "
                f"{', '.join(plant.input_names) or 'none'}; constant states: "
                f"{', '.join(_constant_states(plant)) or 'none'})",
            )
    lt.wrap(key, lambda: _check_opposes_speed(plant, name))
    if lt.has("torque") == lt.has("per_line"):
        raise lt.error("torque", "give exactly one of torque (N m) or per_line (units of the line torque)")
    if lt.has("per_line"):
        if not isinstance(plant.flux, InductionRoles):
            raise lt.error("per_line", f"the plant {plant.name!r} is not an induction machine: it has no line torque")
        spec = LoadSpec(name, kind, loader.profile(lt, "per_line", lt.raw("per_line")), "per_line")
    else:
        spec = LoadSpec(name, kind, loader.profile(lt, "torque", lt.raw("torque")), "N m")
    lt.done()
    return spec


def _constant_states(model: Model) -> list[str]:
    f = model.expand(model.f)
    return [s for s, e in zip(model.state_names, f, strict=True) if sp.sympify(e) == 0]


def _check_opposes_speed(plant: Model, name: str) -> None:
    """The load must act on the speed against it: ``d f[speed]/d load`` a negative number."""
    roles = plant.flux
    if not isinstance(roles, (SynchronousFlux, InductionRoles)):
        raise ScenarioError(f"model {plant.name!r} declares no machine roles: its speed state is not known")
    f = dict(zip(plant.state_names, plant.expand(plant.f), strict=True))
    zero = {v.symbol: sp.Integer(0) for v in (*plant.states, *plant.inputs)}
    value = sp.diff(f[roles.speed], plant.sym(name)).xreplace(plant.numeric_substitution()).xreplace(zero)
    try:
        gain = float(value)
    except TypeError:
        raise ScenarioError(f"model {plant.name!r}: d f[{roles.speed}]/d {name} is not a number ({value})") from None
    if not (math.isfinite(gain) and gain < 0.0):
        raise ScenarioError(
            f"model {plant.name!r}: {name!r} does not act against the speed {roles.speed!r} "
            f"(d f[{roles.speed}]/d {name} = {gain:g}; a load torque needs a negative one)"
        )


def _noise(nt: Table | None, loader: _Loader, plant: Model) -> NoiseSpec | None:
    if nt is None:
        return None
    std = loader.output_values(nt, "std", plant)
    quantum = loader.output_values(nt, "quantum", plant)
    seed = nt.integer("seed", minimum=0)
    nt.done()
    return NoiseSpec(nt.wrap(None, lambda: MeasurementNoise(std, quantum, in_feedback=True)), seed)


def _injections(top: Table, loader: _Loader, labels: set[str]) -> tuple[InjectionSpec, ...]:
    out = []
    for inj in top.tables("injections"):
        target = inj.string("target")
        signal = loader.profile(inj, "signal", inj.raw("signal"))
        runs = inj.strings("runs", None)
        if runs is not None:
            unknown = [r for r in runs if r not in labels] or ([] if runs else ["[]"])
            if unknown:
                listed = ", ".join(sorted(labels))
                raise inj.error("runs", f"{unknown[0]!r} is not a run of this scenario (runs: {listed})")
        injection = inj.wrap(None, partial(Injection, target, signal))
        out.append(InjectionSpec(injection, tuple(runs) if runs else None))
        inj.done()
    return tuple(out)
