"""``driveobs reproduce``: run the paper's simulation studies (section 5) and write their results.

For a scenario (:mod:`driveobs.studies.scenario`) the run is

1. the simulation of the plant (:func:`driveobs.simulation.simulate`);
2. the true value of every state the filters estimate: a state of the recording is copied; a state the plant
   does not have (the IM's resistant torque ``T_r``, which the paper's model of eq. ``ss_IM:4`` holds
   constant and which "includes the load torque and the frictions") is *derived from the two models*: the
   speed equation of the filter's model is equated with the plant's and solved for it
   (``T_r = T_l + f_v omega_e / p`` for the appendix IM);
3. every EKF over the recording (open loop, section 5: "the observer is operated in open loop");
4. the observability indicators from the true signals and from each filter's estimates: for a synchronous
   machine the observability vector ``Psi_O``, its angle and angular velocity ``omega_O`` (section 3.4),
   with the rotor-frame current derivatives taken from the model's own compiled ``f`` at the recorded (or
   estimated) state and input, rotated by the paper's Park convention with its rotation term,
   ``d/dt i_dq = R(theta)^T d/dt i_ab - omega J_2 i_dq``; for the IM ``omega_s``,
   ``d/dt arctan(tau_r omega_e)``, their sum (eq. ``cond_obsv_im``), the determinant of eq. ``delta_im`` and
   the distance of the speed from the unobservability line (section 4.4);
5. the windowed metrics (:mod:`driveobs.report.metrics`) and the figures (:mod:`driveobs.report.plots`).

Output layout (fixed, so that others can read it)::

    DIR/recording.parquet          t, every state, input and output under its symbol name, then the
                                   extras (set-points, dq currents, omega_s, derived true states such as T_r)
    DIR/indicators.parquet         t, the indicators from the true signals
    DIR/<ekf label>/estimates.parquet   t, every estimated state under its symbol name, P_<state>
    DIR/<ekf label>/indicators.parquet  t, the indicators from that filter's estimates
    DIR/summary.json               set-up, tunings (the paper's and the one used, with the Q convention),
                                   per named window the RMS and maximum of every estimation error and the
                                   mean and RMS of every indicator, wall times
    DIR/figures/*.png              the figures of the paper's section 5

Every file is written atomically (:func:`driveobs.atomic.atomic_path`).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp
from numpy.typing import NDArray
from tqdm import tqdm

from ..errors import DriveObsError
from ..estimation import Estimate, nis_windows, run_ekf
from ..jsonfile import OMIT_IF_NONE, json_safe, write_json
from ..model import Model
from ..monitor import INDICATOR_UNITS as MONITOR_UNITS
from ..monitor import induction_indicators, model_signals, monitor_recording, synchronous_indicators
from ..observability.conditions import induction_conditions, unobservability_line
from ..outdir import check_output_folder
from ..params import ParameterError, ParameterValues, apply_parameters, parameter_record, unused_names
from ..recording import Recording, stack, write_parquet
from ..report.metrics import error_metrics, indicator_metrics, window_mask
from ..report.plots import PlotData, render_figure
from ..version import __version__
from .scenario import (
    EKFSummary,
    PlantSummary,
    Scenario,
    ScenarioError,
    list_scenarios,
    load_scenario,
    scenario_summary,
)

__all__ = [
    "FigureSummary",
    "IndicatorsSummary",
    "Run",
    "RunSummary",
    "Timings",
    "WindowSummary",
    "indicators",
    "reproduce",
    "run_scenario",
    "true_states",
    "write_run",
]

FloatArray = NDArray[np.float64]

#: units of the indicators: the monitor's (:data:`driveobs.monitor.INDICATOR_UNITS`) and the IM's line
INDICATOR_UNITS = {
    **MONITOR_UNITS,
    "omega": "rad/s",
    "psi_rd": "Wb",
    "omega_e": "rad/s",
    "omega_e_line": "rad/s",
    "omega_e_minus_line": "rad/s",
}


# ---------------------------------------------------------------------------------------------- true states
@cache
def _derived_state(model: Model, plant: Model, name: str) -> tuple[tuple[str, ...], Callable[..., Any]]:
    """How to compute ``model``'s state ``name`` (absent from ``plant``) from the plant's signals.

    A state ``z`` both models share whose dynamics in ``model`` depend on ``name`` is looked for; both
    right-hand sides of ``dz/dt`` are evaluated with their own models' parameter values and equated, and
    the equation is solved for ``name``. Returns the names of the signals the solution needs and a
    vectorised function of them.
    """
    s = model.sym(name)
    f_m = dict(zip(model.state_names, model.expand(model.f), strict=True))
    f_p = dict(zip(plant.state_names, plant.expand(plant.f), strict=True))
    v_m, v_p = model.numeric_substitution(), plant.numeric_substitution()
    signals = set(plant.state_names) | set(plant.input_names)
    for z in model.state_names:
        if z not in f_p or not f_m[z].has(s):
            continue
        eq = sp.expand(f_m[z].xreplace(v_m) - f_p[z].xreplace(v_p))
        sol = sp.solve(eq, s, dict=False)
        if len(sol) != 1:
            continue
        expr = sol[0]
        args = sorted(str(a) for a in expr.free_symbols)
        if not set(args) <= signals:
            continue
        fn = sp.lambdify([plant.sym(a) for a in args], expr, "numpy")
        return tuple(args), fn
    raise ScenarioError(
        f"the state {name!r} of model {model.name!r} is not simulated by the plant {plant.name!r}, and no shared "
        "state's dynamics determine it"
    )


def true_states(model: Model, plant: Model, rec: Recording) -> dict[str, FloatArray]:
    """The true trajectory of every state of ``model`` along the plant's recording ``rec``.

    States the recording has are taken from it; the others are derived from the two models (see the module
    docstring, step 2).
    """
    out: dict[str, FloatArray] = {}
    for name in model.state_names:
        if name in rec:
            out[name] = np.asarray(rec[name], dtype=float)
            continue
        args, fn = _derived_state(model, plant, name)
        values = fn(*[np.asarray(rec[a], dtype=float) for a in args]) if args else fn()
        out[name] = np.broadcast_to(np.asarray(values, dtype=float), rec.t.shape).copy()
    return out


# ---------------------------------------------------------------------------------------------- indicators
@cache
def _line(model: Model) -> Any:
    """The IM's unobservability line (section 4.4), derived once per model."""
    return unobservability_line(induction_conditions(model))


