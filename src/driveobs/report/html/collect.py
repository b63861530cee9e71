"""What an output folder holds: the runs of ``paper``, ``reproduce``, ``estimate``, ``map`` and the others.

A run is recognised by the file its command writes, never by the folder's name:

- ``analysis.json`` with ``results`` and ``counts``: ``driveobs paper`` (sections 2-4);
- ``map.json`` with ``axes`` and ``measures``: ``driveobs map``;
- ``summary.json``: ``driveobs reproduce``, ``driveobs estimate``, a closed-loop scenario, a sweep, or any
  other command that writes one; its recording, estimates and figures are read next to it.

The folder is walked without following symbolic links, to a bounded depth and number of runs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from ...errors import ReportError

Kind = Literal["paper", "map", "run"]

#: how deep below the given folder runs are looked for
MAX_DEPTH = 6
#: at most this many runs go into one report
MAX_RUNS = 200
#: a JSON file of a run larger than this is refused
MAX_JSON_BYTES = 64 * 2**20

_MARKERS: tuple[tuple[str, Kind, tuple[str, ...]], ...] = (
    ("analysis.json", "paper", ("results", "counts")),
    ("map.json", "map", ("axes", "measures")),
    ("summary.json", "run", ()),
)


@dataclass(frozen=True)
class Run:
    """One run found in the folder.

    Attributes
    ----------
    folder
        The run's folder.
    kind
        ``"paper"``, ``"map"`` or ``"run"`` (anything with a ``summary.json``).
    source
        The JSON file the run was recognised by.
    data
        That file's content.
    """

    folder: Path
    kind: Kind
    source: Path
    data: Mapping[str, Any]

    def label(self, root: Path) -> str:
        """The run's folder relative to the report's folder (``.`` for the folder itself)."""
        rel = self.folder.relative_to(root)
        return "." if rel == Path() else rel.as_posix()


def read_json(path: Path) -> Any:
    """Read a JSON file of a run; every failure names the file."""
    try:
        size = path.stat().st_size
        if size > MAX_JSON_BYTES:
            raise ReportError(f"{path}: {size} bytes, above the limit of {MAX_JSON_BYTES} bytes for a run's JSON")
        with path.open("rb") as fh:
            return json.loads(fh.read().decode("utf-8"))
    except UnicodeDecodeError:
        raise ReportError(f"{path}: not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise ReportError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except RecursionError:
        raise ReportError(f"{path}: JSON nested too deeply") from None
    except OSError as exc:
        raise ReportError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def _run_in(folder: Path, files: set[str]) -> Run | None:
    for name, kind, keys in _MARKERS:
        if name not in files:
            continue
        path = folder / name
        if path.is_symlink() or not path.is_file():
            continue
        data = read_json(path)
        if not isinstance(data, dict):
            raise ReportError(f"{path}: expected a JSON object, got {type(data).__name__}")
        if all(k in data for k in keys):
            return Run(folder, kind, path, data)
    return None


def collect(folder: str | os.PathLike[str]) -> tuple[list[Run], int]:
    """The runs below ``folder``, in path order, and how many more were found beyond :data:`MAX_RUNS`.

    Raises
    ------
    ReportError
        If ``folder`` is not a folder or holds no run.
    """
    root = Path(folder)
    if not root.exists():
        raise ReportError(f"{root}: no such folder")
    if not root.is_dir():
        raise ReportError(f"{root}: not a folder (give the --out folder of a driveobs command)")
    runs: list[Run] = []
    skipped = 0
    base_depth = len(root.parts)

    def on_error(exc: OSError) -> None:
        raise ReportError(f"{exc.filename}: cannot be listed ({exc.strerror or exc})")

    for here, dirs, files in os.walk(root, followlinks=False, onerror=on_error):
        dirs.sort()
        path = Path(here)
        if len(path.parts) - base_depth >= MAX_DEPTH:
            dirs.clear()
        run = _run_in(path, set(files))
        if run is None:
            continue
        if len(runs) < MAX_RUNS:
            runs.append(run)
        else:
            skipped += 1
    if not runs:
        raise ReportError(
            f"{root}: no driveobs output found (a folder with analysis.json, map.json or summary.json, as "
            "written by 'driveobs paper', 'map', 'reproduce' or 'estimate')"
        )
    return runs, skipped
