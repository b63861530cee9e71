"""Run a closed-loop scenario: sensorless speed control of a machine (an induction machine across its
unobservability line, a synchronous machine through standstill), once with the plant's true field angle and
speed (the sensored reference) and once per observer.

The load torque is an absolute profile (N m) or, for an induction machine, written in units of the torque of
the unobservability line (paper, section 4.4: the stator frequency ``omega_s = 0``), derived by driveobs from
the plant's equations (:func:`driveobs.observability.conditions.unobservability_line`) at the rated flux of
the controller (:func:`driveobs.simulation.sensorless.speed_control_tuning`) and the largest speed reference:
with the speed held at the reference, ``T_l = T_line`` puts the operating point on the line. A load that is an
input of the plant follows its profile (:class:`~driveobs.simulation.InputProfile`); a constant state of the
plant (the ``*_mech`` models' ``T_l``) is imposed from it (:class:`~driveobs.simulation.ImposedState`).

A machine with a rotor circuit (the wound-rotor synchronous machine's field) has a field-current PI
(:class:`~driveobs.simulation.FieldPI`) on its declared rotor-circuit current, on the input that drives that
circuit's flux linkage (``d psi_r/dt`` along ``f`` depends on it: found from the equations), run before the
speed controller in every sample (so that the observers read the field voltage applied over the last sample).
Its gains by internal-model control at the scenario's bandwidth ``w_f`` from the controller model's equations
at the field point: ``L_r = 1/(d f[i_r]/d v_r)``, ``R_r = -L_r d f[i_r]/d i_r``, ``k_p = L_r w_f``,
``k_i = R_r w_f``; its integrator starts at the steady-state voltage of ``f[i_r] = 0`` at the first reference.
The speed controller of such a machine is tuned on the controller's model with the rotor circuit *held* by
that PI: ``f[i_r] = 0`` solved for ``v_r`` and substituted, ``i_r`` replaced by the largest magnitude of its
reference (so the speed loop's torque constant and the back-EMF decoupling include the field).

``lost_control`` (per window and per run): the angle error ``|theta_hat - theta_field|`` above
``[lost_control] angle`` (45 degrees electrical in the shipped scenarios) or the speed error
``|omega - omega_ref|`` (the plant's declared speed) above ``speed_fraction * rated_speed`` (20 % of the rated
speed), sustained for at least ``min_duration`` seconds. It is judged inside the scenario's windows only (the
magnetisation before the first window, where the field angle is not defined yet, is not judged); a window has
lost control when a sustained violation overlaps it.

Output layout::

    DIR/recording.parquet            the sensored reference run: t, every state and input under its symbol
                                     name, the controller's channels, the derived true states (e.g. T_r)
    DIR/<observer>/estimates.parquet the closed loop with that observer: its true states (the plant runs
                                     differently with every observer), the references and the estimates
                                     (theta_hat, omega_hat, the observer's outputs, angle_error)
    DIR/summary.json                 per run and per window: RMS and maximum speed error, speed-estimation
                                     error and angle error, lost_control, the monitor's flag spans (true
                                     signals and estimates), line crossings, wall times and simulated seconds
                                     per wall second
    DIR/figures/*.png                speed, angle error; an induction machine also the operating point over
                                     the unobservability line
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp
from numpy.typing import NDArray

from ...errors import DriveObsError, ScenarioError
from ...flux import InductionRoles, SynchronousFlux, rotor_frame_symbol
from ...jsonfile import OMIT_IF_NONE, json_safe, write_json
from ...model import Model
from ...monitor import flag_spans, induction_indicators, monitor_recording
from ...observability.conditions import induction_conditions, unobservability_line
from ...observers.base import ObserverStep
from ...outdir import check_output_folder
from ...recording import Recording
from ...report.figures import Line, new_figure, save_png, time_figure
from ...report.metrics import Window, window_mask
from ...simulation import FieldPI, ImposedState, InputProfile, Piece, Profile, simulate
from ...simulation.profiles import Scaled
from ...simulation.sensorless import (
    SensorlessSpeedControl,
    SpeedControlTuning,
    speed_control_tuning,
    stator_voltages,
    true_field_observer,
)
from ...version import __version__
from ..sweep.truth import true_states
from .spec import SENSORED, ClosedLoopScenario, FieldSpec, LostControlRule, load_closed_loop

__all__ = [
    "ClosedLoopRun",
    "ClosedLoopSummary",
    "LineSummary",
    "RunSummary",
    "RunTimings",
    "WindowMetrics",
    "held_rotor",
    "lost_control_spans",
    "reproduce_closed_loop",
    "run_closed_loop",
    "write_closed_loop",
]

FloatArray = NDArray[np.float64]
_COLOURS = ("black", "tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")


# ---------------------------------------------------------------------------------------------- summary
@dataclass(frozen=True)
class LineSummary:
    """The unobservability line ``omega_e = slope T_m`` at the rated flux and the load unit derived from it."""

    model: str
    psi_rd: float
    slope: float
    speed_ref: float
    T_line: float
    units: dict[str, str] = field(
        default_factory=lambda: {"psi_rd": "Wb", "slope": "rad/s/(N m)", "speed_ref": "rad/s", "T_line": "N m"}
    )


@dataclass(frozen=True)
class WindowMetrics:
    """The metrics of one run in one window (errors in rad/s and rad; ``None`` where no sample is finite).

    ``speed_error = omega - omega_ref`` (control; ``omega`` the plant's declared speed state),
    ``speed_estimation_error = omega_hat - omega``, ``omega_s_mean`` the mean stator frequency of an induction
    machine (``None`` for a synchronous one),
    ``angle_error = theta_hat - theta_field`` wrapped; ``monitor_flag``: the spans (clipped to the window)
    where the monitor's flag "observability not guaranteed" is raised, from the true signals (``true``) and
    from the observer's estimates (``estimated``, when the observer estimates the monitor's whole state).
    """

    t: list[float]
    description: str
    samples: int
    speed_error_rms: float | None
    speed_error_max: float | None
    speed_estimation_error_rms: float | None
    speed_estimation_error_max: float | None
    angle_error_rms: float | None
    angle_error_max: float | None
    omega_s_mean: float | None
    lost_control: bool
    lost_control_spans: list[list[float]]
    monitor_flag: dict[str, list[list[float]]]


@dataclass(frozen=True)
class RunTimings:
    """Wall times of one run, s: building the observer, compiling the loop (a short warm-up run), the
    simulation itself; and simulated seconds per wall second of the closed loop (compiled)."""

    build: float
    compile: float
    simulate: float
    simulated_per_wall_second: float


@dataclass(frozen=True)
class RunSummary:
    """One closed-loop run (the sensored reference or an observer)."""

    kind: str
    citation: str
    model: str | None
    settings: dict[str, Any]
    lost_control: bool
    lost_control_at: float | None
    lost_control_spans: list[list[float]]
    line_crossings: list[float]
    windows: dict[str, WindowMetrics]
    monitor: dict[str, Any]
    timings_s: RunTimings


@dataclass(frozen=True)
class ClosedLoopSummary:
    """``summary.json`` of a closed-loop scenario (fields in order, see the module docstring)."""

    scenario: str
    title: str
    paper: str
    source: str
    driveobs_version: str
    description: str
    plant: str
    Ts: float
    t_end: float
    samples: int
    controller: dict[str, Any]
    line: LineSummary | None
    load: dict[str, Any]
    noise: dict[str, Any] | None
    injections: list[dict[str, Any]]
    lost_control_rule: dict[str, Any]
    runs: dict[str, RunSummary]
    timings_s: dict[str, float]
    figures: list[str] | None = field(default=None, metadata=OMIT_IF_NONE)


@dataclass(frozen=True)
class ClosedLoopRun:
    """The results of a closed-loop scenario: per run (``sensored`` first) its recording (true states,
    derived true states, the controller's and the observer's channels) and its true indicators."""

    scenario: ClosedLoopScenario
    recordings: dict[str, Recording]
    indicators: dict[str, dict[str, FloatArray]]
    monitor_spans: dict[str, list[tuple[float, float]]]
    summary: ClosedLoopSummary


# ---------------------------------------------------------------------------------------------- metrics
def lost_control_spans(
    t: FloatArray, angle_error: FloatArray, speed_error: FloatArray, rule: LostControlRule
) -> list[tuple[float, float]]:
    """The spans where ``|angle_error| > rule.angle`` or ``|speed_error| > rule.speed_limit`` for at least
    ``rule.min_duration`` seconds (see the module docstring)."""
    bad = (np.abs(angle_error) > rule.angle) | (np.abs(speed_error) > rule.speed_limit)
    spans = flag_spans(t, bad.astype(float))
    return [(a, b) for a, b in spans if b - a >= rule.min_duration - 1e-12]


def _clip(spans: Sequence[tuple[float, float]], w: Window) -> list[list[float]]:
    return [[max(a, w.t0), min(b, w.t1)] for a, b in spans if b > w.t0 and a < w.t1]


def _stat(values: FloatArray) -> tuple[float | None, float | None]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return None, None
    return float(np.sqrt(np.mean(v * v))), float(np.max(np.abs(v)))


def _speed(model: Model) -> str:
    """The plant's declared speed state."""
    roles = model.flux
    assert isinstance(roles, (SynchronousFlux, InductionRoles))  # the sensorless loop refuses any other model
    return roles.speed