def indicators(
    kind: str, model: Model, x: Mapping[str, FloatArray], u: Mapping[str, FloatArray]
) -> dict[str, FloatArray]:
    """The observability indicators along a trajectory (true or estimated).

    Parameters
    ----------
    kind
        ``"observability_vector"`` or ``"induction"`` (see :class:`~driveobs.studies.scenario.IndicatorSpec`).
    model
        The model the indicators are written in (its states and inputs).
    x, u
        Every state and input of ``model`` by name, at the samples.

    Returns
    -------
    dict
        Synchronous machine: ``psi_Od, psi_Oq, theta_O, omega_O, omega_minus_omega_O, omega``.
        Induction machine: ``omega_s, darctan, condition, omega_r, T_m, delta_y2, psi_rd, omega_e,
        omega_e_line, omega_e_minus_line``.
    """
    if kind == "observability_vector":
        signals = model_signals(model, x, u)
        out = synchronous_indicators(model, signals, determinant=False)
        out["omega"] = np.asarray(signals["omega"], dtype=float)
        return out
    if kind == "induction":
        res = induction_indicators(model, {**x, **u})
        roles = induction_conditions(model).roles
        (fa, fb), speed = roles.rotor_flux, roles.speed
        psi = np.hypot(x[fa], x[fb])
        with np.errstate(divide="ignore", invalid="ignore"):  # NaN where the flux vanishes (t = 0)
            w_line = _line(model).omega_e(res["T_m"], psi, model.parameter_values)
        res.update(
            psi_rd=psi,
            omega_e=np.asarray(x[speed], dtype=float),
            omega_e_line=w_line,
            omega_e_minus_line=np.asarray(x[speed], dtype=float) - w_line,
        )
        n = psi.shape[0]
        return {k: np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy() for k, v in res.items()}
    raise ScenarioError(f"unknown indicator kind {kind!r}")


