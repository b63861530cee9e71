"""One self-contained HTML file from an output folder (:func:`build_report`, :func:`write_report`)."""

from __future__ import annotations

import os
import time
from pathlib import Path

from ...atomic import write_text
from ...version import __version__
from .assets import KATEX_VERSION, plotly_version
from .collect import Run, collect
from .page import document, esc
from .sections import Ids, map_section, paper_section, run_section

#: the size a report is built to stay under (the README states it): plotly.js (~4.8 MB) and KaTeX (~0.6 MB)
#: once, and every trace decimated to at most 2 x 2000 points, whatever the length of the recording
SIZE_LIMIT_BYTES = 20 * 2**20


def _title(run: Run, root: Path) -> str:
    data = run.data
    what = {"paper": "driveobs paper: the analytic results (sections 2-4)", "map": "driveobs map"}.get(run.kind)
    if what is None:
        what = str(data.get("title") or data.get("scenario") or f"driveobs {data.get('command', 'run')}")
    return f"{run.label(root)}: {what}"


def build_report(folder: str | os.PathLike[str]) -> str:
    """The HTML text of the report of ``folder`` (every run found below it, :func:`collect`).

    Raises
    ------
    ReportError
        If the folder holds no run, or a file of a run cannot be read.
    """
    root = Path(folder)
    t0 = time.perf_counter()
    runs, skipped = collect(root)
    ids = Ids()
    sections: list[str] = []
    toc: list[str] = []
    for k, run in enumerate(runs, start=1):
        sid = f"run-{k}"
        title = _title(run, root)
        render = {"paper": paper_section, "map": map_section}.get(run.kind, run_section)
        sections.append(f'<section id="{sid}"><h2>{esc(title)}</h2>{render(run, root, ids)}</section>')
        toc.append(f'<li><a href="#{sid}">{esc(title)}</a></li>')
    note = f"<p class='missing-note'>{skipped} further runs are not shown (limit {len(runs)}).</p>" if skipped else ""
    head = (
        f"<h1>driveobs report: {esc(root.resolve().name or root)}</h1>"
        f"<p class='note'>Made by driveobs {esc(__version__)} from <code>{esc(root)}</code> in "
        f"{time.perf_counter() - t0:.1f} s; formulas by KaTeX {KATEX_VERSION}, interactive figures by Plotly "
        f"{esc(plotly_version())} (inlined: the file opens offline). Long signals are decimated to the minimum "
        "and maximum of each of 2000 buckets: every extreme is shown.</p>"
        f"<nav><ul>{''.join(toc)}</ul></nav>{note}"
    )
    return document(f"driveobs report: {root}", head + "".join(sections), with_plotly=ids.count > 0)


def write_report(folder: str | os.PathLike[str], out: str | os.PathLike[str]) -> Path:
    """Write the report of ``folder`` to ``out``, atomically (nothing is half-written)."""
    text = build_report(folder)
    return write_text(Path(out), text)