def _window_metrics(
    rec: Recording,
    ind: Mapping[str, FloatArray],
    w: Window,
    lost: Sequence[tuple[float, float]],
    flags: Mapping[str, Sequence[tuple[float, float]]],
    speed: str,
) -> WindowMetrics:
    m = window_mask(rec.t, w)
    w_err = rec[speed][m] - rec["omega_ref"][m]
    e_err = rec["omega_hat"][m] - rec[speed][m]
    a_err = rec["angle_error"][m]
    ws = ind["omega_s"][m] if "omega_s" in ind else np.zeros(0)
    ws = ws[np.isfinite(ws)]
    clipped = _clip(lost, w)
    return WindowMetrics(
        [w.t0, w.t1],
        w.description,
        int(m.sum()),
        *_stat(w_err),
        *_stat(e_err),
        *_stat(a_err),
        float(np.mean(ws)) if ws.size else None,
        bool(clipped),
        clipped,
        {k: _clip(v, w) for k, v in flags.items()},
    )


def _crossings(t: FloatArray, distance: FloatArray, windows: Sequence[Window]) -> list[float]:
    """Times where the operating point crosses the line (``omega_e - omega_e_line`` changes sign) inside the
    windows' span (the flux is established there)."""
    lo, hi = min(w.t0 for w in windows), max(w.t1 for w in windows)
    sel = (t >= lo) & (t <= hi) & np.isfinite(distance)
    tt, d = t[sel], np.sign(distance[sel])
    change = np.nonzero(d[1:] * d[:-1] < 0)[0]
    return [float(0.5 * (tt[i] + tt[i + 1])) for i in change]