# ---------------------------------------------------------------------------------------------- summary
@dataclass(frozen=True)
class IndicatorsSummary:
    """Which indicators were computed: their kind, the model they are written in, and from which signals
    (``"true"`` and the labels of the filters whose estimates they were evaluated at)."""

    kind: str
    model: str
    sources: list[str] = field(metadata={"json_name": "from"})


@dataclass(frozen=True)
class WindowSummary:
    """The metrics of one named window: per filter the RMS and maximum of every estimation error, per
    source the statistics of every indicator (:mod:`driveobs.report.metrics`)."""

    t: list[float]
    description: str
    errors: dict[str, dict[str, dict[str, float]]]
    indicators: dict[str, dict[str, dict[str, float]]]
    samples: int


@dataclass(frozen=True)
class Timings:
    """Wall times of the stages, s (``ekf``: per filter); ``figures`` and ``total`` once written."""

    simulate: float
    ekf: dict[str, float]
    indicators: float
    monitor: float
    run_total: float
    figures: float | None = field(default=None, metadata=OMIT_IF_NONE)
    total: float | None = field(default=None, metadata=OMIT_IF_NONE)


@dataclass(frozen=True)
class FigureSummary:
    """A figure written: its title and where it is in the paper."""

    title: str
    paper: str


@dataclass(frozen=True)
class RunSummary:
    """``summary.json`` of a scenario run (see the module docstring); :func:`driveobs.jsonfile.json_safe`
    turns it into JSON, fields in order."""

    scenario: str
    title: str
    paper: str
    source: str
    driveobs_version: str
    description: str
    samples: int
    plant: PlantSummary
    ekf: dict[str, EKFSummary]
    indicators: IndicatorsSummary | None
    units: dict[str, str]
    windows: dict[str, WindowSummary]
    #: the monitor's summary (flag spans, hysteresis, thresholds) per source
    observability_flag: dict[str, dict[str, Any]]
    #: each filter's self-check: its normalised innovation squared per window against the chi-square bounds
    consistency: dict[str, Any]
    timings_s: Timings
    #: the parameter values used and their sources (``driveobs reproduce``)
    parameters: dict[str, Any] | None = field(default=None, metadata=OMIT_IF_NONE)
    figures: dict[str, FigureSummary] | None = field(default=None, metadata=OMIT_IF_NONE)


# ---------------------------------------------------------------------------------------------- running
@dataclass(frozen=True)
class Run:
    """The results of one scenario run (what :func:`write_run` writes).

    Attributes
    ----------
    scenario
        The scenario.
    recording
        The plant's recording plus the derived true states (e.g. ``T_r``).
    estimates
        EKF label -> estimate.
    true_indicators
        Indicator -> values from the true signals.
    estimated_indicators
        EKF label -> indicator -> values from the filter's estimates.
    summary
        The content of ``summary.json`` (without the figures, which :func:`write_run` adds).
    """

    scenario: Scenario
    recording: Recording
    estimates: dict[str, Estimate]
    true_indicators: dict[str, FloatArray]
    estimated_indicators: dict[str, dict[str, FloatArray]]
    summary: RunSummary

    def plot_data(self) -> PlotData:
        """Everything the figures draw."""
        rec = self.recording
        units = {**INDICATOR_UNITS, **rec.units}
        angles = frozenset(v.name for e in self.scenario.ekfs for v in e.model.states if v.angle)
        line: Callable[[FloatArray, FloatArray], FloatArray] | None = None
        ind = self.scenario.indicators
        if ind is not None and ind.kind == "induction":
            ul = _line(ind.model)
            values = ind.model.parameter_values

            def line(T_m: FloatArray, psi: FloatArray) -> FloatArray:
                return ul.omega_e(T_m, psi, values)

        return PlotData(
            t=rec.t,
            true=dict(rec.channels),
            units=units,
            estimates={k: {s: e.x_hat[:, j] for j, s in enumerate(e.state_names)} for k, e in self.estimates.items()},
            true_indicators=self.true_indicators,
            estimated_indicators=self.estimated_indicators,
            angles=angles,
            line=line,
        )


