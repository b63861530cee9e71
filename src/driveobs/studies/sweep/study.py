"""The base studies of a sweep: what one run is, and the metrics kept of it.

A study is built once per process from the :class:`~driveobs.studies.sweep.spec.SweepSpec` (:func:`get_study`:
the scenario is loaded and every model's kernels are compiled or loaded from the disk cache *once per worker*,
never per task) and runs chunks of runs (:meth:`ScenarioStudy.run_chunk`) into rows of a fixed schema
(:attr:`ScenarioStudy.schema`).

``scenario`` (:class:`ScenarioStudy`): a section-5 scenario (:mod:`driveobs.studies.scenario`). One run:

1. the scenario with the run's ``scenario.<path>`` edits (operating points, noise levels, ...);
2. the plant's simulation (:func:`driveobs.simulation.simulate`) with the run's plant parameter values (an
   array: no recompilation) and the run's noise seed (which replaces the scenario's ``[plant] seed``);
3. the true value of every estimated state (:mod:`.truth`, with the run's plant values);
4. every selected EKF over the recording, open loop, as in ``driveobs reproduce``: the runs of a chunk that
   share a model and a time grid go through one :func:`driveobs.estimation.run_ekf_batch` call, each with its
   own signals, initial state, ``Q``, ``R`` and (mismatched) parameter values;
5. the metrics (columns ``<ekf>/<window>/<state>/rms`` and ``.../max``, ``<ekf>/<window>/nis_mean`` and
   ``nis_ok``, ``<ekf>/<window>/monitor_flagged`` and ``monitor_spans`` (the fraction of the window and the
   number of the monitor's spans "observability not guaranteed" in it), ``<ekf>/failed``, ``<ekf>/failed_t``,
   ``<ekf>/diverged``,
   ``op/<window>/<channel>`` and, for a scenario with induction-machine indicators, ``op/<window>/T_m``,
   ``psi_rd`` and ``omega_e_line``: the operating point and the unobservability line of section 4.4 at the
   run's plant values). A metric that does not exist for a run (a window after the filter failed) is null.

A run whose set-up the library refuses (e.g. a parameter draw that makes the simulation blow up) is kept: its
``error`` column holds the message and its metrics are null.

Extension point: the closed-loop scenarios of issue 12 (the observer's estimate in the control loop, with
"loss of control" as a metric) are one more :class:`Study` (``schema``, ``run_chunk``, ``run_detail``,
``check``), listed in :data:`driveobs.studies.sweep.registry.STUDY_CLASSES` under the ``study`` name of the
sweep file, as :mod:`.estimate_study` is.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from ...errors import DriveObsError, ScenarioError
from ...estimation import EKFConfig, Estimate, nis_bounds, run_ekf_batch
from ...kernels import Kernels, compile_model
from ...model import Model
from ...recording import Recording, stack
from ...report.metrics import Window, estimation_error, max_abs, rms, window_mask
from ...tomltable import Table, TomlSource
from ..scenario import Scenario
from .spec import Axis, SweepSpec, Target
from .truth import evaluator, true_states

__all__ = ["FilterLike", "RunDetail", "ScenarioStudy", "Study"]

FloatArray = NDArray[np.float64]
Row = dict[str, Any]


@dataclass(frozen=True, eq=False)
class RunDetail:
    """One run with its signals (``driveobs sweep --rerun``): the row, the recording and each EKF's estimate."""

    row: Row
    recording: Recording | None
    estimates: dict[str, Estimate]


class FilterLike(Protocol):
    """What a study needs of an EKF: a scenario's :class:`~driveobs.studies.scenario.EKFSpec`, or a filter of
    an estimate configuration (:mod:`.estimate_study`)."""

    @property
    def label(self) -> str: ...

    @property
    def model(self) -> Model: ...

    def config(self, Ts: float) -> EKFConfig: ...

    def measurement_channel(self, output: str, recording: Recording) -> str: ...


