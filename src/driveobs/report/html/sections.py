"""The HTML section of each kind of run: ``paper``, ``map``, and runs with a ``summary.json``."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .collect import Run
from .figures import Band, map_figures, read_column, read_columns, signals_figure
from .formula import equation_latex
from .page import Cell, esc, json_text, plot, png, table, tex
from .provenance import provenance

#: at most this many numbers of a summary.json in its table
MAX_SUMMARY_ROWS = 3000


class Ids:
    """Unique element ids of the figures of one report."""

    def __init__(self) -> None:
        self.count = 0

    def __call__(self) -> str:
        self.count += 1
        return f"plot-{self.count}"


# ------------------------------------------------------------------------------------------------- paper
def _status_class(status: str) -> str:
    if status == "matched":
        return ""
    return "status-misprint" if "misprint" in status else "status-mismatch"


def _paper_result(r: Mapping[str, Any]) -> str:
    status = str(r.get("status", ""))
    out = [
        f'<h4 id="{esc("eq-" + str(r.get("key", "")))}">{esc(r.get("section", ""))} {esc(r.get("title", ""))}</h4>',
        f"<p>Paper: eq. <code>{esc(r.get('equation', ''))}</code>. Status: "
        f'<strong class="{_status_class(status)}">{esc(status)}</strong>.</p>',
    ]
    if isinstance(r.get("latex"), str):
        out.append(f'<div class="formula">Derived: {tex(r["latex"], display=True)}</div>')
    else:
        out.append(
            f'<p class="missing-note">Derived: no LaTeX recorded; as written:</p><pre>{esc(r.get("derived"))}</pre>'
        )
    if not r.get("matched", False):
        if isinstance(r.get("paper_latex"), str):
            out.append(f'<div class="formula">As printed: {tex(r["paper_latex"], display=True)}</div>')
        else:
            out.append(
                '<p class="missing-note">As printed (this analysis.json has no LaTeX of the printed form; shown as '
                f"written):</p><pre>{esc(r.get('paper', ''))}</pre>"
            )
        if r.get("mismatched_entries"):
            entries = ", ".join(f"({', '.join(map(str, e))})" for e in r["mismatched_entries"])
            out.append(f"<p>Differing entries (row, column): {esc(entries)}</p>")
    if r.get("note"):
        out.append(f'<p class="note">Note: {esc(r["note"])}</p>')
    return "".join(out)


def paper_section(run: Run, root: Path, ids: Ids) -> str:
    """``driveobs paper``: the counts, the match/misprint table, every formula rendered, the generic ranks."""
    data = run.data
    results = [r for r in data.get("results", []) if isinstance(r, Mapping)]
    counts = data.get("counts", {})
    out = [f"<p>{esc(data.get('summary', ''))}</p>", provenance(run, root)]
    if isinstance(counts, Mapping):
        out.append(table(["count", "value"], [(str(k), v) for k, v in counts.items()], caption="Counts"))
    rows: list[list[Cell]] = []
    for r in results:
        rows.append(
            [
                str(r.get("section", "")),
                str(r.get("equation", "")),
                str(r.get("title", "")),
                str(r.get("kind", "")),
                str(r.get("status", "")),
                r.get("symbolic"),
                r.get("numeric"),
                r.get("seconds"),
                r.get("compare_seconds"),
            ]
        )
    out.append(
        table(
            [
                "section",
                "equation",
                "result",
                "kind",
                "status",
                "symbolic",
                "numeric",
                "derivation (s)",
                "comparison (s)",
            ],
            rows,
            caption="Every result against the print (click a header to sort)",
        )
    )
    out.append("<h3>The formulas</h3>")
    out += [_paper_result(r) for r in results]
    ranks = [r for r in data.get("generic_ranks", []) if isinstance(r, Mapping)]
    if ranks:
        keys = list(dict.fromkeys(k for r in ranks for k in r))
        out.append(table(keys, [[_cell(r.get(k)) for k in keys] for r in ranks], caption="Full-order generic ranks"))
    return "".join(out)


def _cell(value: Any) -> Cell:
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return str(value)


# --------------------------------------------------------------------------------------------------- map
def map_section(run: Run, root: Path, ids: Ids) -> str:
    """``driveobs map``: the heatmaps of every measure with hover values, the unobservability line."""
    data = run.data
    info = data.get("info", {}) if isinstance(data.get("info"), Mapping) else {}
    out = [
        f"<p>Map <code>{esc(data.get('kind', ''))}</code> of <code>{esc(data.get('model', ''))}</code>, "
        f"{esc(data.get('points', ''))} points.</p>",
        provenance(run, root),
    ]
    line = info.get("unobservability_line")
    line_label = "unobservability line"
    if isinstance(line, Mapping) and isinstance(line.get("equation"), str):
        shown = equation_latex(line["equation"])
        formula = tex(shown, display=True) if shown else f"<code>{esc(line['equation'])}</code>"
        out.append(f"<p>Unobservability line (slope {esc(line.get('slope'))} {esc(line.get('unit', ''))}):</p>")
        out.append(f'<div class="formula">{formula}</div>')
    parquet = run.folder / "map.parquet"
    if parquet.is_file():
        names = read_columns(parquet)
        import pyarrow.parquet as pq

        tbl = pq.read_table(parquet)
        columns = {n: np.asarray(tbl.column(n).to_numpy(zero_copy_only=False)) for n in names}
        axes = [a for a in data.get("axes", []) if isinstance(a, Mapping)]
        measures = [str(m) for m in data.get("measures", [])]
        units = data.get("units", {}) if isinstance(data.get("units"), Mapping) else {}
        for measure, fig in map_figures(columns, axes, measures, units, line_label, source=parquet):
            out.append(f"<h4>{esc(measure)}</h4>{plot(fig, ids())}")
    else:
        out.append('<p class="missing-note">map.parquet is missing: no interactive map.</p>')
    ranges = data.get("ranges")
    if isinstance(ranges, Mapping):
        rows = [(str(k), *[*v, None, None][:2]) for k, v in ranges.items() if isinstance(v, list)]
        out.append(table(["measure", "min", "max"], rows, caption="Ranges"))
    out += _pngs(run.folder, {})
    shown_info = {k: v for k, v in info.items() if k != "parameters"}
    out.append(f"<details><summary>map.json: info</summary>{json_text(shown_info)}</details>")
    return "".join(out)


# ---------------------------------------------------------------------------------------------- summary
def _span_list(value: Any) -> list[tuple[float, float]]:
    out = []
    if isinstance(value, list):
        for item in value:
            if isinstance(item, list) and len(item) == 2 and all(isinstance(v, (int, float)) for v in item):
                out.append((float(item[0]), float(item[1])))
    return out


def windows(data: Mapping[str, Any]) -> list[tuple[str, float, float, str]]:
    """The study's named time windows: ``windows`` (reproduce), ``window`` and ``zoom`` (estimate)."""
    out = []
    named = data.get("windows")
    if isinstance(named, Mapping):
        for name, w in named.items():
            if isinstance(w, Mapping) and _span_list([w.get("t")]):
                ((t0, t1),) = _span_list([w.get("t")])
                out.append((str(name), t0, t1, str(w.get("description", ""))))
    for key, text in (("window", "study window"), ("zoom", "zoom window")):
        spans = _span_list([data.get(key)])
        if spans:
            out.append((key, spans[0][0], spans[0][1], text))
    return out


