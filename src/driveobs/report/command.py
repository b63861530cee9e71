"""``driveobs report D [--out report.html]``: one self-contained HTML file from an output folder."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..atomic import OutputError
from .html import SIZE_LIMIT_BYTES, write_report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``driveobs report``."""
    parser.add_argument("folder", help="an output folder of paper, reproduce, estimate, map, ... (or one above them)")
    parser.add_argument("--out", help="the HTML file to write (default: FOLDER/report.html)")


def run(args: argparse.Namespace) -> int:
    """Write the report; print its path and size."""
    folder = Path(args.folder)
    out = Path(args.out) if args.out else folder / "report.html"
    if out.is_dir():
        raise OutputError(f"--out {out}: is a folder; give the HTML file to write (e.g. {out / 'report.html'})")
    path = write_report(folder, out)
    size = path.stat().st_size
    over = f" (above the size limit of {SIZE_LIMIT_BYTES / 2**20:.0f} MiB)" if size > SIZE_LIMIT_BYTES else ""
    print(f"report of {folder} -> {path} ({size / 2**20:.1f} MiB{over})")
    return 0
