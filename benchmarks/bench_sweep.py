"""Sweeps on Dask (issue 13): runs per second serial, with 1 and 2 workers, scheduling overhead per task,
memory per worker, and the projected time of 1,000,000 runs, on a reduced ``examples/sweeps/im-mismatch.toml``.

The reduced sweep is the shipped one with fewer samples (``RUNS``) and the same runs (1 s of the IM at
Ts = 50 us, the sensorless EKF, the same axes); the target of the issue is a scheduling overhead below 5 % of
a task's compute. Each cluster is warmed up (every worker builds the study, i.e. loads the compiled kernels,
once) before it is timed, as a long sweep amortises that start.
"""

from __future__ import annotations

import itertools
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from driveobs.studies.sweep.execute import ChunkInfo, run_sweep  # noqa: E402
from driveobs.studies.sweep.load import load_sweep  # noqa: E402

EXAMPLE = ROOT / "examples" / "sweeps" / "im-mismatch.toml"
RUNS = 800
CHUNK = 50


def _spec(folder: Path, runs: int, chunk: int) -> Any:
    text = EXAMPLE.read_text(encoding="utf-8")
    text = text.replace("runs = 10000", f"runs = {runs}").replace("chunk = 50", f"chunk = {chunk}")
    path = folder / f"im-mismatch-{runs}.toml"
    path.write_text(text, encoding="utf-8")
    return load_sweep(path)


def _timed(spec: Any, out: Path, **kw: Any) -> tuple[float, list[ChunkInfo]]:
    infos: list[ChunkInfo] = []
    t0 = time.perf_counter()
    run_sweep(spec, out, progress=False, on_chunk=infos.append, **kw)
    return time.perf_counter() - t0, infos


def _cluster(n: int, spec_warm: Any, folder: Path) -> tuple[Any, Any]:
    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
        silence_logs=50,
    )
    run_sweep(spec_warm, folder / f"warm-{n}", scheduler=cluster.scheduler_address, progress=False)
    return cluster, Client(cluster)


def _gap(infos: list[ChunkInfo]) -> float:
    """Scheduling overhead per task: the mean idle time of a worker between the end of one of its tasks and
    the start of its next one (the scheduler's round trip, the transfer of the rows and of the result)."""
    gaps: list[float] = []
    for pid in {i.pid for i in infos}:
        mine = sorted((i for i in infos if i.pid == pid), key=lambda i: i.started)
        gaps += [b.started - a.ended for a, b in itertools.pairwise(mine)]
    return sum(gaps) / len(gaps) if gaps else float("nan")


def _rss_mb(client: Any) -> list[float]:
    import psutil

    return sorted(round(v / 2**20, 1) for v in client.run(lambda: psutil.Process().memory_info().rss).values())


def run() -> dict[str, Any]:
    folder = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        spec = _spec(folder, RUNS, CHUNK)
        warm = _spec(folder, 2 * 2, 2)  # a tiny sweep: one chunk per worker or two
        run_sweep(warm, folder / "warm-serial", workers=0, progress=False)
        out: dict[str, Any] = {"runs": RUNS, "chunk": CHUNK, "cores": os.cpu_count()}
        wall, infos = _timed(spec, folder / "serial", workers=0)
        compute = sum(i.seconds for i in infos)
        cpu = sum(i.cpu_seconds for i in infos)
        out["serial"] = {
            "wall_s": round(wall, 2),
            "runs_per_s": round(RUNS / wall, 1),
            "cpu_per_run_s": round(cpu / RUNS, 5),
        }
        per_run = compute / RUNS
        out["per_run_s"] = round(per_run, 5)
        for n in (1, 2):
            cluster, client = _cluster(n, warm, folder)
            try:
                wall, infos = _timed(spec, folder / f"workers-{n}", scheduler=cluster.scheduler_address)
                compute = sum(i.seconds for i in infos)
                tasks = len(infos)
                overhead = _gap(infos)
                out[f"workers_{n}"] = {
                    "wall_s": round(wall, 2),
                    "runs_per_s": round(RUNS / wall, 1),
                    "tasks": tasks,
                    "task_compute_s": round(compute / tasks, 3),
                    "cpu_per_run_s": round(sum(i.cpu_seconds for i in infos) / RUNS, 5),
                    "overhead_per_task_s": round(overhead, 4),
                    "overhead_percent": round(100 * overhead / (compute / tasks), 2),
                    "rss_per_worker_mb": _rss_mb(client),
                }
            finally:
                client.close()
                cluster.close()
        # from the CPU time of a run on a worker (the wall time of a shared machine is not the cost of a run)
        # plus the measured overhead per task, the runs spread evenly
        cost = out["workers_2"]["cpu_per_run_s"] + out["workers_2"]["overhead_per_task_s"] / CHUNK
        out["projection_1e6_runs_h"] = {str(n): round(1e6 * cost / n / 3600, 2) for n in (1, 2, 8, 32, 128, 512)}
        out["load_average"] = [round(x, 1) for x in os.getloadavg()]
        out["target"] = "scheduling overhead per task < 5 % of its compute (issue 13)"
        return out
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