# ---------------------------------------------------------------------------------------------- running
def _line(sc: ClosedLoopScenario, tuning: SpeedControlTuning) -> LineSummary | None:
    """The line at the rated flux and the largest speed reference, from the plant's equations (``None`` for a
    synchronous machine)."""
    if not isinstance(sc.plant.flux, InductionRoles):
        return None
    if tuning.psi_ref is None:
        raise ScenarioError(f"{sc.source}: [closed_loop] {sc.controller.model.name!r} is not an induction machine")
    try:
        ul = unobservability_line(induction_conditions(sc.plant))
        slope = float(ul.omega_e(1.0, tuning.psi_ref, sc.plant.parameter_values))
    except DriveObsError as exc:
        raise ScenarioError(f"{sc.source}: [plant] {exc}") from None
    t = np.arange(round(sc.t_end / sc.Ts) + 1) * sc.Ts
    ref = sc.controller.speed_ref(t)
    w = float(ref[int(np.argmax(np.abs(ref)))])
    if w == 0.0 or slope == 0.0:
        raise ScenarioError(f"{sc.source}: [closed_loop] speed_ref: the line torque needs a nonzero speed reference")
    return LineSummary(sc.plant.name, tuning.psi_ref, slope, w, w / slope)


def _tuning(sc: ClosedLoopScenario) -> SpeedControlTuning:
    c = sc.controller
    try:
        model = c.model if c.field is None else held_rotor(c.model, _field_level(sc, c.field))
        return speed_control_tuning(
            model,
            current_bandwidth=c.current_bandwidth,
            speed_bandwidth=c.speed_bandwidth,
            i_max=c.i_max,
            v_max=c.v_max,
            flux=c.flux,
            i_d=c.i_d if isinstance(model.flux, SynchronousFlux) else 0.0,
            decoupling=c.decoupling,
        )
    except DriveObsError as exc:
        raise ScenarioError(f"{sc.source}: [closed_loop] {exc}") from None


# ---------------------------------------------------------------------------------------------- the field circuit
def _time_grid(sc: ClosedLoopScenario) -> FloatArray:
    return np.asarray(np.arange(round(sc.t_end / sc.Ts) + 1) * sc.Ts, dtype=np.float64)


def _field_level(sc: ClosedLoopScenario, field: FieldSpec) -> float:
    """The field current the speed loop is tuned at: the reference's largest magnitude over the run."""
    ref = field.i_ref(_time_grid(sc))
    return float(ref[int(np.argmax(np.abs(ref)))])