def _with_true_states(sc: Scenario, rec: Recording) -> Recording:
    """The recording with the true values of every estimated (and indicator) state that it does not hold yet
    (the derived ones, e.g. the rotor flux of a model in other coordinates) as channels."""
    plant = sc.plant.model
    extra: dict[str, FloatArray] = {}
    extra_units: dict[str, str] = {}
    models = [e.model for e in sc.ekfs] + ([sc.indicators.model] if sc.indicators is not None else [])
    for m in models:
        for v, (name, trajectory) in zip(m.states, true_states(m, plant, rec).items(), strict=True):
            if name not in rec and name not in extra:
                extra[name] = trajectory
                extra_units[name] = v.unit
    return rec.with_channels(extra, extra_units) if extra else rec


def _run_filters(sc: Scenario, rec: Recording, timings: dict[str, float], progress: bool) -> dict[str, Estimate]:
    """Every EKF of the scenario over the recording (its time in ``timings``), with a progress bar."""
    estimates: dict[str, Estimate] = {}
    total = len(rec) * len(sc.ekfs)
    with tqdm(
        total=total,
        desc=f"{sc.name}: EKF",
        unit="step",
        unit_scale=True,
        disable=not progress,
        file=sys.stderr,
        leave=True,
        dynamic_ncols=True,
    ) as bar:
        for e in sc.ekfs:
            bar.set_postfix_str(e.label)
            t0 = time.perf_counter()
            u = stack(rec, e.model.input_names)
            y = stack(rec, tuple(e.measurement_channel(o, rec) for o in e.model.output_names))
            try:
                estimates[e.label] = run_ekf(e.model, rec.t, u, y, e.config(sc.plant.Ts))
            except DriveObsError as exc:
                raise ScenarioError(f"{sc.source}: [ekf.{e.label}] {exc}") from None
            timings[e.label] = time.perf_counter() - t0
            bar.update(len(rec))
    return estimates


def _window_metrics(
    sc: Scenario,
    rec: Recording,
    estimates: Mapping[str, Estimate],
    true_ind: Mapping[str, FloatArray],
    est_ind: Mapping[str, Mapping[str, FloatArray]],
) -> tuple[dict[str, str], dict[str, WindowSummary]]:
    """Per window: the estimation errors of each filter and the indicators' statistics (true and estimated),
    and the units of the quantities."""
    windows = sc.windows
    units: dict[str, str] = {}
    errors: dict[str, dict[str, Any]] = {w.name: {} for w in windows}
    stats: dict[str, dict[str, Any]] = {w.name: {} for w in windows}
    for e in sc.ekfs:
        est = estimates[e.label]
        truth = {s: rec[s] for s in est.state_names}
        angles = [v.name for v in e.model.states if v.angle]
        errs = error_metrics(
            rec.t, {s: est.x_hat[:, j] for j, s in enumerate(est.state_names)}, truth, windows, angles=angles
        )
        for w in windows:
            errors[w.name][e.label] = errs[w.name]
        units.update({v.name: v.unit for v in e.model.states})
    if true_ind:
        sources = {"true": true_ind, **est_ind}
        for src, values in sources.items():
            per = indicator_metrics(rec.t, values, windows)
            for w in windows:
                stats[w.name][src] = per[w.name]
        units.update({k: INDICATOR_UNITS.get(k, "") for k in true_ind})
    per_window = {
        w.name: WindowSummary(
            [w.t0, w.t1], w.description, errors[w.name], stats[w.name], int(window_mask(rec.t, w).sum())
        )
        for w in windows
    }
    return units, per_window


