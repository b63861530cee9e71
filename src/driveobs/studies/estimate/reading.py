"""Reading a configuration of ``driveobs estimate`` from its TOML tables (:mod:`driveobs.tomltable`): every key
is checked where it is read (type, sign, square matrices, unknown keys; a TOML date-time is refused), and every
error names the file, the table, the key and its line."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from ...errors import DriveObsError, EstimateError
from ...names import check_identifier, check_label, check_text
from ...tomltable import Table, type_name
from .specs import AnalysisSpec, FilterSpec, MatrixValue

__all__ = ["parse_config"]

_TOP_KEYS = ("analysis", "monitor", "filter", "paper")
_FILTER_KEYS = ("label", "outputs", "Ts", "q_kind", "method", "Q", "R", "P0", "x0", "x0_offset", "note")
_ANALYSIS_KEYS = (
    "machine",
    "window",
    "zoom",
    "reference",
    "settle",
    "start",
    "core_level",
    "core_smoothing",
    "core_min_duration",
    "description",
)
_MONITOR_NUMBERS = (
    "omega_c",
    "zeta",
    "threshold",
    "release",
    "tau",
    "injection_frequency",
    "window",
    "window_threshold",
    "window_release",
)
_NO_TABLE: Any = None


def _only(tab: Table, allowed: Sequence[str], title: str | None = None) -> None:
    """Refuse a key that is not ``allowed``, before anything of the table is read."""
    for key in tab:
        if key not in allowed:
            raise tab.source.error(
                tab.path, key, f"unknown key (allowed: {', '.join(allowed)})", title=title or tab.title
            )


def parse_config(top: Table) -> tuple[AnalysisSpec, tuple[FilterSpec, ...], dict[str, Any], str | None]:
    """The parts of the configuration of the document ``top`` (see :mod:`driveobs.studies.estimate`): the
    analysis, the filters, the ``[paper]`` table and the machine the file is written for."""
    source = top.source.name
    _only(top, _TOP_KEYS)
    an = _table(top, "analysis")
    analysis = _analysis(an, _monitor(_table(top, "monitor")))
    data = top.raw("filter", None)
    if not isinstance(data, list) or not data:
        raise EstimateError(f"{source}: no [[filter]] table: describe at least one EKF")
    filters: list[FilterSpec] = []
    for k, f in enumerate(data):
        filters.append(_filter(top, k, f, filters))
    if analysis.reference is not None and analysis.reference not in [f.label for f in filters]:
        raise an.error(
            "reference",
            f"no filter labelled {analysis.reference!r} (filters: {', '.join(f.label for f in filters)})",
        )
    paper = top.table("paper", _NO_TABLE)
    machine = an.data.get("machine")
    return (
        analysis,
        tuple(filters),
        _plain(paper, (), paper.data) if paper is not None else {},
        machine if isinstance(machine, str) else None,
    )


def _table(top: Table, key: str) -> Table:
    """The table ``[key]`` (an empty one when absent)."""
    tab = top.table(key, _NO_TABLE)
    return Table({}, top.source, (key,)) if tab is None else tab


def _monitor(mon: Table) -> dict[str, Any]:
    """The ``[monitor]`` table: keyword arguments of :class:`driveobs.monitor.MonitorConfig`."""
    _only(mon, ("derivatives", *_MONITOR_NUMBERS))
    out: dict[str, Any] = {}
    for key in mon:
        if key == "derivatives":
            out[key] = _choice(mon, key, ("filter", "model"), "filter")
        else:
            out[key] = mon.number(key, positive=True)
    return out


def _analysis(an: Table, monitor: dict[str, Any]) -> AnalysisSpec:
    """The ``[analysis]`` table (with the ``[monitor]`` keywords)."""
    _only(an, _ANALYSIS_KEYS)
    an.string("machine", None)
    an.string("description", None)
    return AnalysisSpec(
        window=_span(an, "window"),
        zoom=_span(an, "zoom"),
        reference=an.string("reference", None),
        settle=an.number("settle", 0.5, nonnegative=True),
        core_level=an.number("core_level", 1.0, positive=True),
        core_smoothing=an.number("core_smoothing", 0.01, positive=True),
        core_min_duration=an.number("core_min_duration", 0.1, positive=True),
        monitor=monitor,
        start=an.number("start", None),
    )


def _span(tab: Table, key: str) -> tuple[float, float] | None:
    """``[t0, t1]`` in s with ``t1 > t0``, or ``None`` when absent."""
    v = tab.raw(key, None)
    if v is None:
        return None
    if not (isinstance(v, list) and len(v) == 2):
        raise tab.error(key, f"expected [t0, t1] in s, got {tab.source.describe(v)}")
    a, b = (tab.value_number(key, x, at=(i,)) for i, x in enumerate(v))
    if b <= a:
        raise tab.error(key, f"the end {b!r} s is not after the start {a!r} s")
    return a, b


def _choice(tab: Table, key: str, choices: Sequence[str], default: str) -> str:
    """A string that is one of ``choices`` (``default`` when absent)."""
    v = tab.string(key, default)
    if v not in choices:
        raise tab.error(key, f"one of {', '.join(repr(c) for c in choices)}, got {tab.source.describe(v)}")
    return v


def _filter(top: Table, k: int, data: Any, previous: Sequence[FilterSpec]) -> FilterSpec:
    """The ``k``-th ``[[filter]]`` table (its label not one of ``previous``'s)."""
    path = ("filter", k)
    if not isinstance(data, dict):
        raise top.source.error(path, None, "must be a table", title=f"[[filter]] #{k + 1}")
    f = Table(data, top.source, path, title=f"[[filter]] #{k + 1}")
    _only(f, _FILTER_KEYS, title=f"[[[filter]] #{k + 1}]")
    if not f.has("label"):
        raise f.error("label", "missing (it names the results folder DIR/<label>)")
    label = str(f.checked("label", f.raw("label"), check_label, "label"))
    f = Table(data, top.source, path, title=f"[[filter]] {label!r}")
    if any(x.label.lower() == label.lower() for x in previous):
        raise f.error(None, "two filters have this label")
    for key in ("Ts", "Q", "R", "P0", "x0"):
        if not f.has(key):
            raise f.error(key, "missing")
    outputs = _outputs(f)
    x0 = _x0(f)
    offset = tuple((n, float(v)) for n, v in _state_table(f, "x0_offset", measured=False))
    q_kind = _choice(f, "q_kind", ("discrete", "continuous"), "discrete")
    method = _choice(f, "method", ("euler", "rk4"), "euler")
    return FilterSpec(
        label=label,
        outputs=outputs,
        Ts=f.number("Ts", positive=True),
        q_kind="continuous" if q_kind == "continuous" else "discrete",
        method="rk4" if method == "rk4" else "euler",
        Q=_matrix(f, "Q"),
        R=_matrix(f, "R"),
        P0=_matrix(f, "P0"),
        x0=x0,
        note=f.string("note", ""),
        x0_offset=offset,
    )


def _matrix(f: Table, key: str) -> MatrixValue:
    """A diagonal (a list of numbers) or a square matrix (a list of rows), as written."""
    return f.diagonal_or_matrix(key)


def _outputs(f: Table) -> tuple[str, ...] | None:
    """A filter's ``outputs``: distinct identifiers, or ``None`` (the model's outputs)."""
    outputs = f.raw("outputs", None)
    if outputs is None:
        return None
    if not isinstance(outputs, list) or not outputs:
        raise f.error("outputs", f"expected a list of output names, got {f.source.describe(outputs)}")
    for o in outputs:
        f.checked("outputs", o, check_identifier, "output")
    if len(set(outputs)) != len(outputs):
        raise f.error("outputs", "an output is listed twice")
    return tuple(outputs)


def _x0(f: Table) -> tuple[tuple[str, float | str], ...]:
    """A filter's ``x0``: a list in state order (keys ``#j``) or a table ``state = value | "measured"``."""
    x0 = f.raw("x0")
    if isinstance(x0, list):
        return tuple((f"#{j}", f.value_number("x0", v, at=(j,))) for j, v in enumerate(x0))
    if isinstance(x0, dict):
        return tuple(_state_table(f, "x0", measured=True))
    raise f.error("x0", "expected a list (state order) or a table state = value")


def _state_table(f: Table, key: str, *, measured: bool) -> list[tuple[str, float | str]]:
    """``{state = value}`` (with ``measured``, a value may be ``"measured"``); names are identifiers."""
    value = f.raw(key, {})
    if not isinstance(value, dict):
        raise f.error(key, f"expected a table state = value, got {type_name(value)}")
    items: list[tuple[str, float | str]] = []
    for name, v in value.items():
        f.checked(key, name, check_identifier, "state")

        def error(message: str, name: str = name) -> DriveObsError:
            return f.source.error((*f.path, key, name), None, message, title=f"{f.title} {key}.{name}")

        if measured and v == "measured":
            items.append((name, "measured"))
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            alt = ' or "measured"' if measured else ""
            raise error(f"expected a number{alt}, got {f.source.describe(v)}")
        else:
            items.append((name, _finite(v, error)))
    return items


def _finite(v: int | float, error: Callable[[str], DriveObsError]) -> float:
    """A TOML number as a finite float."""
    try:
        x = float(v)
    except OverflowError:  # an integer of hundreds of digits
        raise error("the integer is too large (more than 1e308)") from None
    if not math.isfinite(x):
        raise error(f"expected a finite number, got {v!r}")
    return x


def _plain(tab: Table, at: tuple[str | int, ...], value: Any, depth: int = 0) -> Any:
    """``value`` if it holds only strings, numbers, booleans, arrays and tables (a TOML date-time cannot go
    into ``summary.json``): the free ``[paper]`` table is copied into the summary."""
    where = "[paper]" + "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in at)

    def error(message: str) -> DriveObsError:
        return tab.source.error(("paper", *at), None, message, title=where)

    def text(v: str, what: str) -> str:
        try:
            return check_text(v, what)
        except DriveObsError as exc:
            raise error(str(exc).removeprefix(f"{what}: ")) from None

    if depth > 8:
        raise error("nested too deeply")
    if isinstance(value, dict):
        return {text(k, "key"): _plain(tab, (*at, k), v, depth + 1) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(tab, (*at, i), v, depth + 1) for i, v in enumerate(value)]
    if isinstance(value, str):
        return text(value, "text")
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)):
        return _finite(value, error)
    raise error(f"{type_name(value)} is not allowed here (strings, numbers, booleans, arrays and tables only)")