def _rotor_circuit(model: Model) -> tuple[str, str, sp.Expr]:
    """The one rotor circuit of a synchronous machine: its current state, the input that drives its flux
    linkage (the only input in ``d psi_r/dt`` along ``f``, at the field point and at a generic point, up to
    1e-9 of the largest input coefficient) and ``f[i_r]``.

    Raises
    ------
    ScenarioError
        If the model declares not exactly one rotor circuit, or not exactly one input drives its flux linkage.
    """
    roles = model.flux
    if not isinstance(roles, SynchronousFlux) or len(roles.rotor) != 1:
        n = len(roles.rotor) if isinstance(roles, SynchronousFlux) else 0
        raise ScenarioError(f"model {model.name!r}: a field controller needs exactly one rotor circuit, it has {n}")
    current, psi = roles.rotor[0]
    theta = model.sym(roles.angle)
    i_a, i_b = (model.sym(n) for n in roles.stator)
    c, s = sp.cos(theta), sp.sin(theta)
    dq = {rotor_frame_symbol("i_sd"): c * i_a + s * i_b, rotor_frame_symbol("i_sq"): -s * i_a + c * i_b}
    psi_x = sp.sympify(model.expand(psi)).xreplace(dq).xreplace(model.numeric_substitution())
    f = sp.Matrix(model.expand(model.f)).xreplace(model.numeric_substitution())
    rate = (sp.Matrix([psi_x]).jacobian(model.x) * f)[0]
    points = [
        {v.symbol: sp.Integer(0) for v in (*model.states, *model.inputs)},
        {v.symbol: sp.Float(0.37 + 0.11 * k) for k, v in enumerate((*model.states, *model.inputs))},
    ]
    gains = np.array([[abs(float(sp.diff(rate, u.symbol).xreplace(p))) for u in model.inputs] for p in points])
    if not np.all(np.isfinite(gains)):
        raise ScenarioError(f"model {model.name!r}: d psi_{current}/dt is not finite at the field point")
    # zero up to rounding: the stator voltages cancel from d psi_r/dt of a wound rotor only in exact arithmetic
    drive = [u.name for j, u in enumerate(model.inputs) if np.any(gains[:, j] > 1e-9 * max(float(gains.max()), 1e-300))]
    if len(drive) != 1:
        raise ScenarioError(
            f"model {model.name!r}: expected one input driving the flux linkage of the rotor circuit {current!r}, "
            f"found {', '.join(drive) or 'none'}"
        )
    return current, drive[0], f[model.state_names.index(current)]


def _held_voltage(model: Model, current: str, voltage: str, f_r: sp.Expr) -> sp.Expr:
    """``v_r`` solved from ``f[i_r] = 0`` (the rotor circuit held at a constant current)."""
    v = model.sym(voltage)
    sol = sp.solve(sp.Eq(f_r, 0), v, dict=True)
    if len(sol) != 1:
        raise ScenarioError(f"model {model.name!r}: d {current}/dt = 0 has no unique solution for {voltage!r}")
    return sp.sympify(sol[0][v])


def held_rotor(model: Model, level: float) -> Model:
    """The synchronous machine ``model`` with its rotor circuit held at the current ``level`` by a field
    controller: ``f[i_r] = 0`` solved for the rotor voltage and substituted, ``i_r = level`` in every equation
    and flux linkage; the rotor current's state, its voltage input and the outputs that read it are removed.

    Raises
    ------
    ScenarioError
        If the model has not exactly one rotor circuit or its voltage cannot be solved for (see
        :func:`_rotor_circuit`).
    """
    import dataclasses

    current, voltage, f_r = _rotor_circuit(model)
    v_held = _held_voltage(model, current, voltage, f_r)
    r = model.sym(current)
    sub_v = {model.sym(voltage): v_held}
    sub_r = {r: sp.Float(level)}
    f = model.expand(model.f)
    keep = [j for j, n in enumerate(model.state_names) if n != current]
    roles = model.flux
    assert isinstance(roles, SynchronousFlux)  # _rotor_circuit checked it
    flux = SynchronousFlux(
        roles.stator,
        roles.angle,
        roles.speed,
        sp.sympify(model.expand(roles.psi_sd)).xreplace(sub_r),
        sp.sympify(model.expand(roles.psi_sq)).xreplace(sub_r),
        (),
    )
    try:
        return dataclasses.replace(
            model,
            name=f"{model.name}_field_held",
            states=tuple(model.states[j] for j in keep),
            inputs=tuple(u for u in model.inputs if u.name != voltage),
            dynamics=tuple(sp.sympify(f[j]).xreplace(sub_v).xreplace(sub_r) for j in keep),
            outputs=tuple(o for o in model.outputs if r not in model.expand(o.expr).free_symbols),
            derived=(),
            flux=flux,
        )
    except DriveObsError as exc:
        raise ScenarioError(f"model {model.name!r} with {current!r} held: {exc}") from None


