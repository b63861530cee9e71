"""Running a sweep: chunks of runs as tasks on Dask (or in this process), results as a partitioned Parquet
dataset written as the chunks finish, ``--resume`` that completes it exactly.

Output folder::

    D/sweep.json                    the sweep's identity (digest of the sweep and scenario files), the design
                                    (runs, chunks, chunk size) and the schema; written with the first chunk
    D/runs/chunk=<k>/part-0.parquet one file per finished chunk ``k`` (a hive-partitioned dataset: read it with
                                    ``pyarrow.dataset.dataset(D / "runs", partitioning="hive")`` or
                                    :func:`read_results`), one row per run
    D/summary.json, D/worst.csv, D/figures/*.png   the analysis (:mod:`driveobs.studies.sweep.analysis`)

A chunk's file is written atomically (a temporary name in the same folder, then a rename), only by the client,
only from a finished task: a chunk is either wholly in the dataset or not at all. When a worker dies, Dask
reruns its tasks elsewhere; a task whose result arrives is written once (the chunk number is the file name),
so a run is never lost nor duplicated. ``--resume`` reads which chunks are complete (every run of the chunk
present, the schema the sweep's) and runs the others.

Execution: ``workers = 0`` runs the chunks one after the other in this process; otherwise on a
:class:`distributed.LocalCluster` of ``workers`` processes with one thread each (the default: one per core;
on the loopback interface, its dashboard on a free local port),
or on the running cluster at ``scheduler`` (``tcp://host:port``), whose workers must reach the sweep's files
(a shared file system) and have driveobs installed. Every task builds the study through
:func:`~driveobs.studies.sweep.study.get_study`, which each worker process does once per sweep.
"""

from __future__ import annotations

import itertools
import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ...atomic import atomic_path, write_text
from ...errors import SweepError
from ...version import __version__
from .design import Design, design
from .registry import BUILT, get_study
from .spec import SweepSpec

__all__ = ["ChunkInfo", "SweepRun", "completed_chunks", "read_results", "run_chunk", "run_sweep"]

#: the format of the output folder (``sweep.json``)
FORMAT = 1


@dataclass(frozen=True)
class ChunkInfo:
    """What a task reports besides its table: where it ran (process id), what it cost (wall and CPU seconds),
    when it started and ended (``time.time()``), and how many times that process built the sweep's study."""

    chunk: int
    runs: int
    pid: int
    seconds: float
    builds: int
    cpu_seconds: float = 0.0
    started: float = 0.0
    ended: float = 0.0


@dataclass(frozen=True)
class SweepRun:
    """The outcome of :func:`run_sweep`."""

    out: Path
    n_runs: int
    chunks_run: int
    chunks_skipped: int
    seconds: float
    infos: tuple[ChunkInfo, ...]

    @property
    def runs_per_second(self) -> float:
        done = sum(i.runs for i in self.infos)
        return done / self.seconds if self.seconds > 0 else float("nan")


_DESIGNS: dict[str, Design] = {}


def _design_of(spec: SweepSpec) -> Design:
    """The design of ``spec``, drawn once per process (a task carries its chunk number, not its rows)."""
    plan = _DESIGNS.get(spec.digest)
    if plan is None:
        _DESIGNS.clear()
        plan = _DESIGNS[spec.digest] = design(spec)
    return plan


def run_chunk(spec: SweepSpec, k: int) -> tuple[pa.Table, ChunkInfo]:
    """The task: chunk ``k`` of the sweep (its runs from the design, :meth:`Design.rows`)."""
    started, t0, c0 = time.time(), time.perf_counter(), time.process_time()
    plan = _design_of(spec)
    rows = plan.rows(plan.chunk_runs(k))
    table = get_study(spec).run_chunk(rows, k)
    builds = BUILT.count(spec.digest)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    return table, ChunkInfo(k, len(rows), os.getpid(), seconds, builds, cpu, started, started + seconds)


# ---------------------------------------------------------------------------------------------- the dataset
def _chunk_file(out: Path, k: int) -> Path:
    return out / "runs" / f"chunk={k}" / "part-0.parquet"


def completed_chunks(out: Path, plan: Design, schema: pa.Schema) -> set[int]:
    """The chunks whose file holds exactly their runs with ``schema`` (a damaged or foreign file is not
    complete: it is run again and replaced)."""
    done: set[int] = set()
    runs_dir = out / "runs"
    if not runs_dir.is_dir():
        return done
    for d in runs_dir.iterdir():
        if not (d.is_dir() and d.name.startswith("chunk=")):
            continue
        try:
            k = int(d.name.removeprefix("chunk="))
        except ValueError:
            continue
        f = d / "part-0.parquet"
        if not (0 <= k < plan.n_chunks and f.is_file()):
            continue
        try:
            pf = pq.ParquetFile(f)
            runs = pf.read(columns=["run"]).column("run").to_pylist()
            same = pf.schema_arrow.equals(schema)
        except (OSError, pa.ArrowException, KeyError):
            continue
        if same and runs == list(plan.chunk_runs(k)):
            done.add(k)
    return done


def _write_chunk(out: Path, k: int, table: pa.Table) -> None:
    with atomic_path(_chunk_file(out, k)) as tmp:
        pq.write_table(table, tmp)


