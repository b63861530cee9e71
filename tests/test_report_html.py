"""``driveobs report``: the HTML report of an output folder, checked in the file and in a real browser.

The folder holds real runs, made here by the commands themselves: the DC part of ``driveobs paper`` (its
results include a misprint of the paper), ``driveobs map im`` (the unobservability line) and ``driveobs
reproduce wrsm-standstill-hf`` (recording, estimates, indicators, monitor spans, figures). The report is
checked against what the runs wrote (statuses, provenance, checksums, the extremes of every signal, the
slope of the line), then opened in Debian's headless chromium through Playwright: no console error, no
request that leaves the file, every formula rendered by KaTeX, every figure drawn, a non-blank screenshot,
tables that sort. Without chromium the browser tests are skipped with the reason.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import math
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from driveobs.cli import main
from driveobs.errors import ReportError
from driveobs.jsonfile import write_json
from driveobs.report.html import build_report, decimate, minmax_indices, write_report
from driveobs.studies.paper.analysis import DC_RESULTS, PaperReport, all_results
from driveobs.version import __version__

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


# ------------------------------------------------------------------------------------------ decimation
@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("n, buckets", [(10_001, 100), (4_096, 64), (123_457, 1000), (5_000, 2_499)])
def test_decimation_keeps_every_extreme_of_every_bucket(seed: int, n: int, buckets: int) -> None:
    """Min/max decimation: each run of consecutive samples keeps its minimum and maximum, at their times;
    the first and last samples stay; the result is at most 2 points per bucket (plus the two ends)."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5, 1.5, n))
    y = np.cumsum(rng.standard_normal(n))
    size = -(-n // buckets)  # the runs of consecutive samples: ``buckets`` of them, the last one shorter
    spikes = rng.choice(n // size, 5, replace=False) * size + rng.integers(0, size, 5)  # in distinct runs
    y[spikes] += rng.choice([-1e3, 1e3], 5)  # single-sample spikes must survive
    keep = minmax_indices(y, buckets)
    assert np.all(np.diff(keep) > 0) and keep[0] == 0 and keep[-1] == n - 1
    assert keep.size <= 2 * buckets + 4
    assert set(spikes) <= set(keep.tolist())
    for start in range(0, n, size):
        run = y[start : start + size]
        inside = keep[(keep >= start) & (keep < start + size)]
        assert run.min() in y[inside] and run.max() in y[inside]
    tx, ty = decimate(t, y, buckets)
    assert np.array_equal(tx, t[keep]) and np.array_equal(ty, y[keep])
    assert ty.min() == y.min() and ty.max() == y.max()


def test_decimation_keeps_short_signals_whole_and_shows_nan_as_a_gap() -> None:
    y = np.arange(50.0)
    assert np.array_equal(minmax_indices(y, 25), np.arange(50))
    z = np.sin(np.linspace(0, 20, 100_000))
    z[40_000] = np.nan
    _, dz = decimate(np.arange(z.size), z, 100)
    assert np.isnan(dz).sum() >= 1  # the undefined sample is not dropped nor replaced


def test_decimation_refuses_bad_input() -> None:
    with pytest.raises(ValueError, match="shape"):
        decimate(np.arange(5.0), np.arange(6.0))
    with pytest.raises(ValueError, match="one-dimensional"):
        minmax_indices(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="bucket"):
        minmax_indices(np.zeros(10), 0)


# ------------------------------------------------------------------------------------------- the runs
@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with three real runs: paper (DC part), map im, reproduce wrsm-standstill-hf."""
    root = tmp_path_factory.mktemp("runs")
    paper = PaperReport(tuple(all_results(DC_RESULTS)), (), 0.0)
    (root / "paper").mkdir()
    write_json(root / "paper" / "analysis.json", paper.to_json())
    assert (
        main(
            ["map", "im", "--envelope", "omega_e=-20:20:9", "T_m=-10:10:7", "--no-numeric", "--out", str(root / "map")]
        )
        == 0
    )
    assert main(["reproduce", "wrsm-standstill-hf", "--quiet", "--out", str(root / "wrsm")]) == 0
    return root


@pytest.fixture(scope="module")
def report(runs: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("report") / "report.html"
    write_report(runs, out)
    return out, out.read_text(encoding="utf-8")


def _figures(html: str) -> list[dict[str, Any]]:
    blocks = re.findall(r'<script type="application/json" class="plot-data"[^>]*>(.*?)</script>', html, re.S)
    return [json.loads(b.replace("<\\/", "</")) for b in blocks]


def _array(value: Any) -> np.ndarray:
    if isinstance(value, dict) and "bdata" in value:
        return np.frombuffer(base64.b64decode(value["bdata"]), dtype=np.dtype(value["dtype"]))
    return np.asarray(value, dtype=np.float64)


def test_report_has_every_run_and_inlines_its_scripts_once(report: tuple[Path, str]) -> None:
    _, html = report
    assert html.count("<section ") == 3
    for title in ("driveobs paper", "driveobs map", "WRSM at standstill"):
        assert title in html
    assert html.count("Khan Academy") <= 1 and html.count("plotly.js v") <= 2  # each library once
    assert "url(fonts/" not in html and "https://" not in re.sub(r"<script>.*?</script>", "", html, flags=re.S)


def test_paper_table_and_formulas_follow_analysis_json(runs: Path, report: tuple[Path, str]) -> None:
    """Every result's status is in the table; every derived formula, and the printed one of a misprint, is
    in the page as TeX for KaTeX."""
    _, html = report
    data = json.loads((runs / "paper" / "analysis.json").read_text())
    results = data["results"]
    assert any(r["status"] == "paper misprint" for r in results)
    for r in results:
        row = re.search(r"<tr><td>[^<]*</td><td>" + re.escape(_esc(r["equation"])) + r"</td>.*?</tr>", html)
        assert row is not None and f"<td>{_esc(r['status'])}</td>" in row.group(0)
        assert _esc(r["latex"]) in html
        if not r["matched"]:
            assert _esc(r["paper_latex"]) in html and r["paper_latex"] != r["latex"]
    expected = sum(1 if r["matched"] else 2 for r in results)
    section = re.search(r'<section id="run-\d+"><h2>[^<]*driveobs paper.*?</section>', html, re.S)
    assert section is not None and section.group(0).count('class="tex"') == expected


def _esc(text: str) -> str:
    import html

    return html.escape(text, quote=True)


def test_provenance_is_what_the_run_wrote(runs: Path, report: tuple[Path, str]) -> None:
    _, html = report
    study = runs / "wrsm"
    summary = json.loads((study / "summary.json").read_text())
    digest = hashlib.sha256((study / "recording.parquet").read_bytes()).hexdigest()
    assert f"sha256 {digest}" in html
    assert summary["driveobs_version"] == __version__ and f"<td>{__version__}</td>" in html
    assert _esc(summary["source"]) in html  # the scenario file
    for p in summary["parameters"]["plant"]["values"]:
        assert f'data-v="{float(p["value"])!r}"' in html
    assert f"{summary['timings_s']['total']:.6g} s" in html


def test_every_signal_keeps_its_extremes_in_the_browser_data(runs: Path, report: tuple[Path, str]) -> None:
    """The plotted (decimated, single-precision) recording has the same minimum and maximum as the file."""
    _, html = report
    rec = runs / "wrsm" / "recording.parquet"
    table = pq.read_table(rec)
    traces = {tr["name"]: tr for fig in _figures(html) for tr in fig["data"] if "name" in tr}
    signals = [c for c in table.column_names if c != "t"]
    assert signals
    for name in signals:
        y = _array(traces[f"{name} (recording)"]["y"])
        col = np.asarray(table.column(name).to_numpy(), dtype=np.float64)
        assert y.size <= 4004 < col.size
        assert y.max() == np.float32(col.max()) and y.min() == np.float32(col.min())
    assert any(k.endswith("(ekf)") for k in traces)  # the filter's estimates on the same axes


def test_monitor_spans_and_windows_are_drawn(runs: Path, report: tuple[Path, str]) -> None:
    _, html = report
    summary = json.loads((runs / "wrsm" / "summary.json").read_text())
    spans = [s for flag in summary["observability_flag"].values() for s in flag.get("spans", [])]
    assert spans, "the scenario has spans where observability is not guaranteed"
    for t0, t1 in spans:
        assert f'data-v="{float(t0)!r}"' in html and f'data-v="{float(t1)!r}"' in html
    rects = [s for fig in _figures(html) for s in fig["layout"].get("shapes", []) if s.get("type") == "rect"]
    first = next(iter(summary["observability_flag"].values()))["spans"]
    drawn = {(round(s["x0"], 9), round(s["x1"], 9)) for s in rects}
    assert {(round(a, 9), round(b, 9)) for a, b in first} <= drawn
    for w in summary["windows"].values():
        assert (round(w["t"][0], 9), round(w["t"][1], 9)) in drawn


def test_map_shows_the_unobservability_line_of_the_run(runs: Path, report: tuple[Path, str]) -> None:
    """The dashed line on the IM map is omega_e = slope T_m with the slope the map computed."""
    _, html = report
    info = json.loads((runs / "map" / "map.json").read_text())["info"]
    slope = info["unobservability_line"]["slope"]
    lines = [tr for fig in _figures(html) for tr in fig["data"] if tr.get("name") == "unobservability line"]
    assert lines
    for tr in lines:
        x, y = _array(tr["x"]), _array(tr["y"])
        ok = ~np.isnan(x)
        assert ok.sum() >= 2
        np.testing.assert_allclose(x[ok], slope * y[ok], rtol=1e-9, atol=1e-9)
    heat = [tr for fig in _figures(html) for tr in fig["data"] if tr.get("type") == "heatmap"]
    assert heat and all("hovertemplate" in tr for tr in heat)


def _long_run(folder: Path, n: int) -> Path:
    """A run folder of ``n`` samples: a recording with four signals and one filter's estimates of two."""
    import pyarrow as pa

    rng = np.random.default_rng(7)
    t = np.arange(n) * 5e-5
    signals = {f"s{k}": np.sin(2 * np.pi * (k + 1) * t) + 0.01 * rng.standard_normal(n) for k in range(4)}
    folder.mkdir(parents=True)
    pq.write_table(pa.table({"t": t, **signals}), folder / "recording.parquet")
    (folder / "ekf").mkdir()
    pq.write_table(
        pa.table({"t": t, "s0": signals["s0"] + 0.1, "s1": signals["s1"]}), folder / "ekf" / "estimates.parquet"
    )
    write_json(
        folder / "summary.json", {"command": "estimate", "observability_flag": {"measured": {"spans": [[1.0, 2.0]]}}}
    )
    return folder


def test_report_size_does_not_grow_with_the_recording(tmp_path: Path) -> None:
    """Decimation bounds the page: 20 times more samples, (almost) the same size, under the stated limit."""
    from driveobs.report.html import SIZE_LIMIT_BYTES

    sizes = []
    for n in (50_000, 1_000_000):
        html = build_report(_long_run(tmp_path / f"n{n}", n))
        sizes.append(len(html.encode("utf-8")))
        assert len(html.encode("utf-8")) < SIZE_LIMIT_BYTES
    assert abs(sizes[1] - sizes[0]) < 0.02 * sizes[0]


# ------------------------------------------------------------------------------------------ refused input
def test_refused_folders_name_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ReportError, match="no driveobs output"):
        build_report(tmp_path)
    bad = tmp_path / "run"
    bad.mkdir()
    (bad / "summary.json").write_text('{"title": ')
    with pytest.raises(ReportError, match=r"summary\.json:1: not valid JSON"):
        build_report(tmp_path)
    out = tmp_path / "r.html"
    assert main(["report", str(tmp_path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("driveobs: error: ") and err.count("\n") == 1 and "summary.json" in err
    assert not out.exists()
    (bad / "summary.json").write_text("[1, 2]")
    with pytest.raises(ReportError, match="expected a JSON object"):
        build_report(tmp_path)
    (bad / "summary.json").write_text("{}")
    (bad / "recording.parquet").write_bytes(b"not parquet at all")
    with pytest.raises(ReportError, match=r"recording\.parquet: not a readable Parquet"):
        build_report(tmp_path)
    with pytest.raises(ReportError, match="no such folder"):
        build_report(tmp_path / "missing")


def test_text_from_a_run_never_becomes_markup(tmp_path: Path) -> None:
    """A hostile summary.json: its text is escaped; a field it does not have is shown as not recorded."""
    run = tmp_path / "x"
    run.mkdir()
    evil = "<script>alert(1)</script><img src=x onerror=alert(2)>"
    write_json(run / "summary.json", {"title": evil, "notes": [evil], "command": "estimate", "windows": {evil: {}}})
    import pyarrow as pa

    pq.write_table(pa.table({"t": np.arange(10.0), evil: np.ones(10)}), run / "recording.parquet")  # a figure label
    html = build_report(tmp_path)
    body = html.split("<body>", 1)[1]
    assert "<script>alert" not in body and "<img src=x" not in body
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in body
    assert body.count("not recorded by the run") >= 3  # version, configuration, wall time


def test_provenance_comes_from_the_run_folder_metadata(tmp_path: Path) -> None:
    """A version the run kept in another metadata file of its folder (a sweep's sweep.json) is shown, named."""
    write_json(tmp_path / "summary.json", {"runs": 3, "sweep_file": "my.toml"})
    write_json(tmp_path / "sweep.json", {"driveobs": "9.9.9", "runs": 3})
    html = build_report(tmp_path)
    assert "<td>9.9.9 (from sweep.json)</td>" in html and "<td>my.toml</td>" in html


def test_cli_writes_into_the_folder_by_default(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    map_dir = tmp_path / "map"
    map_dir.mkdir()
    for f in (runs / "map").iterdir():
        (map_dir / f.name).write_bytes(f.read_bytes())
    assert main(["report", str(map_dir)]) == 0
    assert (map_dir / "report.html").is_file()
    assert str(map_dir / "report.html") in capsys.readouterr().out
    assert main(["report", str(map_dir), "--out", str(tmp_path)]) == 2  # a folder is not a file


# --------------------------------------------------------------------------------------------- browser
def _browser() -> Any:
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not found: install Debian's chromium (make browser) to run the browser tests")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("the Python package playwright is not installed (pip install -e '.[test]')")
    return sync_playwright


class Opened:
    """A page opened in headless chromium with every request routed: what left the file, what failed."""

    def __init__(self, page: Any, errors: list[str], requests: list[str]) -> None:
        self.page, self.errors, self.requests = page, errors, requests


@pytest.fixture(scope="module")
def browser_context() -> Iterator[Any]:
    sync_playwright = _browser()
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            profile, executable_path=str(CHROMIUM), args=FLAGS, headless=True, viewport={"width": 1280, "height": 900}
        )
        try:
            yield ctx
        finally:
            ctx.close()


def _open(ctx: Any, path: Path) -> Opened:
    errors: list[str] = []
    requests: list[str] = []

    def route(r: Any) -> None:
        if r.request.url.startswith(("file://", "data:")):
            r.continue_()
        else:
            requests.append(r.request.url)
            r.abort()

    page = ctx.new_page()
    page.route("**/*", route)
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(path.as_uri(), wait_until="load", timeout=60_000)
    return Opened(page, errors, requests)


def test_the_harness_sees_network_requests_and_errors(browser_context: Any, tmp_path: Path) -> None:
    """The browser checks below can fail: a page that fetches from the network or throws is caught."""
    bad = tmp_path / "bad.html"
    bad.write_text(
        '<html><body><img src="http://192.0.2.1/x.png"><script>throw new Error("boom")</script></body></html>'
    )
    opened = _open(browser_context, bad)
    opened.page.wait_for_timeout(200)
    opened.page.close()
    assert opened.requests == ["http://192.0.2.1/x.png"]
    assert any("boom" in e for e in opened.errors)


def test_report_opens_offline_with_formulas_and_figures(browser_context: Any, report: tuple[Path, str]) -> None:
    path, _ = report
    opened = _open(browser_context, path)
    page = opened.page
    page.wait_for_function(
        "document.querySelectorAll('.plot').length > 0 && "
        "Array.from(document.querySelectorAll('.plot')).every(d => d.querySelector('.main-svg'))",
        timeout=60_000,
    )
    assert opened.errors == [] and opened.requests == []
    n_tex = page.locator(".tex").count()
    assert n_tex > 0 and page.locator(".tex .katex").count() == n_tex and page.locator(".tex-error").count() == 0
    assert "$$" not in page.inner_text("body")
    for locator in (page.locator(".plot"), page.locator("img.figure")):
        assert locator.count() > 0
        for k in range(locator.count()):
            item = locator.nth(k)
            item.scroll_into_view_if_needed()
            box = item.bounding_box()
            assert item.is_visible() and box is not None and box["width"] > 100 and box["height"] > 100
    loaded = page.evaluate("Array.from(document.images).every(i => i.complete && i.naturalWidth > 0)")
    assert loaded
    page.evaluate("window.scrollTo(0, 0)")
    for shot in (page.screenshot(), page.locator(".plot").first.screenshot()):
        assert _pixel_std(shot) > 10.0  # not a blank page
    page.close()


def _pixel_std(png: bytes) -> float:
    from PIL import Image

    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=np.float64)
    return float(pixels.std())


def test_tables_sort_on_a_click(browser_context: Any, report: tuple[Path, str]) -> None:
    path, _ = report
    opened = _open(browser_context, path)
    page = opened.page
    table = page.locator("table.sortable", has=page.locator("th", has_text="derivation (s)")).first
    header = table.locator("th", has_text="derivation (s)")
    col = int(header.evaluate("th => th.cellIndex"))
    header.click()
    up = [
        float(v)
        for v in table.locator(f"tbody tr td:nth-child({col + 1})").evaluate_all("c => c.map(x => x.dataset.v)")
    ]
    header.click()
    down = [
        float(v)
        for v in table.locator(f"tbody tr td:nth-child({col + 1})").evaluate_all("c => c.map(x => x.dataset.v)")
    ]
    assert len(up) > 2 and up == sorted(up) and down == sorted(up, reverse=True)
    assert not any(math.isnan(v) for v in up)
    assert opened.errors == []
    page.close()


def test_a_figure_with_many_traces_gets_fewer_points_per_trace_and_keeps_every_extreme() -> None:
    from driveobs.report.html.decimate import DEFAULT_BUCKETS, decimate
    from driveobs.report.html.figures import FIGURE_BUCKETS, MIN_BUCKETS, trace_buckets

    assert trace_buckets(10) == DEFAULT_BUCKETS  # an estimate's figure: unchanged
    assert trace_buckets(240) == FIGURE_BUCKETS // 240  # a closed-loop run's: within the figure's budget
    assert trace_buckets(10_000) == MIN_BUCKETS
    t = np.arange(70_001) * 1e-4
    y = np.sin(2 * np.pi * 3 * t)
    y[12_345] = 9.0  # a spike
    _, yd = decimate(t, y, trace_buckets(240))
    assert yd.size <= 2 * trace_buckets(240) + 2 and yd.max() == 9.0 and yd.min() == y.min()