def _field_controller(sc: ClosedLoopScenario, field: FieldSpec) -> tuple[FieldPI, dict[str, Any]]:
    """The field PI on the plant's rotor circuit, its gains from the controller model (module docstring)."""
    model = sc.controller.model
    try:
        current, voltage, f_r = _rotor_circuit(model)
        plant_current, plant_voltage, _ = _rotor_circuit(sc.plant)
        roles = model.flux
        assert isinstance(roles, SynchronousFlux)
        point = {v.symbol: sp.Integer(0) for v in (*model.states, *model.inputs)}
        i0 = float(field.i_ref(np.zeros(1))[0])
        b = float(sp.diff(f_r, model.sym(voltage)).xreplace(point))
        if not (math.isfinite(b) and b > 0.0):
            raise ScenarioError(f"model {model.name!r}: d f[{current}]/d {voltage} = {b:g} must be positive")
        L = 1.0 / b
        R = -L * float(sp.diff(f_r, model.sym(current)).xreplace(point))
        if not (math.isfinite(R) and R >= 0.0):
            raise ScenarioError(f"model {model.name!r}: the rotor circuit {current!r} has a negative resistance")
        v_init = float(_held_voltage(model, current, voltage, f_r).xreplace({**point, model.sym(current): i0}))
        w = field.bandwidth
        pi = FieldPI(
            field.i_ref,
            L * w,
            R * w,
            v_max=field.v_max,
            v_min=field.v_min,
            current=plant_current,
            voltage=plant_voltage,
            v_init=v_init,
        )
    except DriveObsError as exc:
        raise ScenarioError(f"{sc.source}: [closed_loop.field] {exc}") from None
    info = {"current": plant_current, "voltage": plant_voltage, "L": L, "R": R, "level": _field_level(sc, field)}
    return pi, info | pi.describe()


@dataclass(frozen=True)
class _Drive:
    """What every run of a scenario shares: the speed controller's tuning, the load, the field controller and
    the stator voltages the speed controller drives (empty: found by it from the plant)."""

    tuning: SpeedControlTuning
    load: Piece
    field: FieldPI | None
    voltages: tuple[str, ...]


def _drive(sc: ClosedLoopScenario, tuning: SpeedControlTuning, line: LineSummary | None) -> _Drive:
    spec = sc.load
    if spec.unit == "per_line":
        if line is None:
            raise ScenarioError(f"{sc.source}: [load] per_line: the plant {sc.plant.name!r} has no line torque")
        profile: Profile = Scaled(spec.profile, line.T_line)
    else:
        profile = spec.profile
    load: Piece = InputProfile(spec.name, profile) if spec.kind == "input" else ImposedState(spec.name, profile)
    field = None
    voltages: tuple[str, ...] = ()
    if sc.controller.field is not None:
        field, _ = _field_controller(sc, sc.controller.field)
        try:
            voltages = stator_voltages(held_rotor(sc.plant, _field_level(sc, sc.controller.field)))
        except DriveObsError as exc:
            raise ScenarioError(f"{sc.source}: [plant] {exc}") from None
    return _Drive(tuning, load, field, voltages)


def _simulate(
    sc: ClosedLoopScenario, observer: ObserverStep, drive: _Drive, label: str
) -> tuple[Recording, float, float]:
    """The closed loop with ``observer`` (the run ``label``): the recording, the compile time (a warm-up run of
    ten samples) and the simulation's wall time."""
    tu = drive.tuning
    ctrl = SensorlessSpeedControl(observer, sc.controller.speed_ref, tu.i_d_ref, tu.config, voltages=drive.voltages)
    controllers: list[Piece] = [ctrl] if drive.field is None else [drive.field, ctrl]
    meta = {"scenario": sc.name, "scenario_file": str(sc.source), "observer": observer.name}
    common: dict[str, Any] = {
        "Ts": sc.Ts,
        "substeps": sc.substeps,
        "x0": dict(sc.x0),
        "drivers": [drive.load],
        "controllers": controllers,
        "injections": [i.injection for i in sc.injections if i.applies_to(label)],
    }
    if sc.noise is not None:
        common.update(noise=sc.noise.noise, seed=sc.noise.seed)
    try:
        t0 = time.perf_counter()
        simulate(sc.plant, t_end=10 * sc.Ts, **common)
        t_compile = time.perf_counter() - t0
        t0 = time.perf_counter()
        rec = simulate(sc.plant, t_end=sc.t_end, metadata=meta, **common)
        t_sim = time.perf_counter() - t0
    except DriveObsError as exc:
        raise ScenarioError(f"{sc.source}: run {label!r}: {exc}") from None
    return rec, t_compile, t_sim


