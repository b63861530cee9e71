"""The provenance of a run, from what the run wrote: version, command, model and parameters, configuration,
recording, wall time. A field the run did not record is shown as not recorded, never guessed."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from ...io.read import file_sha256 as sha256
from .collect import Run, read_json
from .page import esc, number, table

NOT_RECORDED = "not recorded by the run"


def _text(value: object) -> str:
    if isinstance(value, float):
        return number(value)
    if isinstance(value, Mapping):
        return ", ".join(f"{k}: {_text(v)}" for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return ", ".join(_text(v) for v in value)
    return str(value)


def parameter_rows(data: Any, owner: str = "") -> Iterator[tuple[str, str, float | None, str, str]]:
    """Every parameter record (a mapping with ``name`` and ``value``) under ``data``, with the model it
    belongs to where the run says so: ``(model, name, value, unit, source)``."""
    if isinstance(data, Mapping):
        if "name" in data and "value" in data and not isinstance(data["value"], (Mapping, list)):
            value = data["value"]
            shown = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None
            source = str(data.get("source", ""))
            if data.get("file"):
                source += f" ({data['file']})"
            yield owner, str(data["name"]), shown, str(data.get("unit", "")), source
            return
        inner = str(data["model"]) if isinstance(data.get("model"), str) else owner
        for key, value in data.items():
            if key != "model":
                yield from parameter_rows(value, inner)
    elif isinstance(data, list):
        for item in data:
            yield from parameter_rows(item, owner)


def _model(data: Mapping[str, Any]) -> str:
    model = data.get("model")
    if isinstance(model, Mapping) and "name" in model:
        return str(model["name"])
    if isinstance(model, str):
        return model
    names = []
    for key in ("plant", "ekf"):
        part = data.get(key)
        if isinstance(part, Mapping):
            if isinstance(part.get("model"), str):
                names.append(f"{key}: {part['model']}")
            else:
                names += [
                    f"{key} {k}: {v['model']}" for k, v in part.items() if isinstance(v, Mapping) and "model" in v
                ]
    return "; ".join(names) if names else NOT_RECORDED


def _wall(data: Mapping[str, Any]) -> str:
    for key in ("total_wall_s", "total_seconds"):
        if isinstance(data.get(key), (int, float)):
            return f"{number(float(data[key]))} s"
    timings = data.get("timings_s")
    if isinstance(timings, Mapping) and isinstance(timings.get("total"), (int, float)):
        return f"{number(float(timings['total']))} s"
    info = data.get("info")
    if isinstance(info, Mapping) and isinstance(info.get("seconds"), (int, float)):
        return f"{number(float(info['seconds']))} s (the map's computation)"
    return NOT_RECORDED


def _recording(run: Run) -> list[tuple[str, str]]:
    rec = run.data.get("recording")
    rows: list[tuple[str, str]] = []
    if isinstance(rec, Mapping):
        for key in ("path", "format", "mapping", "samples", "Ts", "time_source"):
            if key in rec:
                rows.append((f"recording {key}", _text(rec[key])))
        rows.append(("recording checksum", str(rec.get("sha256", NOT_RECORDED))))
    copy = run.folder / "recording.parquet"
    if copy.is_file() and not copy.is_symlink():
        rows.append(("recording.parquet of this folder", f"sha256 {sha256(copy)} (computed by the report)"))
    return rows


def _version(run: Run) -> str:
    """The driveobs version the run recorded: in its own JSON, else in another JSON file of its folder (a
    sweep keeps it in ``sweep.json``), named."""
    for key in ("driveobs_version", "driveobs"):
        if isinstance(run.data.get(key), str):
            return str(run.data[key])
    for other in sorted(run.folder.glob("*.json")):
        if other == run.source or other.is_symlink() or not other.is_file():
            continue
        meta = read_json(other)
        for key in ("driveobs_version", "driveobs"):
            if isinstance(meta, Mapping) and isinstance(meta.get(key), str):
                return f"{meta[key]} (from {other.name})"
    return NOT_RECORDED


def provenance(run: Run, root: Path) -> str:
    """The provenance table of a run, and its parameters' table where it recorded them."""
    data = run.data
    version = _version(run)
    rows: list[tuple[str, str]] = [
        ("folder", run.label(root)),
        ("written by", str(data.get("command", data.get("scenario", run.kind)))),
        ("driveobs version", str(version)),
        ("model", _model(data)),
    ]
    for key, label in (
        ("config", "configuration"),
        ("source", "scenario file"),
        ("sweep_file", "sweep file"),
        ("paper", "paper"),
    ):
        if isinstance(data.get(key), str):
            rows.append((label, str(data[key])))
    if run.kind == "run" and not any(k in data for k in ("config", "scenario", "sweep_file")):
        rows.append(("configuration", NOT_RECORDED))
    rows += _recording(run)
    rows.append(("wall time", _wall(data)))
    out = table(["field", "value"], rows, caption="Provenance")
    params = list(parameter_rows(data.get("parameters", {})))
    info = data.get("info")
    if not params and isinstance(info, Mapping):
        params = list(parameter_rows(info.get("parameters", {})))
    if params:
        out += table(["model", "parameter", "value", "unit", "source"], params, caption="Parameters")
    else:
        out += f'<p class="missing-note">Parameters: {esc(NOT_RECORDED)}.</p>'
    return out