class Study(Protocol):
    """What a base study offers the executor."""

    schema: pa.Schema

    def run_chunk(self, rows: Sequence[Mapping[str, Any]], chunk: int) -> pa.Table: ...

    def run_detail(self, row: Mapping[str, Any]) -> RunDetail: ...

    def check(self) -> None: ...


# ---------------------------------------------------------------------------------------------- scenario edits
def _build(spec: SweepSpec, data: dict[str, Any]) -> Scenario:
    from ..scenario import scenario_from_table  # the scenario loader, fed the edited file

    source = TomlSource(str(spec.scenario), spec.scenario_text, ScenarioError, top_title="(top level)")
    return scenario_from_table(spec.scenario, Table(data, source, ()), spec.tuning)


def _set(data: dict[str, Any], path: tuple[str | int, ...], value: Any) -> None:
    """Set ``path`` of the parsed scenario file to ``value``; missing tables on the way are created, a list
    index must exist. Raises ``KeyError`` with the part that cannot be followed."""
    node: Any = data
    for i, part in enumerate(path):
        last = i == len(path) - 1
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                raise KeyError(f"{_shown(path[:i])} has no entry [{part}]")
            if last:
                node[part] = _like(node[part], value)
            else:
                node = node[part]
            continue
        if not isinstance(node, dict):
            raise KeyError(f"{_shown(path[:i])} is not a table")
        if last:
            node[part] = _like(node.get(part), value)
        else:
            node = node.setdefault(part, {})


def _like(old: Any, value: Any) -> Any:
    """A whole ``value`` as an integer unless the file has a float there (``substeps = 2``: an integer field
    refuses ``2.0``; a number field takes ``2`` as well)."""
    whole = isinstance(value, float) and value.is_integer() and abs(value) < 2**53
    return int(value) if whole and not isinstance(old, float) else value


def _shown(path: tuple[str | int, ...]) -> str:
    text = ""
    for p in path:
        text += f"[{p}]" if isinstance(p, int) else (f".{p}" if text else p)
    return text or "the file"


# ---------------------------------------------------------------------------------------------- the study
@dataclass(frozen=True, eq=False)
class _Sim:
    """A simulated run waiting for its filters."""

    row: Row
    scenario: Scenario
    recording: Recording
    plant_values: dict[str, float]


def scenario_data(spec: SweepSpec) -> dict[str, Any]:
    """The base scenario file of ``spec`` as TOML data, with the sweep's fixed settings (``[sweep.set]``)
    applied; errors name the sweep file's field."""
    try:
        data = tomllib.loads(spec.scenario_text)
    except tomllib.TOMLDecodeError as exc:
        raise spec.error("sweep", "scenario", f"{spec.scenario}: not valid TOML ({exc})") from None
    for path, value in spec.fixed:
        try:
            _set(data, path, value)
        except KeyError as exc:
            raise spec.error("sweep.set", repr(_shown(path)), str(exc.args[0])) from None
    return data


def run_fields(spec: SweepSpec) -> list[pa.Field]:
    """The columns every study's results start with: run, chunk, seed, the axes' values, the run's error."""
    fields: list[pa.Field] = [pa.field("run", pa.int64()), pa.field("chunk", pa.int64()), pa.field("seed", pa.int64())]
    fields += [pa.field(a.name, pa.float64()) for a in spec.axes if not a.is_seed]
    fields.append(pa.field("error", pa.string()))
    return fields