def _indicators(
    sc: Scenario, rec: Recording, estimates: Mapping[str, Estimate]
) -> tuple[dict[str, FloatArray], dict[str, dict[str, FloatArray]]]:
    """The indicators from the true signals and from the estimates of every filter that estimates the
    indicators' state vector (the inputs are the recorded ones)."""
    true_ind: dict[str, FloatArray] = {}
    est_ind: dict[str, dict[str, FloatArray]] = {}
    if sc.indicators is None:
        return true_ind, est_ind
    im = sc.indicators.model
    u_true = {n: np.asarray(rec[n], dtype=float) for n in im.input_names}
    true_ind = indicators(sc.indicators.kind, im, {s: rec[s] for s in im.state_names}, u_true)
    for e in sc.ekfs:
        if set(e.model.state_names) != set(im.state_names):
            continue  # the filter estimates another state vector: no indicators from it
        est = estimates[e.label]
        x_hat = {s: est.x_hat[:, j] for j, s in enumerate(est.state_names)}
        est_ind[e.label] = indicators(sc.indicators.kind, im, x_hat, u_true)
    return true_ind, est_ind


def _monitor_flags(
    sc: Scenario, rec: Recording, estimates: Mapping[str, Estimate]
) -> tuple[dict[str, dict[str, Any]], Recording]:
    """The online monitor (:mod:`driveobs.monitor`): the flag "observability not guaranteed" with its
    hysteresis, from the true signals (its ``obs_*`` channels go into the returned recording) and from each
    estimate of the indicators' state vector."""
    flags: dict[str, dict[str, Any]] = {}
    if sc.indicators is None:
        return flags, rec
    im = sc.indicators.model
    watched = monitor_recording(rec, im, determinant=False)
    flags["true"] = watched.summary
    for e in sc.ekfs:
        if set(e.model.state_names) == set(im.state_names):
            flags[e.label] = monitor_recording(rec, im, estimate=estimates[e.label], determinant=False).summary
    return flags, watched.apply(rec)


def run_scenario(sc: Scenario, *, progress: bool = True) -> Run:
    """Simulate, filter, evaluate the indicators and the metrics (no files written).

    Parameters
    ----------
    sc
        The scenario.
    progress
        Show a progress bar over the EKF stage (tqdm, on standard error).

    Returns
    -------
    Run
        Recording (with the derived true states), estimates, indicators and the summary.

    Raises
    ------
    ScenarioError
        If the simulation or a filter fails (the message names the scenario file and the filter).
    """
    t_start = time.perf_counter()
    rec = sc.simulate()
    t_simulate = time.perf_counter() - t_start
    rec = _with_true_states(sc, rec)
    t_ekf: dict[str, float] = {}
    estimates = _run_filters(sc, rec, t_ekf, progress)
    t0 = time.perf_counter()
    true_ind, est_ind = _indicators(sc, rec, estimates)
    t_indicators = time.perf_counter() - t0
    t0 = time.perf_counter()
    flags, rec = _monitor_flags(sc, rec, estimates)
    t_monitor = time.perf_counter() - t0
    units, per_window = _window_metrics(sc, rec, estimates, true_ind, est_ind)
    setup = scenario_summary(sc)
    ind = sc.indicators
    summary = RunSummary(
        scenario=sc.name,
        title=sc.title,
        paper=sc.paper,
        source=str(sc.source),
        driveobs_version=__version__,
        description=sc.description,
        samples=len(rec),
        plant=setup.plant,
        ekf=setup.ekf,
        indicators=None if ind is None else IndicatorsSummary(ind.kind, ind.model.name, ["true", *est_ind]),
        units=units,
        windows=per_window,
        observability_flag=flags,
        consistency={
            label: nis_windows(est.t, est.nis, len(est.output_names)).to_json() for label, est in estimates.items()
        },
        timings_s=Timings(t_simulate, t_ekf, t_indicators, t_monitor, time.perf_counter() - t_start),
    )
    return Run(sc, rec, estimates, true_ind, est_ind, summary)