def _indicators(model: Model, x: Mapping[str, FloatArray], u: Mapping[str, FloatArray]) -> dict[str, FloatArray]:
    """The true indicators of section 4.4 along the run: ``omega_s``, ``T_m`` and the rest of
    :func:`driveobs.monitor.induction_indicators`, the flux ``psi_rd`` and the speed's distance from the line;
    none for a synchronous machine (its observability is the monitor's, see :func:`_evaluate`)."""
    if not isinstance(model.flux, InductionRoles):
        return {}
    res = induction_indicators(model, {**x, **u}, determinant=False)
    roles = model.flux
    assert isinstance(roles, InductionRoles)  # induction_indicators refuses any other model
    psi = np.hypot(x[roles.rotor_flux[0]], x[roles.rotor_flux[1]])
    with np.errstate(divide="ignore", invalid="ignore"):  # NaN where the flux vanishes (t = 0)
        w_line = unobservability_line(induction_conditions(model)).omega_e(res["T_m"], psi, model.parameter_values)
    out = {k: np.asarray(v, dtype=float) for k, v in res.items()}
    out.update(psi_rd=psi, omega_e_line=w_line, omega_e_minus_line=np.asarray(x[roles.speed], dtype=float) - w_line)
    return {k: np.broadcast_to(v, psi.shape).copy() for k, v in out.items()}


def _evaluate(
    sc: ClosedLoopScenario, rec: Recording, observer: ObserverStep
) -> tuple[Recording, dict[str, FloatArray], dict[str, Any], dict[str, list[tuple[float, float]]]]:
    """The recording with the monitor model's derived true states, the true indicators, the monitor's
    summaries and flag spans (true signals, and the estimates when the observer estimates every state)."""
    m = sc.monitor_model
    try:
        x = true_states(m, sc.plant, rec, sc.plant.parameter_values)
    except DriveObsError as exc:
        raise ScenarioError(f"{sc.source}: [monitor] {exc}") from None
    extra = {s: v for s, v in x.items() if s not in rec}
    rec = rec.with_channels(extra, {v.name: v.unit for v in m.states if v.name in extra}) if extra else rec
    ind = _indicators(m, x, {n: np.asarray(rec[n], dtype=float) for n in m.input_names})
    true_mon = monitor_recording(rec, m, determinant=False)
    summaries: dict[str, Any] = {"true": true_mon.summary}
    spans = {"true": list(true_mon.spans)}
    hats = {s: f"{s}_hat" for s in m.state_names}
    if all(h in observer.outputs for h in hats.values()):
        est = rec.with_channels({s: rec[h] for s, h in hats.items()})
        est_mon = monitor_recording(est, m, determinant=False)
        summaries["estimated"] = est_mon.summary
        spans["estimated"] = list(est_mon.spans)
    else:
        summaries["estimated"] = None
        summaries["estimated_reason"] = f"the observer does not estimate every state of {m.name!r}"
    return rec, ind, summaries, spans


def _one_run(
    sc: ClosedLoopScenario,
    observer: ObserverStep,
    drive: _Drive,
    label: str,
    meta: tuple[str, str | None, dict[str, Any], float],
) -> tuple[Recording, dict[str, FloatArray], list[tuple[float, float]], RunSummary]:
    kind, model_name, settings, t_build = meta
    rec, t_compile, t_sim = _simulate(sc, observer, drive, label)
    rec, ind, mon, spans = _evaluate(sc, rec, observer)
    t = rec.t
    speed = _speed(sc.plant)
    speed_err = rec[speed] - rec["omega_ref"]
    judged = np.zeros(t.shape, dtype=bool)
    for w in sc.windows:
        judged |= window_mask(t, w)
    lost = lost_control_spans(
        t, np.where(judged, rec["angle_error"], 0.0), np.where(judged, speed_err, 0.0), sc.lost_control
    )
    windows = {w.name: _window_metrics(rec, ind, w, lost, spans, speed) for w in sc.windows}
    summary = RunSummary(
        kind=kind,
        citation=observer.citation,
        model=model_name,
        settings=settings,
        lost_control=bool(lost),
        lost_control_at=lost[0][0] if lost else None,
        lost_control_spans=[[a, b] for a, b in lost],
        line_crossings=_crossings(t, ind["omega_e_minus_line"], sc.windows) if "omega_e_minus_line" in ind else [],
        windows=windows,
        monitor=mon,
        timings_s=RunTimings(t_build, t_compile, t_sim, sc.t_end / t_sim if t_sim > 0 else math.inf),
    )
    return rec, ind, spans["true"], summary


