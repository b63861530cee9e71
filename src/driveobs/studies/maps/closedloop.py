"""The closed-loop map of an induction machine: where each observer loses speed control, drawn over the
unobservability line (``driveobs map im --kind closed-loop``; issue "Sensorless in the loop").

For every point of a grid of (electrical speed reference ``omega_ref``, load torque ``T_l``) the sensorless
speed control of a closed-loop scenario (:mod:`driveobs.studies.closedloop`: its plant, its controller
tuning, its observers, its ``lost_control`` rule) runs from standstill: magnetisation for ``t_magnetise``,
then the speed reference and the load ramp together to the point over ``t_ramp``, then the drive holds the
point for ``t_settle``. The last ``t_judge`` seconds are judged: control is lost when the rule's angle or
speed error is exceeded for its minimum duration (:func:`driveobs.studies.closedloop.lost_control_spans`),
or when the simulation diverges (the loop stops on a non-finite state: recorded as such, not hidden). The
sensored drive (the plant's true field angle and speed) runs at every point too: where it cannot hold the
point (the current limit), no observer is blamed.

Columns: the axes, ``T_line`` (the load torque at which the unobservability line passes through the
point's speed at the rated flux, from the plant's equations), ``load_per_line = T_l / T_line`` and per run
(``sensored`` and every observer label) ``lost_<label>`` (1 lost, 0 held), ``diverged_<label>``,
``speed_error_rms_<label>`` (rad/s) and ``angle_error_rms_<label>`` (rad) over the judged span.

The runs are independent: they are spread over worker processes (``workers``), one chunk of points per
task, each worker compiling each observer's loop once.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

import numpy as np

from ...errors import DriveObsError, MapError, SimulationError
from .axis import Axis, FloatArray
from .grid import ObservabilityMap

__all__ = ["ClosedLoopMapSettings", "closed_loop_map"]

#: the name of the sensored reference run in the columns
SENSORED = "sensored"


@dataclass(frozen=True)
class ClosedLoopMapSettings:
    """How long each point runs, s.

    Attributes
    ----------
    t_magnetise
        Standstill with the flux current before the ramp.
    t_ramp
        The speed reference and the load ramp to the point together.
    t_settle
        The point held after the ramp.
    t_judge
        The last part of ``t_settle`` that is judged (at most ``t_settle``).
    """

    t_magnetise: float = 0.3
    t_ramp: float = 0.5
    t_settle: float = 1.2
    t_judge: float = 0.6

    def __post_init__(self) -> None:
        for name in ("t_magnetise", "t_ramp", "t_settle", "t_judge"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise MapError(f"ClosedLoopMapSettings.{name}: expected a positive number of seconds, got {v!r}")
        if self.t_judge > self.t_settle:
            raise MapError("ClosedLoopMapSettings.t_judge: must not exceed t_settle")

    @property
    def t_end(self) -> float:
        return self.t_magnetise + self.t_ramp + self.t_settle


# ---------------------------------------------------------------------------------------------- one point
@dataclass(frozen=True)
class _Outcome:
    lost: bool
    diverged: bool
    speed_rms: float
    angle_rms: float


def _profiles(w: float, T: float, st: ClosedLoopMapSettings) -> tuple[Any, Any]:
    from ...simulation import PiecewiseLinear

    a, b = st.t_magnetise, st.t_magnetise + st.t_ramp
    speed = PiecewiseLinear.from_points([(0.0, 0.0), (a, 0.0), (b, w), (st.t_end, w)])
    load = PiecewiseLinear.from_points([(0.0, 0.0), (a, 0.0), (b, T), (st.t_end, T)])
    return speed, load


def _run_point(sc: Any, observer: Any, tuning: Any, w: float, T: float, st: ClosedLoopMapSettings) -> _Outcome:
    """One closed loop at the point (``sc``: a closed-loop scenario; ``observer``: a compiled observer)."""
    from ...simulation import InputProfile, simulate
    from ...simulation.sensorless import SensorlessSpeedControl
    from ..closedloop import lost_control_spans

    speed, load = _profiles(w, T, st)
    ctrl = SensorlessSpeedControl(observer, speed, tuning.i_d_ref, tuning.config)
    try:
        rec = simulate(
            sc.plant,
            t_end=st.t_end,
            Ts=sc.Ts,
            substeps=sc.substeps,
            drivers=[InputProfile(sc.load_input, load)],
            controllers=[ctrl],
        )
    except SimulationError:  # the loop stopped on a non-finite state: the drive diverged (an outcome)
        return _Outcome(True, True, math.nan, math.nan)
    judged = rec.t >= st.t_end - st.t_judge
    speed_err = np.where(judged, rec[sc.plant.flux.speed] - rec["omega_ref"], 0.0)
    angle_err = np.where(judged, rec["angle_error"], 0.0)
    lost = lost_control_spans(rec.t, angle_err, speed_err, sc.lost_control)
    rms = [float(np.sqrt(np.mean(np.square(v[judged])))) for v in (speed_err, angle_err)]
    return _Outcome(bool(lost), False, rms[0], rms[1])


def _chunk(source: str, label: str, points: Sequence[tuple[float, float]], st: ClosedLoopMapSettings) -> list[_Outcome]:
    """A task: the points of one observer (``label``, or the sensored reference) in a worker process."""
    from ...simulation.sensorless import true_field_observer
    from ..closedloop import load_closed_loop
    from ..closedloop.run import _tuning

    sc = load_closed_loop(source)
    tuning = _tuning(sc)
    if label == SENSORED:
        observer = true_field_observer(sc.plant)
    else:
        spec = next(o for o in sc.observers if o.label == label)
        observer = spec.build(sc.Ts)
    return [_run_point(sc, observer, tuning, w, T, st) for w, T in points]


# ---------------------------------------------------------------------------------------------- the map
def _line_slope(sc: Any) -> tuple[float, float]:
    """``(slope, psi_ref)``: the line ``omega_e = slope * T_m`` at the controller's rated flux."""
    from ...observability.conditions import induction_conditions, unobservability_line
    from ..closedloop.run import _tuning

    tuning = _tuning(sc)
    if tuning.psi_ref is None:
        raise MapError(f"--kind closed-loop: the scenario's plant {sc.plant.name!r} is not an induction machine")
    ul = unobservability_line(induction_conditions(sc.plant))
    return float(ul.omega_e(1.0, tuning.psi_ref, sc.plant.parameter_values)), float(tuning.psi_ref)