class ScenarioStudy:
    """Runs of a section-5 scenario (see the module docstring)."""

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec
        data = scenario_data(spec)
        # the scenario needs a seed once a noise axis adds noise; each run's own seed replaces it anyway
        plant = data.get("plant")
        if isinstance(plant, dict):
            plant.setdefault("seed", 0)
        self.data = data
        try:
            self.base = _build(spec, copy.deepcopy(data))
        except DriveObsError as exc:
            raise spec.error("sweep", "scenario", str(exc)) from None
        self.labels = self._labels()
        self.windows: tuple[Window, ...] = spec.metrics.windows or self.base.windows
        if not self.windows:
            raise spec.error("metrics", "window", "the scenario has no windows: give [[metrics.window]]")
        self.scenario_axes = [a for a in spec.axes if any(t.kind == "scenario" for t in a.targets)]
        self.plant_kernels = compile_model(self.base.plant.model)
        self.kernels: dict[str, Kernels] = {e.label: compile_model(e.model) for e in self._ekfs(self.base)}
        self.errors = self._error_states()
        self.plane = self._plane_setup()
        self.schema = self._schema()
        self._scenarios: dict[tuple[Any, ...], Scenario] = {}

    # ------------------------------------------------------------------ set-up
    def _labels(self) -> tuple[str, ...]:
        """The EKFs run: ``[sweep] ekfs``, else every EKF of the scenario."""
        spec = self.spec
        labels = [e.label for e in self.base.ekfs]
        if not labels:
            raise spec.error("sweep", "scenario", f"{spec.scenario}: the scenario has no EKF ([ekf.<label>]) to sweep")
        for label in spec.ekfs:
            if label not in labels:
                raise spec.error("sweep", "ekfs", f"the scenario has no EKF {label!r} (its EKFs: {', '.join(labels)})")
        return tuple(spec.ekfs or labels)

    def _short_recording(self) -> Recording:
        """The base scenario's first ten samples (channel names, initial states)."""
        short = copy.deepcopy(self.data)
        _set(short, ("plant", "t_end"), 10 * self.base.plant.Ts)
        return _build(self.spec, short).simulate()

    def _ekfs(self, sc: Scenario) -> Sequence[FilterLike]:
        return [sc.ekf(label) for label in self.labels]

    def _error_states(self) -> dict[str, tuple[str, ...]]:
        wanted = self.spec.metrics.errors
        out = {}
        for e in self._ekfs(self.base):
            names = e.model.state_names
            out[e.label] = tuple(s for s in wanted if s in names) if wanted else names
        for s in wanted:
            if not any(s in v for v in out.values()):
                have = sorted({n for e in self._ekfs(self.base) for n in e.model.state_names})
                raise self.spec.error("metrics", "errors", f"no EKF estimates {s!r} (their states: {', '.join(have)})")
        return out

    def _plane_setup(self) -> Any:
        ind = self.base.indicators
        if ind is None or ind.kind != "induction":
            return None
        from ...observability.conditions import induction_conditions, unobservability_line

        cond = induction_conditions(ind.model)
        return ind.model, cond, evaluator(ind.model.expand(cond.T_m)), unobservability_line(cond)

    def _schema(self) -> pa.Schema:
        fields = run_fields(self.spec)
        f64, b = pa.float64(), pa.bool_()
        for w in self.windows:
            for ch in self.spec.metrics.means:
                fields.append(pa.field(f"op/{w.name}/{ch}", f64))
            if self.plane is not None:
                fields += [pa.field(f"op/{w.name}/{q}", f64) for q in ("T_m", "psi_rd", "omega_e_line")]
        for label in self.labels:
            fields += [pa.field(f"{label}/failed", b), pa.field(f"{label}/failed_t", f64)]
            fields.append(pa.field(f"{label}/diverged", b))
            for w in self.windows:
                for s in self.errors[label]:
                    fields += [pa.field(f"{label}/{w.name}/{s}/rms", f64), pa.field(f"{label}/{w.name}/{s}/max", f64)]
                if self.spec.metrics.nis:
                    fields += [pa.field(f"{label}/{w.name}/nis_mean", f64), pa.field(f"{label}/{w.name}/nis_ok", b)]
                if self.spec.metrics.monitor:
                    fields.append(pa.field(f"{label}/{w.name}/monitor_flagged", f64))
                    fields.append(pa.field(f"{label}/{w.name}/monitor_spans", pa.int64()))
        return pa.schema(fields)

    # ------------------------------------------------------------------ one run's set-up
    def scenario_for(self, row: Mapping[str, Any]) -> Scenario:
        """The scenario with the run's ``scenario.<path>`` edits (built once per distinct set of values)."""
        if not self.scenario_axes:
            return self.base
        key = tuple(row[a.name] for a in self.scenario_axes)
        sc = self._scenarios.get(key)
        if sc is None:
            data = copy.deepcopy(self.data)
            for a in self.scenario_axes:
                for t in a.targets:
                    if t.kind == "scenario":
                        _set(data, t.path, row[a.name])
            sc = _build(self.spec, data)
            if len(self._scenarios) > 256:
                self._scenarios.clear()
            self._scenarios[key] = sc
        return sc

    def _value(self, target: Target, axis: Axis, row: Mapping[str, Any], nominal: float) -> float:
        v = float(row[axis.name])
        return v * nominal if target.factor else v

    def plant_values(self, sc: Scenario, row: Mapping[str, Any]) -> dict[str, float]:
        values = dict(sc.plant.model.parameter_values)
        for a in self.spec.axes:
            for t in a.targets:
                if t.kind == "plant":
                    values[t.name] = self._value(t, a, row, values[t.name])
        return values

    def filter_for(self, sim: _Sim, label: str) -> tuple[FilterLike, EKFConfig]:
        """The EKF ``label`` of a simulated run and its configuration before the run's axes."""
        e = sim.scenario.ekf(label)
        return e, e.config(sim.scenario.plant.Ts)

    def ekf_setup(
        self, e: FilterLike, cfg: EKFConfig, row: Mapping[str, Any]
    ) -> tuple[EKFConfig, FloatArray, float, float]:
        """The run's EKF ``e``: its config, parameter values, and the factors on ``Q`` and ``R``."""
        params = dict(e.model.parameter_values)
        q = r = 1.0
        for a in self.spec.axes:
            for t in a.targets:
                if t.ekf is not None and t.ekf != e.label:
                    continue
                if t.kind == "observer" and t.name in params:
                    params[t.name] = self._value(t, a, row, params[t.name])
                elif t.kind == "q_scale":
                    q *= float(row[a.name])
                elif t.kind == "r_scale":
                    r *= float(row[a.name])
        p = np.array([params[n] for n in e.model.parameter_names], dtype=float)
        return cfg, p, q, r

    def simulate(self, row: Mapping[str, Any]) -> _Sim:
        sc = self.scenario_for(row)
        pl = sc.plant
        values = self.plant_values(sc, row)
        rec = sc.simulate(
            seed=int(row["seed"]),
            params=np.array([values[n] for n in pl.model.parameter_names], dtype=float),
        )
        return _Sim(dict(row), sc, rec, values)

    # ------------------------------------------------------------------ running
    def run_chunk(self, rows: Sequence[Mapping[str, Any]], chunk: int) -> pa.Table:
        """The rows of the runs ``rows`` (``run``, ``seed`` and the axes' values), as a table of :attr:`schema`."""
        out: dict[int, Row] = {}
        sims: list[_Sim] = []
        for row in rows:
            base: Row = {"run": int(row["run"]), "chunk": chunk, "seed": int(row["seed"])}
            base.update({a.name: float(row[a.name]) for a in self.spec.axes if not a.is_seed})
            out[base["run"]] = base
            try:
                sim = self.simulate(row)
                base.update(self._operating_point(sim))
                sims.append(sim)
            except DriveObsError as exc:
                base["error"] = " ".join(f"simulation: {exc}".split())
        for label in self.labels:
            self._filters(label, sims, out)
        columns = {f.name: [out[r].get(f.name) for r in sorted(out)] for f in self.schema}
        return pa.table(columns, schema=self.schema)

    def _filters(self, label: str, sims: Sequence[_Sim], out: dict[int, Row], keep: bool = False) -> list[Estimate]:
        """Run EKF ``label`` over the simulated runs, batched by model and time grid; metrics into ``out``."""
        groups: dict[tuple[Any, ...], list[tuple[_Sim, FilterLike, tuple[Any, ...]]]] = {}
        for sim in sims:
            if out[int(sim.row["run"])].get("error"):
                continue
            e, cfg = self.filter_for(sim, label)
            setup = self.ekf_setup(e, cfg, sim.row)
            key = (id(e.model), len(sim.recording), sim.recording.t[0], setup[0].Ts, setup[0].q_kind, setup[0].method)
            groups.setdefault(key, []).append((sim, e, setup))
        estimates: list[Estimate] = []
        for members in groups.values():
            estimates += self._batch(label, members, out, keep)
        return estimates

    def _batch(
        self, label: str, members: Sequence[tuple[_Sim, FilterLike, tuple[Any, ...]]], out: dict[int, Row], keep: bool
    ) -> list[Estimate]:
        e0, cfg0 = members[0][1], members[0][2][0]
        k = compile_model(e0.model)
        rec0 = members[0][0].recording
        U = np.stack([stack(s.recording, e.model.input_names) for s, e, _ in members])
        Y = np.stack(
            [
                stack(s.recording, tuple(e.measurement_channel(o, s.recording) for o in e.model.output_names))
                for s, e, _ in members
            ]
        )
        try:
            res = run_ekf_batch(
                k,
                rec0.t,
                U,
                Y,
                cfg0,
                x0=np.stack([c.x0 for _, _, (c, _, _, _) in members]),
                P0=np.stack([c.P0 for _, _, (c, _, _, _) in members]),
                Q=np.stack([c.Q * q for _, _, (c, _, q, _) in members]),
                R=np.stack([c.R * r for _, _, (c, _, _, r) in members]),
                params=np.stack([p for _, _, (_, p, _, _) in members]),
                parallel=False,
                on_divergence="mark",
            )
        except DriveObsError as exc:  # a set-up the filter refuses (e.g. a scaled Q not positive definite)
            for s, _, _ in members:
                out[int(s.row["run"])]["error"] = " ".join(f"EKF {label}: {exc}".split())
            return []
        estimates = []
        for b, (s, e, _) in enumerate(members):
            est = Estimate(
                t=res.t,
                x_hat=res.x_hat[b],
                P_diag=res.P_diag[b],
                state_names=res.state_names,
                label=label,
                angle=tuple(v.angle for v in e.model.states),
                nis=res.nis[b],
                output_names=tuple(e.model.output_names),
            )
            out[int(s.row["run"])].update(self._metrics(label, s, e, est, int(res.diverged_at[b])))
            if keep:
                estimates.append(est)
        return estimates

    # ------------------------------------------------------------------ metrics
    def _metrics(self, label: str, sim: _Sim, e: FilterLike, est: Estimate, failed_step: int) -> Row:
        rec, t = sim.recording, sim.recording.t
        row: Row = {
            f"{label}/failed": failed_step >= 0,
            f"{label}/failed_t": float(t[failed_step]) if failed_step >= 0 else None,
        }
        truth = true_states(e.model, sim.scenario.plant.model, rec, sim.plant_values)
        n_ok = failed_step if failed_step >= 0 else len(t)
        ok = np.arange(len(t)) < n_ok
        angles = {v.name for v in e.model.states if v.angle}
        monitored = self._monitor(rec, e.model, est) if self.spec.metrics.monitor and failed_step < 0 else None
        p_out = len(e.model.output_names)
        for w in self.windows:
            mask = window_mask(t, w)
            usable = bool(ok[mask].all())
            for s in self.errors[label]:
                j = est.state_names.index(s)
                err = estimation_error(est.x_hat[mask, j], truth[s][mask], angle=s in angles) if usable else None
                row[f"{label}/{w.name}/{s}/rms"] = rms(err) if err is not None else None
                row[f"{label}/{w.name}/{s}/max"] = max_abs(err) if err is not None else None
            if self.spec.metrics.nis:
                nis = est.nis[mask]
                mean = float(np.mean(nis)) if usable else None
                row[f"{label}/{w.name}/nis_mean"] = mean
                if mean is not None:
                    lo, hi = nis_bounds(p_out, int(mask.sum()))
                    row[f"{label}/{w.name}/nis_ok"] = bool(lo <= mean <= hi)
            if monitored is not None:
                flags, spans = monitored
                row[f"{label}/{w.name}/monitor_flagged"] = float(np.mean(flags[mask]))
                row[f"{label}/{w.name}/monitor_spans"] = sum(1 for a, b in spans if a < w.t1 and b > w.t0)
        row[f"{label}/diverged"] = row[f"{label}/failed"] or self._diverged(label, row)
        return row

    def _diverged(self, label: str, row: Row) -> bool:
        div = self.spec.metrics.divergence
        if div is None or div.state not in self.errors[label]:
            return False
        value = row.get(f"{label}/{div.window}/{div.state}/rms")
        return value is not None and value > div.rms_above

    def _monitor(self, rec: Recording, model: Model, est: Estimate) -> tuple[FloatArray, list[tuple[float, float]]]:
        """The monitor (:func:`driveobs.monitor.monitor_recording` on the filter's estimate): 1 where its flag
        "observability not guaranteed" is raised, 0 elsewhere, and its spans."""
        from ...monitor import monitor_recording

        res = monitor_recording(rec, model, estimate=est, determinant=False)
        flags = np.zeros(len(rec.t))
        for t0, t1 in res.spans:
            flags[(rec.t >= t0) & (rec.t < t1)] = 1.0
        return flags, list(res.spans)

    def _operating_point(self, sim: _Sim) -> Row:
        rec, t = sim.recording, sim.recording.t
        row: Row = {}
        plane = None
        if self.plane is not None:
            model, cond, (names, fn), line = self.plane
            truth = true_states(model, sim.scenario.plant.model, rec, sim.plant_values)
            values = {
                **model.parameter_values,
                **{k: v for k, v in sim.plant_values.items() if k in model.parameter_values},
            }
            sig = {**{n: rec[n] for n in model.input_names if n in rec}, **truth, **values}
            T_m = np.broadcast_to(np.asarray(fn(*[sig[n] for n in names]), dtype=float), t.shape)
            a, b = cond.roles.rotor_flux
            psi = np.hypot(truth[a], truth[b])
            with np.errstate(divide="ignore", invalid="ignore"):
                w_line = line.omega_e(T_m, psi, values)
            plane = {"T_m": T_m, "psi_rd": psi, "omega_e_line": w_line}
        for w in self.windows:
            mask = window_mask(t, w)
            for ch in self.spec.metrics.means:
                row[f"op/{w.name}/{ch}"] = float(np.mean(np.asarray(rec[ch], dtype=float)[mask]))
            if plane is not None:
                for q, v in plane.items():
                    vals = v[mask]
                    vals = vals[np.isfinite(vals)]
                    row[f"op/{w.name}/{q}"] = float(np.mean(vals)) if vals.size else None
        return row

    def run_detail(self, row: Mapping[str, Any]) -> RunDetail:
        """One run with its recording and estimates (``driveobs sweep --rerun``)."""
        base: Row = {"run": int(row["run"]), "chunk": -1, "seed": int(row["seed"])}
        base.update({a.name: float(row[a.name]) for a in self.spec.axes if not a.is_seed})
        out = {base["run"]: base}
        try:
            sim = self.simulate(row)
        except DriveObsError as exc:
            base["error"] = " ".join(f"simulation: {exc}".split())
            return RunDetail(base, None, {})
        base.update(self._operating_point(sim))
        estimates = {label: self._filters(label, [sim], out, keep=True) for label in self.labels}
        return RunDetail(base, sim.recording, {k: v[0] for k, v in estimates.items() if v})

    # ------------------------------------------------------------------ checks
    def check(self) -> None:
        """Check every axis against the scenario's models and every metric name (errors name the field)."""
        spec = self.spec
        plant = self.base.plant.model
        ekfs = self._ekfs(self.base)
        for i, a in enumerate(spec.axes):
            where = f"axis[{i}]"
            for t in a.targets:
                self._check_target(where, a, t, plant, ekfs)
        for w in self.windows:
            try:
                window_mask(np.arange(0.0, self.base.plant.t_end + 0.5 * self.base.plant.Ts, self.base.plant.Ts), w)
            except DriveObsError:
                raise spec.error(
                    "metrics",
                    "window",
                    f"window {w.name!r} [{w.t0}, {w.t1}] holds no sample of the run (t_end = {self.base.plant.t_end})",
                ) from None
        div = spec.metrics.divergence
        if div is not None:
            if div.window not in [w.name for w in self.windows]:
                raise spec.error(
                    "metrics.divergence",
                    "window",
                    f"no window {div.window!r} (the windows: {', '.join(w.name for w in self.windows)})",
                )
            if not any(div.state in v for v in self.errors.values()):
                raise spec.error(
                    "metrics.divergence", "state", f"no kept error of {div.state!r} (add it to [metrics] errors)"
                )
        if spec.metrics.means:
            rec = self._short_recording()
            for ch in spec.metrics.means:
                if ch not in rec:
                    raise spec.error(
                        "metrics", "means", f"the recording has no channel {ch!r} (it has: {', '.join(rec.names)})"
                    )
        names = set(self.schema.names)
        an = spec.analysis
        for key, cols in (("error", [an.error] if an.error else []), ("plane", list(an.plane or ()))):
            for c in cols:
                if c not in names:
                    raise spec.error(
                        "analysis", key, f"no column {c!r} in the results (e.g. {', '.join(self.schema.names[-3:])})"
                    )

    def _check_target(self, where: str, a: Axis, t: Target, plant: Model, ekfs: Sequence[FilterLike]) -> None:
        spec = self.spec
        lows = [min(a.values), max(a.values)] if a.draw == "values" else [a.low, a.high]
        if t.ekf is not None and t.ekf not in self.labels:
            raise spec.error(
                where, "target", f"{t.text!r}: no EKF {t.ekf!r} is run (the EKFs: {', '.join(self.labels)})"
            )
        if t.kind == "plant" and t.name not in plant.parameter_names:
            raise spec.error(
                where,
                "target",
                f"{t.text!r}: the plant model {plant.name!r} has no parameter {t.name!r} "
                f"(its parameters: {', '.join(plant.parameter_names)})",
            )
        if t.kind == "observer":
            models = [e.model for e in ekfs if t.ekf in (None, e.label)]
            if not any(t.name in m.parameter_names for m in models):
                have = sorted({n for m in models for n in m.parameter_names})
                raise spec.error(
                    where,
                    "target",
                    f"{t.text!r}: no EKF's model has a parameter {t.name!r} (their parameters: {', '.join(have)})",
                )
        is_factor = t.kind in ("q_scale", "r_scale") or (t.kind in ("plant", "observer") and t.factor)
        if is_factor and not min(lows) > 0:
            raise spec.error(
                where, "range" if a.draw != "values" else "values", f"{t.text!r}: a factor must be positive"
            )
        if t.kind == "scenario":
            for v in lows:
                data = copy.deepcopy(self.data)
                try:
                    _set(data, t.path, v)
                    _build(spec, data)
                except KeyError as exc:
                    raise spec.error(where, "target", f"{t.text!r}: {exc.args[0]} in {spec.scenario}") from None
                except DriveObsError as exc:
                    raise spec.error(where, "target", f"{t.text!r} = {v!r}: {exc}") from None