def read_results(out: str | Path) -> pa.Table:
    """Every run of the sweep in ``out`` as one table, sorted by run number (the ``chunk`` column is the
    partition's)."""
    files = sorted((Path(out) / "runs").glob("chunk=*/part-0.parquet"))
    if not files:
        raise SweepError(f"{out}: no results (no {Path(out) / 'runs' / 'chunk=*' / 'part-0.parquet'})")
    table = pa.concat_tables([pq.read_table(f) for f in files])
    return table.sort_by("run")


def _identity(spec: SweepSpec, plan: Design, schema: pa.Schema) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "driveobs": __version__,
        "sweep_file": str(spec.source),
        "scenario_file": str(spec.scenario),
        "digest": spec.digest,
        "runs": plan.n_runs,
        "chunk": plan.chunk,
        "chunks": plan.n_chunks,
        "columns": schema.names,
    }


def _prepare_folder(out: Path, spec: SweepSpec, plan: Design, schema: pa.Schema, resume: bool) -> set[int]:
    ident = _identity(spec, plan, schema)
    marker = out / "sweep.json"
    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {out}: is a file, not a folder")
    if marker.is_file():
        if not resume:
            raise SweepError(f"--out {out}: holds a sweep already (sweep.json): add --resume, or choose another folder")
        try:
            old = json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise SweepError(f"--out {out}: sweep.json cannot be read ({exc})") from None
        for key in ("format", "digest", "runs", "chunk", "columns"):
            if old.get(key) != ident[key]:
                raise SweepError(
                    f"--out {out}: holds another sweep (its {key} differs: the sweep or scenario file changed); "
                    "--resume needs the same files"
                )
        return completed_chunks(out, plan, schema)
    if resume:
        raise SweepError(f"--out {out}: nothing to resume (no sweep.json)")
    if (out / "runs").exists():
        raise SweepError(f"--out {out}: has a runs/ folder but no sweep.json: choose another folder")
    return set()


def _write_marker(out: Path, spec: SweepSpec, plan: Design, schema: pa.Schema) -> None:
    """``sweep.json``, written before the first chunk (a sweep stopped before any chunk leaves nothing)."""
    write_text(out / "sweep.json", json.dumps(_identity(spec, plan, schema), indent=2) + "\n")


# ---------------------------------------------------------------------------------------------- execution
def _serial(spec: SweepSpec, todo: Sequence[int]) -> Iterator[tuple[pa.Table, ChunkInfo]]:
    for k in todo:
        yield run_chunk(spec, k)


def _dask(
    spec: SweepSpec, todo: Sequence[int], scheduler: str | None, workers: int
) -> Iterator[tuple[pa.Table, ChunkInfo]]:
    """The chunks ``todo`` as tasks, at most four per worker thread in flight (the client holds little, a
    sweep of a million runs does not submit forty thousand tasks at once), in the order they finish."""
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=40,
        )
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    try:
        shared = client.scatter(spec, broadcast=True, hash=False)
        pending = iter(todo)

        def submit(k: int) -> Any:
            return client.submit(run_chunk, shared, k, key=f"sweep-{spec.digest[:16]}-{k}", pure=False)

        window = 4 * max(1, sum(client.nthreads().values()))
        running = as_completed([submit(k) for k in itertools.islice(pending, window)])
        for fut in running:
            result = fut.result()
            fut.release()
            nxt = next(pending, None)
            if nxt is not None:
                running.add(submit(nxt))
            yield result
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool = True,
    on_chunk: Callable[[ChunkInfo], None] | None = None,
) -> SweepRun:
    """Run (or complete, ``resume``) the sweep ``spec`` into ``out``; see the module docstring.

    Parameters
    ----------
    workers
        ``0``: in this process; ``N``: a local cluster of ``N`` worker processes (default: one per core);
        ignored with ``scheduler``.
    scheduler
        Address of a running Dask scheduler.
    on_chunk
        Called after each chunk is written (progress hooks, tests).
    """
    from tqdm import tqdm

    target = Path(out)
    plan = _design_of(spec)
    schema = get_study(spec).schema
    done = _prepare_folder(target, spec, plan, schema, resume)
    todo = [k for k in range(plan.n_chunks) if k not in done]
    n_workers = (os.cpu_count() or 1) if workers is None else workers
    if n_workers < 0:
        raise SweepError(f"--workers: must be 0 (this process) or more, got {n_workers}")
    skipped_runs = sum(len(plan.chunk_runs(k)) for k in done)
    infos: list[ChunkInfo] = []
    t0 = time.perf_counter()
    serial = scheduler is None and n_workers == 0
    source = _serial(spec, todo) if serial else _dask(spec, todo, scheduler, n_workers)
    with tqdm(
        total=plan.n_runs,
        initial=skipped_runs,
        desc="sweep",
        unit="run",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
        smoothing=0.1,
    ) as bar:
        for table, info in source:
            if not (target / "sweep.json").is_file():
                _write_marker(target, spec, plan, schema)
            _write_chunk(target, info.chunk, table)
            infos.append(info)
            bar.update(info.runs)
            if on_chunk is not None:
                on_chunk(info)
    return SweepRun(target, plan.n_runs, len(todo), len(done), time.perf_counter() - t0, tuple(infos))