def run_closed_loop(sc: ClosedLoopScenario, *, progress: bool = True) -> ClosedLoopRun:
    """Run the sensored reference and every observer of ``sc`` (no files written).

    Raises
    ------
    ScenarioError
        If the controller, the line, an observer or a simulation cannot be set up (the message names the
        scenario file and the table).
    """
    t_start = time.perf_counter()
    tuning = _tuning(sc)
    line = _line(sc, tuning)
    drive = _drive(sc, tuning, line)
    jobs: list[tuple[str, Any, tuple[str, str | None, dict[str, Any], float]]] = [
        (SENSORED, lambda: true_field_observer(sc.plant, SENSORED), ("sensored", None, {}, 0.0))
    ]
    for spec in sc.observers:
        jobs.append((spec.label, spec, (spec.kind, spec.model.name, spec.settings, 0.0)))
    recordings: dict[str, Recording] = {}
    inds: dict[str, dict[str, FloatArray]] = {}
    flags: dict[str, list[tuple[float, float]]] = {}
    runs: dict[str, RunSummary] = {}
    for label, how, meta in jobs:
        t0 = time.perf_counter()
        observer = how() if label == SENSORED else how.build(sc.Ts)
        meta = (meta[0], meta[1], meta[2], time.perf_counter() - t0)
        rec, ind, spans, summary = _one_run(sc, observer, drive, label, meta)
        recordings[label], inds[label], flags[label], runs[label] = rec, ind, spans, summary
        if progress:
            w = summary.timings_s
            print(
                f"{sc.name}: {label}: lost_control={summary.lost_control} ({w.simulated_per_wall_second:.0f} "
                f"simulated s per wall s, compile {w.compile:.1f} s)"
            )
    result = ClosedLoopSummary(
        scenario=sc.name,
        title=sc.title,
        paper=sc.paper,
        source=str(sc.source),
        driveobs_version=__version__,
        description=sc.description,
        plant=sc.plant.name,
        Ts=sc.Ts,
        t_end=sc.t_end,
        samples=len(recordings[SENSORED]),
        controller=_controller_summary(sc, tuning),
        line=line,
        load={
            "name": sc.load.name,
            "kind": sc.load.kind,
            "unit": sc.load.unit,
            "profile": sc.load.profile.describe(),
            "T_line": line.T_line if line is not None and sc.load.unit == "per_line" else None,
        },
        noise=None if sc.noise is None else {**sc.noise.noise.describe(), "seed": sc.noise.seed},
        injections=[{**i.injection.describe(), "runs": list(i.runs) if i.runs else "all"} for i in sc.injections],
        lost_control_rule=dataclasses.asdict(sc.lost_control) | {"speed_limit": sc.lost_control.speed_limit},
        runs=runs,
        timings_s={"run_total": time.perf_counter() - t_start},
    )
    return ClosedLoopRun(sc, recordings, inds, flags, result)


def _controller_summary(sc: ClosedLoopScenario, tu: SpeedControlTuning) -> dict[str, Any]:
    c = sc.controller
    field = None if c.field is None else _field_controller(sc, c.field)[1]
    return {
        "field_controller": field,
        "model": c.model.name,
        "current_bandwidth": c.current_bandwidth,
        "speed_bandwidth": c.speed_bandwidth,
        "speed_ref": c.speed_ref.describe(),
        "i_d_ref": tu.i_d_ref,
        "psi_ref": tu.psi_ref,
        "derived": {"L_d": tu.L_d, "L_q": tu.L_q, "R_d": tu.R_d, "R_q": tu.R_q, "speed_gain": tu.speed_gain},
        "gains": tu.config.describe(),
        "voltages": list(tu.voltages),
    }


# ---------------------------------------------------------------------------------------------- writing
def _figures(run: ClosedLoopRun, out: Path) -> list[Path]:
    sc = run.scenario
    labels = list(run.recordings)
    colour = {k: _COLOURS[i % len(_COLOURS)] for i, k in enumerate(labels)}
    span = (0.0, sc.t_end)
    shade = run.monitor_spans[SENSORED]
    ref = run.recordings[SENSORED]
    w = _speed(sc.plant)
    induction = isinstance(sc.plant.flux, InductionRoles)
    speed = [Line(ref.t, ref["omega_ref"], "omega_ref", "0.5", "--")]
    speed += [Line(r.t, r[w], f"{w} ({k})", colour[k]) for k, r in run.recordings.items()]
    est = [Line(r.t, r["omega_hat"], f"omega_hat ({k})", colour[k]) for k, r in run.recordings.items() if k != SENSORED]
    load = [Line(r.t, r[sc.load_input], f"{sc.load_input} ({k})", colour[k]) for k, r in run.recordings.items()]
    panels = [("electrical speed (rad/s)", speed), ("estimated speed (rad/s)", est)]
    if induction:
        ws = [Line(ref.t, run.indicators[k]["omega_s"], f"omega_s ({k})", colour[k]) for k in labels]
        panels.append(("stator frequency omega_s (rad/s)", ws))
    panels.append((f"{sc.load_input} (N m)", load))
    flag_label = "monitor flag (sensored run)"
    files = [time_figure(out / "figures" / "speed.png", f"{sc.title}: speed", panels, span, shade, flag_label)]
    ang = [
        Line(r.t, np.degrees(r["angle_error"]), k, colour[k], breaks=True)
        for k, r in run.recordings.items()
        if k != SENSORED
    ]
    files.append(
        time_figure(
            out / "figures" / "angle_error.png",
            f"{sc.title}: angle error theta_hat - theta_field",
            [("angle error (deg electrical)", ang)],
            span,
            shade,
            flag_label,
        )
    )
    if induction:
        files.append(_operating_point(run, colour, out / "figures" / "operating_point.png"))
    return files


