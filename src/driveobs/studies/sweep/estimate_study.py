"""The ``estimate`` base study: the EKFs of a ``driveobs estimate`` configuration over simulated recordings.

The plant, its drivers and its noise are a scenario's (:mod:`driveobs.studies.scenario`; its own ``[ekf]``
tables are not run); the filters are the ``[[filter]]`` tables of an estimate configuration
(:class:`driveobs.studies.estimate.config.EstimateConfig`) on the model named by ``model`` (a library
machine) or ``model_file``, set up as ``driveobs estimate`` sets them up
(:func:`driveobs.studies.estimate.prepare.prepare`: the outputs each filter measures, ``x0 = "measured"``
read from the run's recording, ``x0_offset``). Everything else (axes, batch EKF, metrics) is the scenario
study's (:class:`~driveobs.studies.sweep.study.ScenarioStudy`). A filter reads ``<output>_meas`` where the
plant's noise made one, else ``<output>``. ``[analysis] start`` of the configuration is refused (the filters
start with the recording); its windows are the sweep's.
"""

from __future__ import annotations

from dataclasses import dataclass

from ...errors import DriveObsError
from ...estimation import EKFConfig
from ...model import Model
from ...recording import Recording
from .spec import SweepSpec
from .study import ScenarioStudy, _Sim

__all__ = ["EstimateStudy"]


@dataclass(frozen=True, eq=False)
class ConfigFilter:
    """A ``[[filter]]`` of the configuration, seen as a scenario's EKF (label, model, channels)."""

    label: str
    model: Model
    config0: EKFConfig

    def config(self, Ts: float) -> EKFConfig:
        """The configuration as set up on the first recording (``x0`` as measured there)."""
        return self.config0

    def measurement_channel(self, output: str, recording: Recording) -> str:
        return f"{output}_meas" if f"{output}_meas" in recording else output


class EstimateStudy(ScenarioStudy):
    """Runs of an estimate configuration's EKFs over a scenario's simulated plant (see the module docstring)."""

    def __init__(self, spec: SweepSpec) -> None:
        from ...machines import get_machine
        from ...modelfile import load_model
        from ..estimate.config import EstimateConfig

        try:
            self.config = EstimateConfig.from_toml(spec.config_text, source=str(spec.config))
        except DriveObsError as exc:
            raise spec.error("sweep", "config", str(exc)) from None
        if self.config.analysis.start is not None:
            raise spec.error("sweep", "config", f"{spec.config}: [analysis] start is not used by a sweep: remove it")
        try:
            self.filter_base = get_machine(spec.model) if spec.model else load_model(str(spec.model_file))
        except DriveObsError as exc:
            raise spec.error("sweep", "model" if spec.model else "model_file", str(exc)) from None
        self._spec_for_filters = spec
        self.filters: dict[str, ConfigFilter] = {}
        super().__init__(spec)

    def _configured(self, rec: Recording) -> dict[str, tuple[Model, EKFConfig]]:
        from ..estimate.prepare import prepare

        try:
            return {f.spec.label: (f.model, f.config) for f in prepare(self.filter_base, self.config, rec, None)}
        except DriveObsError as exc:
            raise self._spec_for_filters.error("sweep", "config", str(exc)) from None

    def _ekfs(self, sc: object) -> list[ConfigFilter]:
        if not self.filters:  # set up once, on a short simulation of the base scenario
            rec = self._short_recording()
            for label, (model, cfg) in self._configured(rec).items():
                self._check_Ts(label, cfg, self.base.plant.Ts)
                self.filters[label] = ConfigFilter(label, model, cfg)
        wanted = self._spec_for_filters.ekfs or tuple(self.filters)
        missing = [w for w in wanted if w not in self.filters]
        if missing:
            raise self._spec_for_filters.error(
                "sweep",
                "ekfs",
                f"the configuration has no filter {missing[0]!r} (its filters: {', '.join(self.filters)})",
            )
        return [self.filters[w] for w in wanted]

    def _labels(self) -> tuple[str, ...]:
        return tuple(f.label for f in self._ekfs(None))

    def filter_for(self, sim: _Sim, label: str) -> tuple[ConfigFilter, EKFConfig]:
        _, cfg = self._configured(sim.recording)[label]
        self._check_Ts(label, cfg, sim.scenario.plant.Ts)
        return self.filters[label], cfg

    def _check_Ts(self, label: str, cfg: EKFConfig, Ts: float) -> None:
        if abs(cfg.Ts - Ts) > 1e-9 * Ts:
            raise self._spec_for_filters.error(
                "sweep", "config", f"[[filter]] {label!r}: Ts = {cfg.Ts!r} s, but the plant is sampled every {Ts!r} s"
            )
