"""The outputs of ``driveobs estimate``: the Parquet files (the recording as read and each filter's estimates
written in the background from the end of the filters on, into a hidden staging folder; the indicators by two
threads while the figures are drawn; pyarrow releases the GIL), moved into the output folder once everything
has run; every file under a temporary name first (:func:`driveobs.recording.write_parquet`)."""

from __future__ import annotations

import contextlib
import dataclasses
import shutil
import tempfile
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...atomic import move_into_place
from ...estimation import Estimate
from ...jsonfile import json_safe
from ...recording import Recording, write_parquet
from .context import Run
from .prepare import Filter

__all__ = [
    "ESTIMATES_COMPRESSION",
    "PARQUET_COMPRESSION",
    "Staging",
    "Written",
    "estimates_job",
    "recording_job",
    "write_outputs",
]

FloatArray = NDArray[np.float64]
#: the Parquet codec of the recording and the indicators: lz4 (measured on the 10 M-sample bench log of
#: benchmarks/bench_io.py: the recording shrinks from 480 MB to 186 MB, an indicator table from 560 MB to
#: 395 MB, for about 0.6 s of CPU each)
PARQUET_COMPRESSION = "lz4"
#: the codec of the estimates: none (lz4 saved 3.5 % of 1.1 GB for 40 % more CPU time: estimated states and
#: variances are full-precision floats that do not compress)
ESTIMATES_COMPRESSION = "none"


@dataclass(frozen=True)
class _Job:
    """One Parquet file: ``t``, the 1-D columns and the columns of each 2-D block (no stacked copy)."""

    path: Path
    t: FloatArray
    columns: Mapping[str, FloatArray]
    units: Mapping[str, str]
    metadata: Mapping[str, Any]
    blocks: Sequence[tuple[Sequence[str], FloatArray]] = field(default=())
    compression: str = PARQUET_COMPRESSION

    def write(self) -> Path:
        return write_parquet(
            self.path,
            self.t,
            self.columns,
            self.units,
            json_safe(self.metadata),
            self.blocks,
            compression=self.compression,
            dictionary=False,
        )


@dataclass(frozen=True)
class Written:
    """The paths written (Parquet files first, then the figures) and the wall time of the figures, s."""

    paths: tuple[str, ...]
    figures_wall_s: float | None


def estimates_job(target: Path, f: Filter, e: Estimate, Ts: float) -> _Job:
    """``<label>/estimates.parquet``: ``t``, every estimated state, ``P_<state>`` and the NIS."""
    units = {v.name: v.unit for v in f.model.states}
    ch_units = {**units, **{f"P_{s}": f"({units[s]})^2" if units[s] else "" for s in e.state_names}, "nis": "1"}
    meta = {
        "filter": f.spec.describe(),
        "model": f.model.name,
        "Ts": Ts,
        "nis": "normalised innovation squared nu^T S^-1 nu of each correction (chi-square, "
        f"{len(f.model.output_names)} degrees of freedom, for a filter that fits)",
    }
    blocks = [
        (list(e.state_names), e.x_hat),
        ([f"P_{s}" for s in e.state_names], e.P_diag),
        (["nis"], e.nis[:, None]),
    ]
    return _Job(target / f.spec.label / "estimates.parquet", e.t, {}, ch_units, meta, blocks, ESTIMATES_COMPRESSION)


def recording_job(target: Path, rec: Recording) -> _Job:
    """``recording.parquet``: the recording as read (its own time stamps)."""
    return _Job(target / "recording.parquet", rec.t, dict(rec.channels), dict(rec.units), dict(rec.metadata))


def _indicator_jobs(run: Run, target: Path) -> list[_Job]:
    jobs = []
    for label, ind in run.indicators.items():
        path = target / "indicators.parquet" if label == "measured" else target / label / "indicators.parquet"
        meta = {
            "source": "measured signals" if label == "measured" else f"estimates of {label}",
            "observability_flag": run.flags.get(label),
        }
        jobs.append(_Job(path, run.rec.t, ind, run.indicator_units, meta))
    return jobs


class Staging:
    """Parquet files written in the background while the analysis runs (one thread: the other core keeps the
    analysis going), into a hidden folder ``.driveobs-estimate.*.tmp`` in the nearest existing folder of the
    output folder's path (the one :func:`driveobs.outdir.check_output_folder` found writable); moved into the
    output folder by :meth:`commit` once everything has run, removed by :meth:`discard` when the run fails or
    is interrupted (nothing is written then)."""

    def __init__(self, target: Path) -> None:
        self.target = target
        self.folder: Path | None = None
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="driveobs-staging")
        self.futures: list[tuple[Future[Path], Path]] = []

    def submit(self, job: _Job) -> None:
        """Start writing ``job`` (under its path relative to the output folder)."""
        if self.folder is None:
            existing = self.target
            while not existing.exists() and existing.parent != existing:
                existing = existing.parent
            self.folder = Path(tempfile.mkdtemp(prefix=".driveobs-estimate.", suffix=".tmp", dir=existing))
        staged = dataclasses.replace(job, path=self.folder / job.path.relative_to(self.target))
        self.futures.append((self.pool.submit(staged.write), job.path))

    def commit(self) -> list[str]:
        """Wait for every file and move it into the output folder; the paths, in the order submitted."""
        out = []
        for fut, final in self.futures:
            out.append(str(move_into_place(fut.result(), final)))
        self.pool.shutdown()
        if self.folder is not None:
            shutil.rmtree(self.folder)
        return out

    def discard(self) -> None:
        """Stop (the file being written is finished first) and remove everything written."""
        self.pool.shutdown(wait=True, cancel_futures=True)
        if self.folder is not None:
            with contextlib.suppress(FileNotFoundError):
                shutil.rmtree(self.folder)


def write_outputs(run: Run, target: Path, staging: Staging, *, figures: bool) -> Written:
    """Write the indicators' Parquet files (two threads) while the figures are drawn, then move the files
    written in the background (``staging``: the recording and the estimates) into the output folder."""
    drawn: list[str] = []
    figures_wall = None
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = [pool.submit(job.write) for job in _indicator_jobs(run, target)]
        if figures:
            t_fig = time.perf_counter()
            for name, draw in run.figures:
                drawn.append(str(draw(target / "figures" / f"{name}.png")))
            figures_wall = time.perf_counter() - t_fig
        paths = [str(fut.result()) for fut in futures]
    return Written((*staging.commit(), *paths, *drawn), figures_wall)