def monitor_spans(data: Mapping[str, Any]) -> list[tuple[str, float, float]]:
    """The monitor's "observability not guaranteed" spans per source (true signals, measured, each filter)."""
    out = []
    flags = data.get("observability_flag")
    if isinstance(flags, Mapping):
        for source, flag in flags.items():
            if isinstance(flag, Mapping):
                out += [(str(source), t0, t1) for t0, t1 in _span_list(flag.get("spans"))]
    return out


def numbers(data: Any, path: str = "") -> Iterator[tuple[str, float]]:
    """Every number of a JSON value with its path (``windows.start.errors.ekf.theta.rms``); long numeric
    lists (samples rather than results) are left out."""
    if isinstance(data, Mapping):
        for k, v in data.items():
            yield from numbers(v, f"{path}.{k}" if path else str(k))
    elif isinstance(data, list):
        if len(data) <= 16:
            for i, v in enumerate(data):
                yield from numbers(v, f"{path}[{i}]")
    elif isinstance(data, (int, float)) and not isinstance(data, bool):
        yield path, float(data)


def record_tables(data: Mapping[str, Any]) -> list[str]:
    """Every top-level list of flat records of a summary (e.g. a sweep's ``worst`` runs) as a sortable table."""
    out = []
    for key, value in data.items():
        if not (isinstance(value, list) and value and len(value) <= MAX_SUMMARY_ROWS):
            continue
        if not all(
            isinstance(r, Mapping) and all(v is None or isinstance(v, (str, int, float, bool)) for v in r.values())
            for r in value
        ):
            continue
        keys = list(dict.fromkeys(k for r in value for k in r))
        out.append(table(keys, [[r.get(k) for k in keys] for r in value], caption=f"{key} (click a header to sort)"))
    return out


