"""HTML pieces of a report: escaped text, sortable tables, formulas, embedded images and Plotly figures.

Every text that comes from a run's files is escaped here (:func:`esc`); nothing from a file becomes markup.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Iterable, Sequence
from typing import Any

from .assets import katex_css, katex_js, plotly_js

Cell = str | int | float | bool | None


def esc(value: object) -> str:
    """``value`` as HTML text."""
    return html.escape(str(value), quote=True)


def number(value: float) -> str:
    """A number as shown in a table: 6 significant digits; non-finite values by name."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int):
        return str(value)
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:.6g}"


def cell(value: Cell) -> str:
    """A table cell: numbers carry their exact value in ``data-v`` so that sorting is numeric."""
    if value is None:
        return '<td class="missing">-</td>'
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return f'<td class="num" data-v="{float(value)!r}">{esc(number(value))}</td>'
    return f"<td>{esc(number(value) if isinstance(value, bool) else value)}</td>"


def table(headers: Sequence[str], rows: Iterable[Sequence[Cell]], *, caption: str = "") -> str:
    """A table whose columns sort on a click on their header (numerically where the cells are numbers)."""
    head = "".join(f'<th scope="col" title="sort">{esc(h)}</th>' for h in headers)
    body = "".join("<tr>" + "".join(cell(c) for c in row) + "</tr>" for row in rows)
    cap = f"<caption>{esc(caption)}</caption>" if caption else ""
    return f'<table class="sortable">{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def tex(source: str, *, display: bool = False) -> str:
    """A formula: the LaTeX source in an element that KaTeX replaces by its rendering when the page opens."""
    kind = "div" if display else "span"
    return f'<{kind} class="tex" data-display="{int(display)}">{esc(source)}</{kind}>'


def png(data: bytes, alt: str) -> str:
    """An embedded PNG image."""
    b64 = base64.b64encode(data).decode("ascii")
    return f'<img class="figure" alt="{esc(alt)}" src="data:image/png;base64,{b64}">'


def plot(figure: Any, fid: str) -> str:
    """A Plotly figure: its JSON (numpy arrays as typed binary arrays) and the element it is drawn into."""
    text = figure.to_json(validate=False, engine="json")
    text = text.replace("</", "<\\/")  # JSON inside <script>: never closes the element
    return (
        f'<div class="plot" id="{esc(fid)}"></div>'
        f'<script type="application/json" class="plot-data" data-target="{esc(fid)}">{text}</script>'
    )


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:0 auto;max-width:1200px;padding:1em 2em;
color:#222;line-height:1.45}
h1{font-size:1.6em}h2{border-bottom:2px solid #ccd;padding-bottom:.2em;margin-top:2em}h3{margin-top:1.5em}
nav ul{columns:2}code,pre{font-family:ui-monospace,monospace;font-size:.92em}pre{white-space:pre-wrap;
background:#f6f6f8;padding:.5em;overflow-x:auto}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}caption{text-align:left;font-weight:600;padding:.2em 0}
th,td{border:1px solid #ccd;padding:.2em .5em;vertical-align:top}th{background:#eef;cursor:pointer;
user-select:none}th.asc::after{content:" \\25B2"}th.desc::after{content:" \\25BC"}td.num{text-align:right;
font-variant-numeric:tabular-nums}td.missing{color:#999}.status-misprint{color:#a40}.status-mismatch{color:#c00;
font-weight:700}.tex-error{color:#c00}img.figure{max-width:100%;border:1px solid #eee;display:block;margin:.5em 0}
.plot{width:100%;min-height:300px;margin:.5em 0}.note{color:#555;font-size:.92em}.missing-note{color:#a40}
div.tex{overflow-x:auto;overflow-y:hidden;padding:.3em 0}.formula{margin:.4em 0 1em 1em}
"""

_SCRIPT = """
(function(){
  function renderMath(){
    document.querySelectorAll('.tex').forEach(function(el){
      var src = el.textContent;
      try {
        katex.render(src, el, {displayMode: el.dataset.display === '1', throwOnError: true, strict: 'ignore'});
      } catch (err) {
        el.classList.add('tex-error');
        console.error('formula not rendered: ' + err.message);
      }
    });
  }
  function drawPlots(){
    document.querySelectorAll('script.plot-data').forEach(function(s){
      var fig = JSON.parse(s.textContent);
      Plotly.newPlot(document.getElementById(s.dataset.target), fig.data, fig.layout,
                     {responsive: true, displaylogo: false});
    });
  }
  function sortable(){
    document.querySelectorAll('table.sortable').forEach(function(t){
      t.querySelectorAll('th').forEach(function(th, col){
        th.addEventListener('click', function(){
          var asc = !th.classList.contains('asc');
          t.querySelectorAll('th').forEach(function(h){h.classList.remove('asc','desc');});
          th.classList.add(asc ? 'asc' : 'desc');
          var body = t.tBodies[0], rows = Array.prototype.slice.call(body.rows);
          function key(r){var c = r.cells[col]; if (!c) return ''; var v = c.dataset.v;
                          return v === undefined ? c.textContent : parseFloat(v);}
          rows.sort(function(a, b){
            var x = key(a), y = key(b), d;
            if (typeof x === 'number' && typeof y === 'number') d = x - y;
            else d = String(x).localeCompare(String(y), undefined, {numeric: true});
            return asc ? d : -d;
          });
          rows.forEach(function(r){body.appendChild(r);});
        });
      });
    });
  }
  renderMath(); sortable(); drawPlots();
})();
"""


def document(title: str, body: str, *, with_plotly: bool) -> str:
    """The whole page: KaTeX (and plotly.js if a figure needs it) inlined once, then ``body``."""
    scripts = f"<script>{katex_js()}</script>"
    if with_plotly:
        scripts += f"<script>{plotly_js()}</script>"
    return (
        "<!DOCTYPE html>\n"
        f'<html lang="en"><head><meta charset="utf-8"><title>{esc(title)}</title>'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<style>{katex_css()}</style><style>{_CSS}</style></head>"
        f"<body>{body}{scripts}<script>{_SCRIPT}</script></body></html>\n"
    )


def json_text(value: Any) -> str:
    """A JSON value as compact preformatted text (for fields shown as they were written)."""
    return f"<pre>{esc(json.dumps(value, indent=1, ensure_ascii=False))}</pre>"