def default_closed_loop_envelope(scenario: str) -> tuple[Axis, Axis]:
    """Speed references from ``-3`` to ``3`` times the scenario's largest one and loads from ``-3`` to ``3`` times
    its line torque there, 20 points each (400 operating points)."""
    from ..closedloop import is_closed_loop, load_closed_loop

    if not is_closed_loop(scenario):
        raise MapError(f"--scenario: {scenario!r} is not a closed-loop scenario (its file has no [closed_loop] table)")
    sc = load_closed_loop(scenario)
    slope, _ = _line_slope(sc)
    t = np.arange(round(sc.t_end / sc.Ts) + 1) * sc.Ts
    w = float(np.max(np.abs(sc.controller.speed_ref(t))))
    if w == 0.0:
        raise MapError(f"--kind closed-loop: scenario {scenario!r} has a zero speed reference")
    T_line = abs(w / slope)
    return Axis("omega_ref", -3 * w, 3 * w, 20, "rad/s"), Axis("T_l", -3 * T_line, 3 * T_line, 20, "N m")


def closed_loop_map(
    scenario: str,
    omega_ref: Axis,
    T_l: Axis,
    *,
    observers: Sequence[str] | None = None,
    settings: ClosedLoopMapSettings | None = None,
    workers: int | None = None,
) -> ObservabilityMap:
    """The closed-loop map (see the module docstring).

    Parameters
    ----------
    scenario
        A closed-loop scenario of an induction machine (name or path), e.g. ``"im-sensorless-regeneration"``.
    omega_ref, T_l
        The grid's axes: electrical speed reference (rad/s) and load torque (N m, positive: braking a
        forward-turning rotor).
    observers
        Labels of the scenario's observers to run (default: all); the sensored reference always runs.
    settings
        The timing of each point (:class:`ClosedLoopMapSettings`).
    workers
        Worker processes (default: the machine's cores, at most 8).

    Raises
    ------
    MapError
        If the scenario is not a closed-loop scenario of an induction machine or names no such observer.
    """
    from ..closedloop import is_closed_loop, load_closed_loop

    st = settings or ClosedLoopMapSettings()
    try:
        if not is_closed_loop(scenario):
            raise MapError(
                f"--scenario: {scenario!r} is not a closed-loop scenario (its file has no [closed_loop] table)"
            )
        sc = load_closed_loop(scenario)
    except DriveObsError as exc:
        raise MapError(f"--scenario: {exc}") from None
    source = str(sc.source)
    slope, psi_ref = _line_slope(sc)
    labels = [o.label for o in sc.observers]
    chosen = list(observers) if observers else labels
    unknown = [c for c in chosen if c not in labels]
    if unknown:
        raise MapError(f"--observers: scenario {sc.name!r} has no observer {unknown[0]!r} (it has {', '.join(labels)})")
    W, T = np.meshgrid(omega_ref.values(), T_l.values(), indexing="ij")
    points = list(zip(W.ravel().tolist(), T.ravel().tolist(), strict=True))
    runs = [SENSORED, *chosen]
    n_workers = max(1, min(workers or (os.cpu_count() or 1), 8))
    t0 = time.perf_counter()
    outcomes = _execute(source, runs, points, st, n_workers)
    seconds = time.perf_counter() - t0
    columns: dict[str, FloatArray] = {"omega_ref": W.ravel(), "T_l": T.ravel()}
    with np.errstate(divide="ignore", invalid="ignore"):
        T_line = W.ravel() / slope
        columns["T_line"] = T_line
        columns["load_per_line"] = np.where(T_line != 0.0, T.ravel() / T_line, np.nan)
    units = {"omega_ref": "rad/s", "T_l": "N m", "T_line": "N m", "load_per_line": "1"}
    measures: list[str] = ["load_per_line"]
    for label in runs:
        res = outcomes[label]
        cols = {
            f"lost_{label}": ([float(o.lost) for o in res], "1"),
            f"diverged_{label}": ([float(o.diverged) for o in res], "1"),
            f"speed_error_rms_{label}": ([o.speed_rms for o in res], "rad/s"),
            f"angle_error_rms_{label}": ([o.angle_rms for o in res], "rad"),
        }
        for name, (values, unit) in cols.items():
            columns[name] = np.asarray(values, dtype=float)
            units[name] = unit
            measures.append(name)
    info = {
        "scenario": sc.name,
        "scenario_file": source,
        "runs": runs,
        "psi_rd": psi_ref,
        "unobservability_line": {"slope": slope, "form": "omega_e = slope * T_m (rated flux)"},
        "lost_control": {
            "angle_rad": sc.lost_control.angle,
            "speed_error_rad_s": sc.lost_control.speed_limit,
            "min_duration_s": sc.lost_control.min_duration,
        },
        "timing_s": {
            "t_magnetise": st.t_magnetise,
            "t_ramp": st.t_ramp,
            "t_settle": st.t_settle,
            "t_judge": st.t_judge,
        },
        "workers": n_workers,
        "seconds": seconds,
        "runs_per_second": len(points) * len(runs) / seconds if seconds > 0 else None,
    }
    return ObservabilityMap("im_closed_loop", sc.plant.name, (omega_ref, T_l), columns, units, tuple(measures), info)


def _execute(
    source: str, runs: Sequence[str], points: list[tuple[float, float]], st: ClosedLoopMapSettings, workers: int
) -> dict[str, list[_Outcome]]:
    """Every run at every point: chunks of points per run, in ``workers`` processes (in this one if 1)."""
    per = max(1, math.ceil(len(points) / workers))
    chunks = [(label, i) for label in runs for i in range(0, len(points), per)]
    if workers == 1:
        parts = [_chunk(source, label, points[i : i + per], st) for label, i in chunks]
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(_chunk, source, label, points[i : i + per], st) for label, i in chunks]
            parts = [f.result() for f in futures]
    out: dict[str, list[_Outcome]] = {label: [] for label in runs}
    for (label, _), part in zip(chunks, parts, strict=True):
        out[label].extend(part)
    return out