def _pngs(folder: Path, captions: Mapping[str, Any]) -> list[str]:
    out = []
    files = sorted(
        p for p in [*folder.glob("*.png"), *folder.glob("figures/*.png")] if p.is_file() and not p.is_symlink()
    )
    for p in files:
        cap = captions.get(p.stem)
        text = p.stem
        if isinstance(cap, Mapping):
            text = " - ".join(str(cap[k]) for k in ("title", "paper") if cap.get(k))
        out.append(
            f"<figure>{png(p.read_bytes(), text)}<figcaption>{esc(text)} "
            f"(<code>{esc(p.relative_to(folder).as_posix())}</code>)</figcaption></figure>"
        )
    return out


def _estimates(folder: Path, name: str) -> dict[str, Path]:
    return {
        p.parent.name: p
        for p in sorted(folder.glob(f"*/{name}"))
        if p.is_file() and not p.is_symlink() and not p.parent.is_symlink()
    }


def run_section(run: Run, root: Path, ids: Ids) -> str:
    """A run with a ``summary.json``: provenance, warnings, windows, the monitor's spans, the signals and
    the estimates (interactive), the run's own figures, every number of the summary (sortable)."""
    data = run.data
    out = []
    for key in ("description", "paper"):
        if isinstance(data.get(key), str):
            out.append(f"<p>{esc(data[key])}</p>")
    out.append(provenance(run, root))
    for key in ("warnings", "notes"):
        items = data.get(key)
        if isinstance(items, list) and items:
            out.append(f"<h4>{esc(key)}</h4><ul>" + "".join(f"<li>{esc(i)}</li>" for i in items) + "</ul>")
    win = windows(data)
    if win:
        out.append(table(["window", "t0 (s)", "t1 (s)", "description"], win, caption="Windows"))
    spans = monitor_spans(data)
    if spans:
        rows = [(s, a, b, b - a) for s, a, b in spans]
        out.append(
            table(
                ["from", "t0 (s)", "t1 (s)", "duration (s)"],
                rows,
                caption='Monitor: "observability not guaranteed" spans',
            )
        )
    elif "observability_flag" in data:
        out.append("<p>Monitor: no span where observability is not guaranteed.</p>")
    units = data.get("units", {}) if isinstance(data.get("units"), Mapping) else {}
    first = spans[0][0] if spans else None
    bands = [Band(a, b, n, "window") for n, a, b, _ in win] + [
        Band(a, b, s, "monitor") for s, a, b in spans if s == first
    ]
    shaded = f' (red: the monitor\'s spans from "{esc(first)}")' if first else ""
    for name, title in (("recording.parquet", "Signals and estimates"), ("indicators.parquet", "Indicators")):
        path = run.folder / name
        others = _estimates(run.folder, name.replace("recording", "estimates"))
        base = "recording" if name == "recording.parquet" else "true or measured signals"
        if not (path.is_file() and not path.is_symlink()) and name == "indicators.parquet" and others:
            base, path = next(iter(others.items()))  # no indicators of the recording: the first filter's
            others.pop(base)
        if path.is_file() and not path.is_symlink():
            fig = signals_figure(path, others, bands, units, base_label=base)
            out.append(f"<h4>{esc(title)}{shaded}</h4>{plot(fig, ids())}")
    out += record_tables(data)
    captions = data.get("figures", {}) if isinstance(data.get("figures"), Mapping) else {}
    out += _pngs(run.folder, captions)
    leaves = list(numbers(data))
    shown = leaves[:MAX_SUMMARY_ROWS]
    more = f" (the first {MAX_SUMMARY_ROWS} of {len(leaves)})" if len(leaves) > MAX_SUMMARY_ROWS else ""
    out.append(
        f"<details><summary>Every number of summary.json{more}</summary>"
        + table(["field", "value"], shown)
        + "</details>"
    )
    return "".join(out)


__all__ = ["Ids", "map_section", "monitor_spans", "numbers", "paper_section", "read_column", "run_section", "windows"]