# ---------------------------------------------------------------------------------------------- writing
def _estimate_recording(e: Estimate, model: Model, meta: dict[str, Any]) -> Recording:
    units = {v.name: v.unit for v in model.states}
    channels: dict[str, FloatArray] = {s: e.x_hat[:, j] for j, s in enumerate(e.state_names)}
    channels.update({f"P_{s}": e.P_diag[:, j] for j, s in enumerate(e.state_names)})
    ch_units = {**units, **{f"P_{s}": f"({units[s]})^2" if units[s] else "" for s in e.state_names}}
    return Recording(e.t, channels, ch_units, meta)


def _save_indicators(path: Path, t: FloatArray, values: Mapping[str, FloatArray], meta: dict[str, Any]) -> Path:
    """Write indicators as Parquet (column ``t``, then one column each), atomically.

    Unlike a :class:`Recording`, indicators may be NaN where they are undefined (``omega_s`` where the rotor
    flux vanishes, at the start of a run from standstill); units and metadata go into the schema metadata
    under the same keys as a recording's.
    """
    units = {k: INDICATOR_UNITS.get(k, "") for k in values}
    return write_parquet(path, np.asarray(t, dtype=float), values, units, json_safe(meta), tag=False)


def write_run(run: Run, out: Path, *, started: float | None = None) -> list[Path]:
    """Write the results of ``run`` into ``out`` (layout in the module docstring); returns the files.

    ``started`` is the :func:`time.perf_counter` reading when the run began; the summary's
    ``timings_s.total`` is then the wall time up to writing it.
    """
    sc = run.scenario
    out.mkdir(parents=True, exist_ok=True)
    written = [run.recording.save_parquet(out / "recording.parquet")]
    t_ind = run.recording.t
    if run.true_indicators:
        meta = {"scenario": sc.name, "source": "true signals"}
        written.append(_save_indicators(out / "indicators.parquet", t_ind, run.true_indicators, meta))
    for e in sc.ekfs:
        est = run.estimates[e.label]
        meta = {"scenario": sc.name, "ekf": e.label, "model": e.model.name, **json_safe(run.summary.ekf[e.label])}
        target = out / e.label / "estimates.parquet"
        written.append(_estimate_recording(est, e.model, json_safe(meta)).save_parquet(target))
        if e.label in run.estimated_indicators:
            values = run.estimated_indicators[e.label]
            meta = {"scenario": sc.name, "source": f"estimates of {e.label}"}
            written.append(_save_indicators(out / e.label / "indicators.parquet", t_ind, values, meta))
    t0 = time.perf_counter()
    data = run.plot_data()
    for fig in sc.figures:
        written.append(render_figure(fig, data, out / "figures" / f"{fig.file}.png"))
    timings = dataclasses.replace(
        run.summary.timings_s,
        figures=time.perf_counter() - t0,
        total=None if started is None else time.perf_counter() - started,
    )
    figures = {f.file: FigureSummary(f.title, f.paper) for f in sc.figures}
    summary = dataclasses.replace(run.summary, timings_s=timings, figures=figures)
    written.append(write_json(out / "summary.json", summary))
    return written


def _outputs(sc: Scenario) -> tuple[list[str], list[str]]:
    """The files and folders :func:`write_run` writes for ``sc``, relative to its output folder."""
    files = ["recording.parquet", "indicators.parquet", "summary.json"]
    for e in sc.ekfs:
        files += [f"{e.label}/estimates.parquet", f"{e.label}/indicators.parquet"]
    return files, ["figures"]