def _operating_point(run: ClosedLoopRun, colour: Mapping[str, str], path: Path) -> Path:
    """The operating point ``(T_m, omega_e)`` of every run inside the windows, and the line at the rated flux."""
    sc = run.scenario
    line = run.summary.line
    assert line is not None  # an induction machine's
    fig = new_figure(9.0, 6.0)
    ax = fig.subplots()
    lo, hi = min(w.t0 for w in sc.windows), max(w.t1 for w in sc.windows)
    t_all: list[float] = []
    for k, rec in run.recordings.items():
        sel = (rec.t >= lo) & (rec.t <= hi)
        T_m, w = run.indicators[k]["T_m"][sel], rec[_speed(sc.plant)][sel]
        step = max(1, T_m.size // 4000)
        ax.plot(T_m[::step], w[::step], color=colour[k], linewidth=0.9, label=k)
        t_all += [float(np.nanmin(T_m)), float(np.nanmax(T_m))]
    T = np.linspace(min([*t_all, 0.0]), max([*t_all, 0.0]), 50)
    ax.plot(T, line.slope * T, color="gold", linewidth=3.0, alpha=0.8, zorder=0, label="unobservability line")
    ax.axhline(0.0, color="0.6", linewidth=0.5)
    ax.axvline(0.0, color="0.6", linewidth=0.5)
    ax.set_xlabel("electromagnetic torque $T_m$ (N m)")
    ax.set_ylabel(r"electrical speed $\omega_e$ (rad/s)")
    ax.set_title(f"operating point and the unobservability line at psi_rd = {line.psi_rd:g} Wb", fontsize=10)
    ax.grid(True, linewidth=0.4, alpha=0.6)
    ax.legend(loc="best", fontsize=8)
    return save_png(fig, path, fast=True)


def _outputs(sc: ClosedLoopScenario) -> tuple[list[str], list[str]]:
    files = ["recording.parquet", "summary.json", *(f"{o.label}/estimates.parquet" for o in sc.observers)]
    return files, ["figures"]


def write_closed_loop(run: ClosedLoopRun, out: Path, *, started: float | None = None) -> list[Path]:
    """Write ``run`` into ``out`` (layout in the module docstring); returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    written = [run.recordings[SENSORED].save_parquet(out / "recording.parquet")]
    for label, rec in run.recordings.items():
        if label != SENSORED:
            settings = json_safe(run.summary.runs[label].settings)
            tagged = rec.with_metadata(observer=label, observer_settings=settings)
            written.append(tagged.save_parquet(out / label / "estimates.parquet"))
    t0 = time.perf_counter()
    figures = _figures(run, out)
    written += figures
    timings = dict(run.summary.timings_s, figures=time.perf_counter() - t0)
    if started is not None:
        timings["total"] = time.perf_counter() - started
    summary = dataclasses.replace(run.summary, timings_s=timings, figures=[p.name for p in figures])
    written.append(write_json(out / "summary.json", summary))
    return written


def reproduce_closed_loop(
    scenario: str, out: Path, *, progress: bool = True, parameters: Any = None, t_end: float | None = None
) -> int:
    """``driveobs reproduce <closed-loop scenario> --out DIR``: load, check the output folder, run, write.

    ``parameters`` (``--param``) are refused for a closed-loop scenario (not supported yet); ``t_end`` shortens
    the run (tests).
    """
    if parameters:
        raise ScenarioError(f"{scenario}: --param/--params are not supported for closed-loop scenarios yet")
    sc = load_closed_loop(scenario)
    if t_end is not None:
        sc = sc.shortened(t_end)
    files, folders = _outputs(sc)
    check_output_folder(out, files=files, folders=folders, inputs={"the scenario file": sc.source})
    t0 = time.perf_counter()
    run = run_closed_loop(sc, progress=progress)
    written = write_closed_loop(run, Path(out), started=t0)
    if progress:
        print(
            f"{sc.name}: {len(run.recordings)} runs, {len(written)} files -> {out} ({time.perf_counter() - t0:.1f} s)"
        )
    return 0
