"""Benchmark: the HTML report of a 10-million-sample ``estimate`` (issue 14): its size and how fast it opens.

A bench-like IM log of ``DRIVEOBS_BENCH_REPORT_SAMPLES`` samples (default 10 000 000, 500 s at Ts = 5e-5 s;
:func:`driveobs.studies.benchlike.im_bench`, as in ``bench_io.py``) is estimated with the section-6.2
configuration (two EKFs, the monitor, every output), then ``driveobs report`` turns the folder into one HTML
file. Reported: the report's wall time and size against the limit the README states
(:data:`driveobs.report.html.SIZE_LIMIT_BYTES`), and, where Debian's chromium is installed, the time from
``goto`` to every formula and every Plotly figure drawn in headless chromium (target: a few seconds), with
the console errors and non-file requests seen (both must be empty).

Run: ``python benchmarks/bench_report.py`` (prints JSON).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench_io import estimate_args
from driveobs.report.html import SIZE_LIMIT_BYTES
from driveobs.studies.benchlike import IM_LOG_START, im_bench

SAMPLES = int(os.environ.get("DRIVEOBS_BENCH_REPORT_SAMPLES", "10000000"))
TS = 5e-5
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


def _driveobs(*args: str) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "driveobs.cli", *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"driveobs {args[0]} failed ({proc.returncode}): {proc.stderr.strip()}")
    return time.perf_counter() - t0


def open_in_chromium(page_file: Path) -> dict[str, Any]:
    """Seconds from ``goto`` to every formula and figure drawn; console errors; non-file requests."""
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    requests: list[str] = []
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            profile, executable_path=str(CHROMIUM), args=FLAGS, headless=True, viewport={"width": 1280, "height": 900}
        )
        try:

            def route(r: Any) -> None:
                if r.request.url.startswith(("file://", "data:")):
                    r.continue_()
                else:
                    requests.append(r.request.url)
                    r.abort()

            ctx.route("**/*", route)
            page = ctx.new_page()
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            t0 = time.perf_counter()
            page.goto(page_file.as_uri(), wait_until="load", timeout=120_000)
            page.wait_for_function(
                "document.querySelectorAll('.tex').length === document.querySelectorAll('.tex .katex').length &&"
                " Array.from(document.querySelectorAll('.plot')).every(d => d.querySelector('.main-svg'))"
                " && document.querySelectorAll('.plot').length > 0",
                timeout=120_000,
            )
            seconds = time.perf_counter() - t0
            plots = page.locator(".plot").count()
        finally:
            ctx.close()
    return {"open_s": seconds, "plots": plots, "console_errors": errors, "network_requests": requests}


def _report(run_dir: Path, report: Path, out: dict[str, Any]) -> dict[str, Any]:
    out["report_s"] = _driveobs("report", str(run_dir), "--out", str(report))
    out["report_bytes"] = report.stat().st_size
    out["under_size_limit"] = out["report_bytes"] <= SIZE_LIMIT_BYTES
    if CHROMIUM.exists():
        out["browser"] = open_in_chromium(report)
    else:
        out["browser"] = f"skipped: {CHROMIUM} not found (apt-get install chromium)"
    return out


def run() -> dict[str, Any]:
    n = SAMPLES
    out: dict[str, Any] = {"samples": n, "size_limit_bytes": SIZE_LIMIT_BYTES}
    given = os.environ.get("DRIVEOBS_BENCH_REPORT_DIR")  # an estimate folder already written: report it only
    with tempfile.TemporaryDirectory(prefix="driveobs-bench-report-") as tmp:
        d = Path(tmp)
        if given:
            out["samples"] = "as in " + given
            return _report(Path(given), d / "report.html", out)
        bench = im_bench((n - 1) * TS, repeat=True)
        files = bench.write(d, ("parquet",))
        del bench
        recording = next(f for f in files if f.suffix == ".parquet")
        mapping = next(f for f in files if f.suffix == ".toml")
        window = (IM_LOG_START, IM_LOG_START + (n - 1) * TS)
        run_dir = d / "estimate"
        out["estimate_s"] = _driveobs(*estimate_args(recording, mapping, run_dir, window))
        return _report(run_dir, d / "report.html", out)


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