def with_parameters(sc: Scenario, given: ParameterValues) -> Scenario:
    """``sc`` with the user's parameter values applied to every model of the scenario that has the
    parameter (the plant's, each EKF's, the indicators'); a name that none of them has is refused."""
    if not given:
        return sc
    models = [sc.plant.model, *(e.model for e in sc.ekfs), *([sc.indicators.model] if sc.indicators else [])]
    unused = unused_names(given, models)
    if unused:
        known = sorted({n for m in models for n in m.parameter_names})
        raise ParameterError(
            f"{given.sources()[unused[0]]}: {unused[0]!r} is not a parameter of any model of the "
            f"scenario {sc.name!r} (their parameters: {', '.join(known)})"
        )

    def put(m: Model) -> Model:
        return apply_parameters(m, given, require_all=False)

    plant = dataclasses.replace(sc.plant, model=put(sc.plant.model))
    ekfs = tuple(dataclasses.replace(e, model=put(e.model)) for e in sc.ekfs)
    ind = dataclasses.replace(sc.indicators, model=put(sc.indicators.model)) if sc.indicators else None
    return dataclasses.replace(sc, plant=plant, ekfs=ekfs, indicators=ind)


def _parameter_summary(sc: Scenario, given: ParameterValues) -> dict[str, Any]:
    models = {"plant": sc.plant.model, **{f"ekf.{e.label}": e.model for e in sc.ekfs}}
    if sc.indicators is not None:
        models["indicators"] = sc.indicators.model
    return {
        k: {"model": m.name, "values": parameter_record(m, given, base="scenario", base_file=sc.source)}
        for k, m in models.items()
    }


def reproduce(scenario: str, out: Path, *, progress: bool = True, parameters: ParameterValues | None = None) -> int:
    """Run a scenario (by name or file) into ``out``, or every scenario (``"all"``) into ``out/<name>/``.

    Parameters
    ----------
    scenario
        A scenario name, a scenario file or ``"all"``.
    out
        The output folder (checked before anything runs, see :mod:`driveobs.outdir`).
    progress
        Show the progress bar.
    parameters
        The user's parameter values (``--param``/``--params``), applied to every model of the scenario that
        has the parameter (plant, filters, indicators: the machine changes, not only the plant); the summary
        records every value used (``parameters``) with its source.

    Returns
    -------
    int
        The exit code: 0.

    Raises
    ------
    ScenarioError
        For an unknown scenario or a bad scenario file (the message names the file and the field).
    """
    from .closedloop.run import reproduce_closed_loop  # closed-loop scenarios (a [closed_loop] table) run there
    from .closedloop.spec import is_closed_loop

    given = parameters or ParameterValues()
    out = Path(out)
    if scenario != "all" and is_closed_loop(scenario):
        return reproduce_closed_loop(scenario, out, progress=progress, parameters=parameters)
    closed = [n for n in list_scenarios() if is_closed_loop(n)] if scenario == "all" else []
    if scenario == "all":
        names = [n for n in list_scenarios() if n not in closed]
        if not names:
            raise ScenarioError("no scenarios found (see driveobs.studies.scenario.scenario_dirs)")
        jobs = [(load_scenario(n), out / n) for n in names]
    else:
        jobs = [(load_scenario(scenario), out)]
    jobs = [(with_parameters(sc, given), target) for sc, target in jobs]
    for sc, target in jobs:  # all files are loaded and checked, and every output folder, before anything runs
        planned, folders = _outputs(sc)
        inputs: dict[str, Any] = {"the scenario file": sc.source, **given.files()}
        check_output_folder(target, files=planned, folders=folders, inputs=inputs)
    for sc, target in jobs:
        t0 = time.perf_counter()
        run = run_scenario(sc, progress=progress)
        run = dataclasses.replace(
            run, summary=dataclasses.replace(run.summary, parameters=_parameter_summary(sc, given))
        )
        files = write_run(run, target, started=t0)
        n_fig = sum(1 for f in files if f.suffix == ".png")
        print(
            f"{sc.name}: {len(run.recording)} samples, {len(sc.ekfs)} EKF(s), {n_fig} figures -> {target} "
            f"({time.perf_counter() - t0:.1f} s)"
        )
    for name in closed:
        reproduce_closed_loop(name, out / name, progress=progress, parameters=parameters)
    return 0
