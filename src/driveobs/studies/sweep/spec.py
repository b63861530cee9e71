"""Sweep files: what a sweep runs (the base study), over which axes, and which metrics it keeps.

A sweep file is TOML; every key is checked where it is read and every error is one line that names the file,
the table and the field (:class:`~driveobs.errors.SweepError`)::

    [sweep]
    title = "IM EKF under parameter mismatch"
    study = "scenario"            # the base study: "scenario" (a section-5 scenario), "estimate" or
                                  # "closed_loop" (a closed-loop scenario of issue 12): STUDIES
    scenario = "im-zero-frequency"   # a scenario name or a .toml path (relative to this file)
    tuning = "paper"              # optional: the tuning of every EKF (default: the scenario's)
    ekfs = ["without-speed"]      # optional: the EKFs run (default: every EKF of the scenario)
    # observers = ["mras"]        # study = "closed_loop": the observers run (default: every observer)
    runs = 10000                  # samples of the random and Latin-hypercube axes (per grid point)
    seed = 2026                   # the design's seed: random draws, Latin hypercube, each run's noise seed
    chunk = 25                    # runs per task (a task loads the compiled kernels once per worker)

    # study = "estimate": the EKFs of a `driveobs estimate` configuration instead of the scenario's
    # config = "ekf.toml"         # its [[filter]] tables (relative to this file)
    # model = "im"                # the filters' model: a library machine, or model_file = "my.toml"

    [sweep.set]                   # optional: edits of the scenario file applied to every run
    "plant.t_end" = 2.0

    [[axis]]
    name = "R_s"                  # the column of the results (default: the target)
    target = "observer.R_s"       # or a list of targets that all take the axis' value
    draw = "lhs"                  # values | grid | uniform | loguniform | lhs
    range = [0.8, 1.2]            # grid (with steps = N), uniform, loguniform, lhs
    # values = [0.9, 1.0, 1.1]    # draw = "values" (the default when values is given)

    [metrics]
    errors = ["omega_e", "T_r"]   # the states whose window errors are kept (default: every estimated state)
    means = ["omega_e", "T_l"]    # recording channels whose window means locate the operating point
    nis = true                    # per window: mean NIS and whether it is inside its 95 % chi-square bounds
    monitor = false               # per window: the fraction of time the monitor flags "not guaranteed"
    divergence = { state = "omega_e", window = "steady", rms_above = 10.0 }
    [[metrics.window]]            # default: the scenario's windows
    name = "steady"
    t = [1.0, 2.0]

    [analysis]
    error = "without-speed/steady/omega_e/rms"      # the error of the sensitivity figure and the worst cases
    plane = ["op/steady/T_m", "op/steady/omega_e"]  # the operating plane of the divergence figure
    worst = 20                                      # worst cases listed

Targets (what an axis sets) of the ``scenario`` and ``estimate`` studies:

- ``plant.<parameter>``: a parameter of the simulated plant, in SI units (``factor = true``: a factor on its
  nominal value);
- ``observer.<parameter>``: a mismatch factor on that parameter of every EKF's model that has it
  (``ekf.<label>.<parameter>`` for one EKF; ``factor = false``: an absolute value);
- ``Q_scale``, ``R_scale`` (every EKF) or ``ekf.<label>.Q_scale``, ``ekf.<label>.R_scale``: factors on ``Q``
  and ``R`` of the tuning in use;
- ``seed``: the seed of the measurement noise (``values`` only, non-negative integers; without it each run
  gets its own seed from the design's ``seed`` and its run number);
- ``scenario.<path>``: any field of the scenario file, e.g. ``scenario.drivers[1].profile`` (a number is a
  constant profile: an operating point), ``scenario.noise.std.i_sa`` (a noise level), ``scenario.plant.t_end``.

``study = "closed_loop"`` (:mod:`driveobs.studies.sweep.closedloop_study`): the base study is a closed-loop
scenario (:mod:`driveobs.studies.closedloop`), one closed loop per run and observer plus the sensored
reference; ``[sweep] observers`` selects the observers (``ekfs`` is refused). Its targets:

- ``plant.<parameter>`` as above;
- ``observer.<parameter>``: a mismatch factor on that parameter of every observer's model that has it
  (``observer.<label>.<parameter>`` or ``ekf.<label>.<parameter>`` for one observer; ``factor = false``: an
  absolute value); the factor multiplies the observer model's value as the scenario file sets it;
- ``load.scale`` (a factor on the scenario's load profile) or ``load.per_line`` (an induction machine: a
  constant load level in units of the line torque, reached along the scenario's own first load ramp);
- ``speed_ref.scale``: a factor on the speed reference;
- ``noise.scale`` (a factor on every standard deviation of ``[noise]``) or ``noise.std.<output>`` (SI), and
  ``seed`` (the noise seed): only for a scenario with ``[noise]``;
- ``scenario.<path>``: any field of the closed-loop scenario file.

Its metrics (``[metrics] errors`` picks among ``speed_error``, ``speed_estimation_error``, ``angle_error``;
``[[metrics.window]]`` replaces the scenario's windows, inside which the loss of control is judged;
``means``, ``nis``, ``monitor`` and ``divergence`` are refused): per run label ``<label>/lost_control``,
``<label>/lost_control_at`` and per window ``<label>/<window>/lost_control`` and
``<label>/<window>/<error>/rms`` and ``.../max``.

The runs are the Cartesian product of the grid and value axes with ``runs`` samples of the random and
Latin-hypercube axes (:mod:`driveobs.studies.sweep.design`).
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ...errors import DriveObsError, SweepError
from ...names import check_label, check_text
from ...report.metrics import Window
from ...tomltable import REQUIRED, Table, read_toml, type_name

__all__ = [
    "STUDIES",
    "AnalysisSpec",
    "Axis",
    "Divergence",
    "MetricsSpec",
    "SweepSpec",
    "Target",
    "parse_path",
    "read_sweep",
]

Draw = Literal["values", "grid", "uniform", "loguniform", "lhs"]
TargetKind = Literal[
    "plant",
    "observer",
    "q_scale",
    "r_scale",
    "seed",
    "scenario",
    "load_scale",
    "load_level",
    "speed_scale",
    "noise_scale",
    "noise_std",
]

#: the base studies a sweep can run (:data:`driveobs.studies.sweep.registry.STUDY_CLASSES`)
STUDIES = ("scenario", "estimate", "closed_loop")
#: the targets only a closed-loop study has, and those it refuses
CLOSED_LOOP_KINDS: tuple[TargetKind, ...] = ("load_scale", "load_level", "speed_scale", "noise_scale", "noise_std")
NOT_CLOSED_LOOP_KINDS: tuple[TargetKind, ...] = ("q_scale", "r_scale")
#: the error signals a closed-loop study keeps per window (``[metrics] errors``)
CLOSED_LOOP_ERRORS = ("speed_error", "speed_estimation_error", "angle_error")
DRAWS: tuple[Draw, ...] = ("values", "grid", "uniform", "loguniform", "lhs")
_PATH_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_\-]*)((?:\[\d+\])*)$")
TARGET_FORMS = (
    "plant.<parameter>, observer.<parameter>, ekf.<label>.<parameter>, Q_scale, R_scale, ekf.<label>.Q_scale, "
    "ekf.<label>.R_scale, seed, scenario.<path>; closed_loop: observer.<label>.<parameter>, load.scale, "
    "load.per_line, speed_ref.scale, noise.scale, noise.std.<output>"
)


# ---------------------------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class Target:
    """One quantity an axis sets.

    Attributes
    ----------
    text
        As written in the file (``"observer.R_s"``).
    kind
        ``plant``, ``observer`` (a parameter of the EKFs' models), ``q_scale``, ``r_scale``, ``seed`` or
        ``scenario`` (a field of the scenario file); a closed-loop study's ``load_scale``, ``load_level``,
        ``speed_scale``, ``noise_scale``, ``noise_std``.
    name
        The parameter's name (``plant``, ``observer``) or the output's (``noise_std``), else ``""``.
    ekf
        The EKF's (or the closed-loop observer's) label for ``ekf.<label>.*`` and ``observer.<label>.*``
        targets, ``None`` for every EKF or observer.
    path
        For ``scenario`` targets: the keys and list indices into the scenario file.
    factor
        For parameters: the value multiplies the nominal value (else it replaces it).
    """

    text: str
    kind: TargetKind
    name: str = ""
    ekf: str | None = None
    path: tuple[str | int, ...] = ()
    factor: bool = False


@dataclass(frozen=True)
class Axis:
    """One axis of the sweep: a column of the results and the targets that take its value.

    Attributes
    ----------
    name
        Column name.
    targets
        What the value sets (one or more).
    draw
        ``values`` (the list), ``grid`` (``steps`` points from ``low`` to ``high``), ``uniform`` / ``loguniform``
        (``runs`` independent draws), ``lhs`` (``runs`` points of a Latin hypercube shared by every ``lhs`` axis).
    values
        The list of a ``values`` axis.
    low, high
        The range of the other draws.
    steps
        Points of a ``grid`` axis.
    """

    name: str
    targets: tuple[Target, ...]
    draw: Draw
    values: tuple[float, ...] = ()
    low: float = math.nan
    high: float = math.nan
    steps: int = 0

    @property
    def sampled(self) -> bool:
        """Whether the axis is drawn ``runs`` times (random or Latin hypercube) rather than enumerated."""
        return self.draw in ("uniform", "loguniform", "lhs")

    @property
    def is_seed(self) -> bool:
        return any(t.kind == "seed" for t in self.targets)


@dataclass(frozen=True)
class Divergence:
    """When a run counts as diverged besides a numerical failure of the filter: the RMS error of ``state`` in
    ``window`` above ``rms_above`` (the state's SI unit)."""

    state: str
    window: str
    rms_above: float


@dataclass(frozen=True)
class MetricsSpec:
    """The metrics kept per run (see the module docstring)."""

    windows: tuple[Window, ...] = ()
    errors: tuple[str, ...] = ()
    means: tuple[str, ...] = ()
    nis: bool = True
    monitor: bool = False
    divergence: Divergence | None = None


@dataclass(frozen=True)
class AnalysisSpec:
    """What the analysis after the sweep shows (see the module docstring); ``None``: chosen from the results."""

    error: str | None = None
    plane: tuple[str, str] | None = None
    worst: int = 20


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file, read and checked (plain data: it is sent to every worker).

    Attributes
    ----------
    source
        The sweep file.
    digest
        SHA-256 of the sweep file's and the scenario file's texts: the identity of the sweep for ``--resume``.
    title, study
        What it is; the base study (:data:`STUDIES`).
    scenario, scenario_text
        The scenario file and its text (the workers build the scenario from the text).
    tuning
        The tuning of every EKF, or ``None`` for the scenario's.
    ekfs
        The EKFs run, empty for all.
    fixed
        Edits of the scenario file applied to every run: ``(path, value)``.
    runs, seed, chunk
        Samples of the random axes, the design's seed, runs per task.
    axes, metrics, analysis
        See the module docstring.
    config, config_text, model, model_file
        The ``estimate`` study: the configuration file and its text, the filters' library machine or model
        file (``None`` otherwise).
    observers
        The ``closed_loop`` study: the observers run, empty for all.
    """

    source: Path
    digest: str
    title: str
    study: str
    scenario: Path
    scenario_text: str
    tuning: str | None
    ekfs: tuple[str, ...]
    fixed: tuple[tuple[tuple[str | int, ...], Any], ...]
    runs: int
    seed: int
    chunk: int
    axes: tuple[Axis, ...]
    metrics: MetricsSpec = field(default_factory=MetricsSpec)
    analysis: AnalysisSpec = field(default_factory=AnalysisSpec)
    config: Path | None = None
    config_text: str = ""
    model: str | None = None
    model_file: Path | None = None
    observers: tuple[str, ...] = ()

    def error(self, where: str, key: str | None, message: str) -> SweepError:
        """An error naming this file, the table ``where`` and the field ``key``."""
        return _error(self.source, where, key, message)


# ---------------------------------------------------------------------------------------------- reading
def _error(path: Path, where: str, key: str | None, message: str) -> SweepError:
    table = f"[{where}]" if where else "(top level)"
    return SweepError(f"{path}: {table}{' ' + key if key else ''}: {message}")


def parse_path(text: str) -> tuple[str | int, ...]:
    """``"drivers[1].profile"`` -> ``("drivers", 1, "profile")``.

    Raises
    ------
    ValueError
        If a part is not a key (letters, digits, ``_``, ``-``) followed by optional ``[index]`` suffixes.
    """
    out: list[str | int] = []
    for part in text.split("."):
        m = _PATH_PART.match(part)
        if not m:
            raise ValueError(f"{part!r} is not a key with optional [index] suffixes")
        out.append(m.group(1))
        out += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return tuple(out)


def _target(tab: Table, key: str, text: Any, factor: bool | None) -> Target:
    if not isinstance(text, str):
        raise tab.error(key, f"expected a target (a string), got {type_name(text)} {text!r}")
    head, _, rest = text.partition(".")
    if text in ("Q_scale", "R_scale"):
        return Target(text, "q_scale" if text == "Q_scale" else "r_scale")
    if text == "seed":
        return Target(text, "seed")
    simple: dict[str, TargetKind] = {
        "load.scale": "load_scale",
        "load.per_line": "load_level",
        "speed_ref.scale": "speed_scale",
        "noise.scale": "noise_scale",
    }
    if text in simple:
        return Target(text, simple[text])
    if text.startswith("noise.std.") and text.count(".") == 2:
        return Target(text, "noise_std", name=text.split(".")[2])
    if head == "observer" and rest.count(".") == 1:
        label, name = rest.split(".")
        return Target(text, "observer", name=name, ekf=label, factor=True if factor is None else factor)
    if head in ("plant", "observer") and rest and "." not in rest:
        default = head == "observer"
        return Target(text, head, name=rest, factor=default if factor is None else factor)  # type: ignore[arg-type]
    if head == "ekf" and rest.count(".") == 1:
        label, name = rest.split(".")
        if name in ("Q_scale", "R_scale"):
            return Target(text, "q_scale" if name == "Q_scale" else "r_scale", ekf=label)
        return Target(text, "observer", name=name, ekf=label, factor=True if factor is None else factor)
    if head == "scenario" and rest:
        try:
            return Target(text, "scenario", path=parse_path(rest))
        except ValueError as exc:
            raise tab.error(key, f"{text!r}: {exc}") from None
    raise tab.error(key, f"unknown axis {text!r} (the targets are {TARGET_FORMS})")


def _axis(tab: Table) -> Axis:
    raw = tab.raw("target")
    factor = tab.raw("factor", None)
    if factor is not None and not isinstance(factor, bool):
        raise tab.error("factor", f"expected true or false, got {type_name(factor)} {factor!r}")
    texts = raw if isinstance(raw, list) else [raw]
    if not texts:
        raise tab.error("target", "empty list of targets")
    targets = tuple(_target(tab, "target", t, factor) for t in texts)
    name = tab.string("name", texts[0] if isinstance(texts[0], str) else "")
    try:
        check_text(name, "name")
    except DriveObsError as exc:
        raise tab.error("name", str(exc).removeprefix("name: ")) from None
    is_seed = any(t.kind == "seed" for t in targets)
    if is_seed and name != "seed":
        raise tab.error("name", "the seed axis is the column 'seed' (give no name)")
    if (name in _RESERVED_COLUMNS and not is_seed) or "/" in name:
        raise tab.error("name", f"{name!r} is a column of the results itself (or holds '/'): choose another name")
    draw: Draw = tab.choice("draw", DRAWS, "values" if tab.has("values") else "uniform")
    if draw == "values":
        if tab.has("range") or tab.has("steps"):
            raise tab.error("range" if tab.has("range") else "steps", "not used with draw = 'values'")
        vals = tab.raw("values")
        if not isinstance(vals, list):
            raise tab.error("values", f"expected an array of numbers, got {type_name(vals)} {vals!r}")
        if not vals:
            raise tab.error("values", "empty list: an axis needs at least one value")
        values = tuple(tab.value_number("values", v, at=(i,)) for i, v in enumerate(vals))
        axis = Axis(name, targets, "values", values=values)
    else:
        if tab.has("values"):
            raise tab.error("values", f"not used with draw = {draw!r} (give range)")
        rng = tab.raw("range")
        if not (isinstance(rng, list) and len(rng) == 2):
            raise tab.error("range", f"expected [low, high], got {rng!r}")
        low, high = (tab.value_number("range", v, at=(i,)) for i, v in enumerate(rng))
        if not high > low:
            raise tab.error("range", f"empty range [{low!r}, {high!r}]: high must exceed low")
        if draw == "loguniform" and not low > 0:
            raise tab.error("range", f"a loguniform range must be positive, got [{low!r}, {high!r}]")
        steps = tab.integer("steps", 0, minimum=2) if draw == "grid" else 0
        if draw == "grid" and steps == 0:
            raise tab.error("steps", "is required with draw = 'grid' (at least 2)")
        if draw != "grid" and tab.has("steps"):
            raise tab.error("steps", f"not used with draw = {draw!r}")
        axis = Axis(name, targets, draw, low=low, high=high, steps=steps)
    tab.done()
    if axis.is_seed:
        if len(targets) > 1 or draw != "values":
            raise tab.error("target", "a seed axis has the one target 'seed' and draw = 'values'")
        if not all(v >= 0 and v == int(v) and v < 2**63 for v in axis.values):
            raise tab.error("values", "seeds must be non-negative integers")
    return axis


#: columns every results table has (an axis may not take these names)
_RESERVED_COLUMNS = ("run", "chunk", "seed", "error")


def _windows(tab: Table) -> tuple[Window, ...]:
    out: list[Window] = []
    for w in tab.tables("window"):
        name = w.string("name")
        try:
            check_label(name, "name")
        except DriveObsError as exc:
            raise w.error("name", str(exc).removeprefix("name: ")) from None
        t = w.raw("t")
        if not (isinstance(t, list) and len(t) == 2):
            raise w.error("t", f"expected [t0, t1], got {t!r}")
        t0, t1 = (w.value_number("t", v, at=(i,)) for i, v in enumerate(t))
        if not t1 > t0:
            raise w.error("t", f"empty window [{t0!r}, {t1!r}]")
        out.append(Window(name, t0, t1, w.string("description", "")))
        w.done()
    names = [w.name for w in out]
    dup = [n for n in names if names.count(n) > 1]
    if dup:
        raise tab.error("window", f"window {dup[0]!r} is given twice")
    return tuple(out)


def _metrics(tab: Table | None, study: str) -> MetricsSpec:
    if tab is None:
        return MetricsSpec()
    if study == "closed_loop":
        for key in ("means", "nis", "monitor", "divergence"):
            if tab.has(key):
                raise tab.error(key, "not a metric of a closed-loop study (it keeps lost_control and the errors)")
        errors = tab.strings("errors", ())
        for e in errors:
            if e not in CLOSED_LOOP_ERRORS:
                raise tab.error(
                    "errors", f"{e!r}: a closed-loop study keeps the errors {', '.join(CLOSED_LOOP_ERRORS)}"
                )
    div = tab.table("divergence", None)
    divergence = None
    if div is not None:
        divergence = Divergence(div.string("state"), div.string("window"), div.number("rms_above", positive=True))
        div.done()
    spec = MetricsSpec(
        windows=_windows(tab),
        errors=tab.strings("errors", ()),
        means=tab.strings("means", ()),
        nis=tab.boolean("nis", True),
        monitor=tab.boolean("monitor", False),
        divergence=divergence,
    )
    tab.done()
    return spec


def _analysis(tab: Table | None) -> AnalysisSpec:
    if tab is None:
        return AnalysisSpec()
    plane = tab.strings("plane", ()) or None
    if plane is not None and len(plane) != 2:
        raise tab.error("plane", f"expected two column names [x, y], got {list(plane)!r}")
    spec = AnalysisSpec(
        error=tab.string("error", None),
        plane=(plane[0], plane[1]) if plane else None,
        worst=tab.integer("worst", 20, minimum=1),
    )
    tab.done()
    return spec


def _find_scenario(tab: Table, base: Path) -> Path:
    from ..scenario import find_scenario

    text = tab.string("scenario")
    candidate = base / text
    if text.endswith(".toml") and not Path(text).is_absolute() and candidate.is_file():
        return candidate.resolve()
    try:
        return find_scenario(text).resolve()
    except DriveObsError as exc:
        raise tab.error("scenario", str(exc)) from None


def _text_of(tab: Table, key: str, path: Path, what: str) -> str:
    if not path.is_file():
        raise tab.error(key, f"{path}: no such {what}")
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise tab.error(key, f"{path}: cannot be read ({exc})") from None


def _estimate_files(sw: Table, base: Path) -> tuple[dict[str, Any], dict[str, str]]:
    """``config`` (a ``driveobs estimate`` configuration) and ``model`` or ``model_file`` (the filters' model,
    as ``--machine`` / ``--model-file``) of an ``estimate`` sweep, and the texts that enter its digest."""
    config = (base / sw.string("config")).resolve()
    files: dict[str, Any] = {"config": config, "config_text": _text_of(sw, "config", config, "configuration file")}
    extra = {"config": files["config_text"]}
    if sw.has("model") == sw.has("model_file"):
        raise sw.error("model", "give either model (a library machine) or model_file (a TOML model file)")
    if sw.has("model"):
        files["model"] = sw.string("model")
    else:
        files["model_file"] = (base / sw.string("model_file")).resolve()
        extra["model_file"] = _text_of(sw, "model_file", files["model_file"], "model file")
    return files, extra


def _refused(sw: Table, key: str, default: Any) -> Any:
    """A key of ``[sweep]`` a closed-loop study does not have (its observers are ``observers``)."""
    if sw.has(key):
        raise sw.error(key, "not used by study = 'closed_loop' (its observers are selected with observers)")
    return default


def _check_kinds(src: Path, axes: tuple[Axis, ...], study: str) -> None:
    """The targets a study does not have are refused, naming the axis."""
    for i, a in enumerate(axes):
        for t in a.targets:
            closed = study == "closed_loop"
            if (t.kind in CLOSED_LOOP_KINDS and not closed) or (t.kind in NOT_CLOSED_LOOP_KINDS and closed):
                what = "only a closed-loop study has it" if not closed else "a closed-loop study has no Q or R"
                raise _error(src, f"axis[{i}]", "target", f"{t.text!r}: {what} (study = {study!r})")


def read_sweep(path: str | Path) -> SweepSpec:
    """Read a sweep file and check it on its own (:func:`driveobs.studies.sweep.load.load_sweep` also checks it
    against the scenario's models).

    Raises
    ------
    SweepError
        One line naming the file, the table and the field.
    """
    src = Path(path)
    top = read_toml(src, "sweep file", SweepError, top_title="(top level)")
    src = src.resolve()  # the workers of a cluster may run elsewhere: every path they see is absolute
    text = top.source.text or ""
    sw = top.table("sweep")
    title = sw.string("title", src.stem)
    study = sw.string("study", "scenario", choices=STUDIES)
    scenario = _find_scenario(sw, src.parent)
    try:
        scenario_text = scenario.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise sw.error("scenario", f"{scenario}: cannot be read ({exc})") from None
    files, extra = _estimate_files(sw, src.parent) if study == "estimate" else ({}, {})
    fixed_tab = sw.table("set", None)
    fixed: list[tuple[tuple[str | int, ...], Any]] = []
    if fixed_tab is not None:
        for key, value in fixed_tab.data.items():
            fixed_tab.used.add(key)
            try:
                fixed.append((parse_path(key), value))
            except ValueError as exc:
                raise fixed_tab.error(repr(key), str(exc)) from None
    axes = tuple(_axis(t) for t in top.tables("axis"))
    names = [a.name for a in axes]
    dup = [n for n in names if names.count(n) > 1]
    if dup:
        raise top.error("axis", f"two axes are called {dup[0]!r} (give each a name)")
    if not axes:
        raise top.error("axis", "a sweep needs at least one [[axis]]")
    _check_kinds(src, axes, study)
    sampled = any(a.sampled for a in axes)
    runs = sw.integer("runs", 0 if not sampled else REQUIRED, minimum=1 if sampled else 0)
    if runs and not sampled:
        raise sw.error("runs", "only random and Latin-hypercube axes are drawn 'runs' times; no axis is")
    spec = SweepSpec(
        source=src,
        digest=hashlib.sha256("\0".join([text, scenario_text, *extra.values()]).encode()).hexdigest(),
        title=title,
        study=study,
        scenario=scenario,
        scenario_text=scenario_text,
        tuning=sw.string("tuning", None) if study != "closed_loop" else _refused(sw, "tuning", None),
        ekfs=sw.strings("ekfs", ()) if study != "closed_loop" else _refused(sw, "ekfs", ()),
        observers=sw.strings("observers", ()) if study == "closed_loop" else (),
        fixed=tuple(fixed),
        runs=max(1, runs),
        seed=sw.integer("seed", 0),
        chunk=sw.integer("chunk", 25, minimum=1),
        axes=axes,
        metrics=_metrics(top.table("metrics", None), study),
        analysis=_analysis(top.table("analysis", None)),
        **files,
    )
    sw.done()
    top.done()
    return spec
