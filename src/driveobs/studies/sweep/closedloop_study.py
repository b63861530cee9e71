"""The ``closed_loop`` base study: a closed-loop scenario (issue 12, :mod:`driveobs.studies.closedloop`) swept,
with the loss of control as a metric.

One run is the closed-loop scenario (by name or file, ``[sweep] scenario``) with the run's edits:

1. ``[sweep.set]`` and ``scenario.<path>`` edits of the scenario file, and every ``observer.<parameter>``
   value written into the observer's ``parameters`` table (a factor multiplies the value the observer's model
   has in the file); the scenario is read again from the edited file (:mod:`driveobs.studies.closedloop.spec`:
   every observer is rebuilt from its table with its model, nothing is keyed on a parameter's name);
2. ``plant.<parameter>`` values on the plant model (:meth:`driveobs.model.Model.with_parameters`);
3. ``load.scale`` (a factor on the load profile, N m or per line), ``load.per_line`` (an induction machine: a
   constant level ``r`` in units of the line torque, reached along the scenario's own first load ramp: the
   load is zero until the scenario's load profile first leaves zero and rises linearly to ``r`` where that
   profile first stops changing), ``speed_ref.scale`` (a factor on the speed reference; the line torque of a
   per-line load follows it), ``noise.scale`` / ``noise.std.<output>`` and the run's noise seed (a scenario
   with ``[noise]``); windows past ``t_end`` are cut (:meth:`ClosedLoopScenario.shortened`);
4. :func:`driveobs.studies.closedloop.run_closed_loop`: the sensored reference and every selected observer
   (``[sweep] observers``), each in its own closed loop;
5. the metrics per run label (``sensored`` and each observer): ``<label>/lost_control`` (sustained angle or
   speed error beyond the scenario's ``[lost_control]`` rule inside the windows), ``<label>/lost_control_at``
   (s, null when control is kept), and per window ``<label>/<window>/lost_control`` and
   ``<label>/<window>/<error>/rms`` and ``.../max`` for the errors ``speed_error`` (``omega - omega_ref``),
   ``speed_estimation_error`` (``omega_hat - omega``) and ``angle_error`` (``theta_hat - theta_field``),
   rad/s and rad electrical (:class:`driveobs.studies.closedloop.run.WindowMetrics`).

The study is built once per process (:func:`~driveobs.studies.sweep.registry.get_study`): the base scenario is
read once; the closed loops and the observers' kernels are compiled by the first run of a process and reused
by every later run (their parameters are arguments, not constants of the compiled code). A run whose set-up or
simulation the library refuses keeps its message in ``error`` and null metrics. The runs are independent and
seeded: a chunk gives the same rows wherever it runs.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import ArrayLike, NDArray

from ...errors import DriveObsError, ScenarioError
from ...flux import InductionRoles
from ...report.metrics import window_mask
from ...simulation import MeasurementNoise, Profile
from ...simulation.profiles import Scaled
from ...tomltable import Table, TomlSource
from ..closedloop.spec import MARK, SENSORED, ClosedLoopScenario, LoadSpec, NoiseSpec, closed_loop_from_table
from .spec import CLOSED_LOOP_ERRORS, Axis, SweepSpec, Target
from .study import RunDetail, _set, run_fields, scenario_data

__all__ = ["ClosedLoopStudy", "LoadLevel"]

FloatArray = NDArray[np.float64]
Row = dict[str, Any]


# ---------------------------------------------------------------------------------------------- profiles
@dataclass(frozen=True)
class LoadLevel(Profile):
    """Zero until ``t_on``, a linear ramp to ``level`` at ``t_full`` (a step when they are equal), then
    ``level``: a constant load level reached along the scenario's first load ramp (see the module docstring).
    """

    t_on: float
    t_full: float
    level: float

    def __call__(self, t: ArrayLike) -> FloatArray:
        tt = np.asarray(t, dtype=np.float64)
        if self.t_full > self.t_on:
            return np.asarray(self.level * np.clip((tt - self.t_on) / (self.t_full - self.t_on), 0.0, 1.0))
        return np.where(tt >= self.t_on, self.level, 0.0)

    def left(self, t: ArrayLike) -> FloatArray:
        tt = np.asarray(t, dtype=np.float64)
        if self.t_full > self.t_on:
            return self(tt)
        return np.where(tt > self.t_on, self.level, 0.0)

    def describe(self) -> dict[str, Any]:
        return {"type": "load_level", "t_on": self.t_on, "t_full": self.t_full, "level": self.level}


def first_ramp(sc: ClosedLoopScenario) -> tuple[float, float]:
    """``(t_on, t_full)`` of the scenario's load profile on its time grid: the last sample before it first
    leaves zero and the first sample after that where it stops changing.

    Raises
    ------
    ScenarioError
        If the load profile is zero throughout (no onset to start a level at).
    """
    t = np.arange(round(sc.t_end / sc.Ts) + 1) * sc.Ts
    p = np.asarray(sc.load.profile(t), dtype=float)
    nonzero = np.nonzero(np.abs(p) > 0.0)[0]
    if nonzero.size == 0:
        raise ScenarioError(f"{sc.source}: [load] {sc.load.name}: the load profile is zero throughout: no onset")
    i0 = int(nonzero[0])
    t_on = float(t[i0 - 1]) if i0 > 0 else 0.0
    tol = 1e-9 * float(np.max(np.abs(p)))
    dp = np.abs(np.diff(p))
    flat = np.nonzero(dp[i0:] <= tol)[0]
    t_full = float(t[i0 + int(flat[0])]) if flat.size else float(t[-1])
    return t_on, t_full


# ---------------------------------------------------------------------------------------------- the study
class ClosedLoopStudy:
    """Runs of a closed-loop scenario (see the module docstring)."""

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec
        data = scenario_data(spec)
        if MARK not in data:
            raise spec.error("sweep", "scenario", f"{spec.scenario}: not a closed-loop scenario (no [{MARK}] table)")
        self.data = data
        try:
            self.base = self._build(copy.deepcopy(data))
        except DriveObsError as exc:
            raise spec.error("sweep", "scenario", str(exc)) from None
        self.labels = self._labels()
        self.windows = self.base.windows
        if not self.windows:
            raise spec.error(
                "metrics", "window", "the scenario has no windows (inside the run): give [[metrics.window]]"
            )
        self.errors = spec.metrics.errors or CLOSED_LOOP_ERRORS
        self.toml_axes = [a for a in spec.axes if any(self._in_file(t) for t in a.targets)]
        self.schema = self._schema()

    # ------------------------------------------------------------------ set-up
    def _build(self, data: dict[str, Any]) -> ClosedLoopScenario:
        """The closed-loop scenario of the (edited) parsed file, with the sweep's windows, cut at its end."""
        source = TomlSource(str(self.spec.scenario), self.spec.scenario_text, ScenarioError, top_title="(top level)")
        sc = closed_loop_from_table(self.spec.scenario, Table(data, source, ()))
        if self.spec.metrics.windows:
            sc = dataclasses.replace(sc, windows=self.spec.metrics.windows)
        if any(w.t1 > sc.t_end for w in sc.windows):
            sc = sc.shortened(sc.t_end)
        return sc

    def _labels(self) -> tuple[str, ...]:
        """The observers run: ``[sweep] observers``, else every observer of the scenario."""
        have = [o.label for o in self.base.observers]
        for label in self.spec.observers:
            if label not in have:
                raise self.spec.error(
                    "sweep", "observers", f"the scenario has no observer {label!r} (its observers: {', '.join(have)})"
                )
        return tuple(self.spec.observers or have)

    @staticmethod
    def _in_file(t: Target) -> bool:
        return t.kind in ("scenario", "observer")

    def _schema(self) -> pa.Schema:
        fields = run_fields(self.spec)
        f64, b = pa.float64(), pa.bool_()
        for label in (SENSORED, *self.labels):
            fields += [pa.field(f"{label}/lost_control", b), pa.field(f"{label}/lost_control_at", f64)]
            for w in self.windows:
                fields.append(pa.field(f"{label}/{w.name}/lost_control", b))
                for e in self.errors:
                    fields += [pa.field(f"{label}/{w.name}/{e}/rms", f64), pa.field(f"{label}/{w.name}/{e}/max", f64)]
        return pa.schema(fields)

    def _select(self, sc: ClosedLoopScenario) -> ClosedLoopScenario:
        by_label = {o.label: o for o in sc.observers}
        return dataclasses.replace(sc, observers=tuple(by_label[k] for k in self.labels))

    # ------------------------------------------------------------------ one run's scenario
    def _value(self, t: Target, a: Axis, row: Mapping[str, Any], nominal: float) -> float:
        v = float(row[a.name])
        return v * nominal if t.factor else v

    def scenario_for(self, row: Mapping[str, Any]) -> ClosedLoopScenario:
        """The closed-loop scenario of run ``row`` (see the module docstring)."""
        sc = self.base
        if self.toml_axes:
            data = copy.deepcopy(self.data)
            for a in self.toml_axes:
                for t in a.targets:
                    self._edit(data, t, a, row)
            sc = self._build(data)
        sc = self._select(sc)
        for a in self.spec.axes:
            for t in a.targets:
                sc = self._apply(sc, t, a, row)
        if sc.noise is not None:
            sc = dataclasses.replace(sc, noise=NoiseSpec(sc.noise.noise, int(row["seed"])))
        return sc

    def _edit(self, data: dict[str, Any], t: Target, a: Axis, row: Mapping[str, Any]) -> None:
        """One target that edits the scenario file (``scenario.<path>``, an observer model's parameter)."""
        edits: list[tuple[tuple[str | int, ...], Any]] = []
        if t.kind == "scenario":
            edits.append((t.path, row[a.name]))
        elif t.kind == "observer":
            for o in self.base.observers:
                if t.ekf in (None, o.label) and t.name in o.model.parameter_values:
                    value = self._value(t, a, row, o.model.parameter_values[t.name])
                    edits.append((("observers", o.label, "parameters", t.name), value))
        for path, value in edits:
            try:
                _set(data, path, value)
            except KeyError as exc:
                raise ScenarioError(f"{self.spec.scenario}: {t.text!r}: {exc.args[0]}") from None

    def _apply(self, sc: ClosedLoopScenario, t: Target, a: Axis, row: Mapping[str, Any]) -> ClosedLoopScenario:
        """One target that is not an edit of the file, on the scenario."""
        v = float(row[a.name])
        if t.kind == "plant":
            value = self._value(t, a, row, sc.plant.parameter_values[t.name])
            return dataclasses.replace(sc, plant=sc.plant.with_parameters(**{t.name: value}))
        if t.kind == "load_scale":
            return dataclasses.replace(sc, load=dataclasses.replace(sc.load, profile=Scaled(sc.load.profile, v)))
        if t.kind == "load_level":
            t_on, t_full = first_ramp(self.base)
            load = LoadSpec(sc.load.name, sc.load.kind, LoadLevel(t_on, t_full, v), "per_line")
            return dataclasses.replace(sc, load=load)
        if t.kind == "speed_scale":
            ref = Scaled(sc.controller.speed_ref, v)
            return dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, speed_ref=ref))
        if t.kind in ("noise_scale", "noise_std"):
            assert sc.noise is not None  # check() refuses a noise axis without [noise]
            old = sc.noise.noise
            std = {k: s * v for k, s in old.std.items()} if t.kind == "noise_scale" else {**old.std, t.name: v}
            noise = MeasurementNoise(std, old.quantum, in_feedback=True)
            return dataclasses.replace(sc, noise=NoiseSpec(noise, sc.noise.seed))
        return sc

    # ------------------------------------------------------------------ running
    def _row(self, row: Mapping[str, Any], chunk: int) -> Row:
        base: Row = {"run": int(row["run"]), "chunk": chunk, "seed": int(row["seed"])}
        base.update({a.name: float(row[a.name]) for a in self.spec.axes if not a.is_seed})
        return base

    def _run(self, row: Mapping[str, Any], chunk: int) -> tuple[Row, Any]:
        """One run's row (metrics, or its ``error``) and its :class:`~driveobs.studies.closedloop.ClosedLoopRun`."""
        from ..closedloop import run_closed_loop

        out = self._row(row, chunk)
        try:
            sc = self.scenario_for(row)
            run = run_closed_loop(sc, progress=False)
        except DriveObsError as exc:
            out["error"] = " ".join(f"closed loop: {exc}".split())
            return out, None
        for label, rs in run.summary.runs.items():
            out[f"{label}/lost_control"] = rs.lost_control
            out[f"{label}/lost_control_at"] = rs.lost_control_at
            for w in self.windows:
                m = rs.windows[w.name]
                out[f"{label}/{w.name}/lost_control"] = m.lost_control
                for e in self.errors:
                    out[f"{label}/{w.name}/{e}/rms"] = getattr(m, f"{e}_rms")
                    out[f"{label}/{w.name}/{e}/max"] = getattr(m, f"{e}_max")
        return out, run

    def run_chunk(self, rows: Sequence[Mapping[str, Any]], chunk: int) -> pa.Table:
        """The rows of the runs ``rows`` (``run``, ``seed`` and the axes' values), as a table of :attr:`schema`."""
        out = [self._run(row, chunk)[0] for row in rows]
        out.sort(key=lambda r: int(r["run"]))
        columns = {f.name: [r.get(f.name) for r in out] for f in self.schema}
        return pa.table(columns, schema=self.schema)

    def run_detail(self, row: Mapping[str, Any]) -> RunDetail:
        """One run with the sensored reference's recording (``driveobs sweep --rerun``)."""
        base, run = self._run(row, -1)
        return RunDetail(base, None if run is None else run.recordings[SENSORED], {})

    # ------------------------------------------------------------------ checks
    def check(self) -> None:
        """Check every axis against the scenario's plant and observers, the windows and the analysis columns
        (errors name the field)."""
        spec = self.spec
        for i, a in enumerate(spec.axes):
            for t in a.targets:
                self._check_target(f"axis[{i}]", a, t)
        grid = np.arange(round(self.base.t_end / self.base.Ts) + 1) * self.base.Ts
        for w in self.windows:
            try:
                window_mask(grid, w)
            except DriveObsError:
                raise spec.error(
                    "metrics", "window", f"window {w.name!r} holds no sample of the run (t_end = {self.base.t_end})"
                ) from None
        names = set(self.schema.names)
        an = spec.analysis
        for key, cols in (("error", [an.error] if an.error else []), ("plane", list(an.plane or ()))):
            for c in cols:
                if c not in names:
                    raise spec.error("analysis", key, f"no column {c!r} in the results (e.g. {self.schema.names[-1]})")

    def _check_target(self, where: str, a: Axis, t: Target) -> None:
        spec, sc = self.spec, self.base
        ends = [min(a.values), max(a.values)] if a.draw == "values" else [a.low, a.high]
        if t.kind == "observer":
            if t.ekf is not None and t.ekf not in self.labels:
                raise spec.error(
                    where,
                    "target",
                    f"{t.text!r}: no observer {t.ekf!r} is run (the observers: {', '.join(self.labels)})",
                )
            models = [o.model for o in sc.observers if o.label in self.labels and t.ekf in (None, o.label)]
            if not any(t.name in m.parameter_names for m in models):
                have = sorted({n for m in models for n in m.parameter_names})
                raise spec.error(
                    where,
                    "target",
                    f"{t.text!r}: no observer's model has a parameter {t.name!r} (their parameters: {', '.join(have)})",
                )
        if t.kind == "plant" and t.name not in sc.plant.parameter_names:
            raise spec.error(
                where,
                "target",
                f"{t.text!r}: the plant model {sc.plant.name!r} has no parameter {t.name!r} "
                f"(its parameters: {', '.join(sc.plant.parameter_names)})",
            )
        if t.kind == "load_level":
            if not isinstance(sc.plant.flux, InductionRoles):
                raise spec.error(where, "target", f"{t.text!r}: the plant {sc.plant.name!r} has no line torque")
            try:
                first_ramp(sc)
            except DriveObsError as exc:
                raise spec.error(where, "target", f"{t.text!r}: {exc}") from None
        if t.kind in ("noise_scale", "noise_std", "seed") and sc.noise is None:
            raise spec.error(where, "target", f"{t.text!r}: the scenario {sc.name!r} has no [noise]")
        if t.kind == "noise_std" and t.name not in sc.plant.output_names:
            raise spec.error(
                where,
                "target",
                f"{t.text!r}: {t.name!r} is not an output of the plant "
                f"(its outputs: {', '.join(sc.plant.output_names)})",
            )
        factor = t.kind in ("load_scale", "speed_scale", "noise_scale") or (
            t.kind in ("plant", "observer") and t.factor
        )
        if factor and t.kind != "load_scale" and not min(ends) > 0:
            raise spec.error(
                where, "range" if a.draw != "values" else "values", f"{t.text!r}: a factor must be positive"
            )
        if t.kind == "scenario":
            for v in ends:
                data = copy.deepcopy(self.data)
                try:
                    _set(data, t.path, v)
                    self._build(data)
                except KeyError as exc:
                    raise spec.error(where, "target", f"{t.text!r}: {exc.args[0]} in {spec.scenario}") from None
                except DriveObsError as exc:
                    raise spec.error(where, "target", f"{t.text!r} = {v!r}: {exc}") from None
