"""``driveobs sweep`` on a real ``distributed.LocalCluster`` of two worker processes (issue 13).

The cluster is started and closed here (one for the module: starting one takes seconds). Checked: the
dataset is bit for bit the serial run's; a worker killed in the middle of a sweep loses and duplicates no
run; ``--resume`` after an interrupt completes the dataset exactly; each worker builds the study (loads the
compiled kernels) once, not per task.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pyarrow as pa
import pytest

from driveobs.errors import SweepError
from driveobs.studies.sweep.execute import ChunkInfo, read_results, run_sweep
from driveobs.studies.sweep.load import load_sweep
from driveobs.studies.sweep.spec import SweepSpec

distributed = pytest.importorskip("distributed")

SWEEP = """
[sweep]
scenario = "im-zero-frequency"
ekfs = ["without-speed"]
runs = 8
seed = 3
chunk = 2

[sweep.set]
"plant.t_end" = 0.25
"noise.std.i_sa" = 0.3
"noise.std.i_sb" = 0.3
"ekf.without-speed.tunings.paper.Q" = [1e-4, 1e-4, 1e-7, 1e-7, 0.1, 0.01]

[[axis]]
target = "observer.R_r"
range = [0.8, 1.2]
draw = "lhs"

[[axis]]
name = "load"
target = "scenario.drivers[1].profile"
values = [0.0, 3.0]

[metrics]
errors = ["omega_e", "T_r"]
means = ["omega_e"]
[[metrics.window]]
name = "late"
t = [0.1, 0.25]
"""


@pytest.fixture(scope="module")
def spec(tmp_path_factory: pytest.TempPathFactory) -> SweepSpec:
    path = tmp_path_factory.mktemp("sweep") / "small.toml"
    path.write_text(SWEEP, encoding="utf-8")
    return load_sweep(path)


@pytest.fixture(scope="module")
def serial(spec: SweepSpec, tmp_path_factory: pytest.TempPathFactory) -> pa.Table:
    out = tmp_path_factory.mktemp("serial")
    res = run_sweep(spec, out, workers=0, progress=False)
    assert res.n_runs == 16 and res.chunks_run == 8
    return read_results(out)


@pytest.fixture(scope="module")
def cluster() -> Iterator[object]:
    lc = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
        silence_logs=50,
    )
    try:
        yield lc
    finally:
        lc.close()


def _worker_pids(address: str) -> list[int]:
    with distributed.Client(address) as client:
        return sorted(client.run(os.getpid).values())


def test_two_workers_give_the_serial_results_bit_for_bit(
    spec: SweepSpec, serial: pa.Table, cluster, tmp_path: Path
) -> None:
    infos: list[ChunkInfo] = []
    res = run_sweep(spec, tmp_path / "d", scheduler=cluster.scheduler_address, progress=False, on_chunk=infos.append)
    table = read_results(tmp_path / "d")
    assert table.equals(serial)
    assert table.column("run").to_pylist() == list(range(16))
    # the work was spread, and every worker built the study (compiled kernels) once, not per task
    pids = {i.pid for i in infos}
    assert len(pids) == 2 and os.getpid() not in pids
    assert all(i.builds == 1 for i in infos)
    assert res.chunks_run == 8
    # one run per task: more tasks (16) than the client keeps in flight (4 per worker), and chunks of another
    # size: the same runs, bit for bit (the chunk number aside)
    single = spec.source.with_name("single.toml")
    single.write_text(spec.source.read_text().replace("chunk = 2", "chunk = 1"))
    res = run_sweep(load_sweep(single), tmp_path / "e", scheduler=cluster.scheduler_address, progress=False)
    assert res.chunks_run == 16
    assert read_results(tmp_path / "e").drop_columns(["chunk"]).equals(serial.drop_columns(["chunk"]))


def test_a_worker_killed_mid_sweep_loses_and_duplicates_no_run(
    spec: SweepSpec, serial: pa.Table, cluster, tmp_path: Path
) -> None:
    killed: list[int] = []

    def kill_one(info: ChunkInfo) -> None:
        if not killed:  # after the first chunk: the worker that delivered it is busy with the next one
            killed.append(info.pid)
            os.kill(info.pid, signal.SIGKILL)

    res = run_sweep(spec, tmp_path / "d", scheduler=cluster.scheduler_address, progress=False, on_chunk=kill_one)
    assert killed and res.chunks_run == 8
    table = read_results(tmp_path / "d")
    assert table.equals(serial)
    assert sorted(os.listdir(tmp_path / "d" / "runs")) == sorted(f"chunk={k}" for k in range(8))
    assert killed[0] not in _worker_pids(cluster.scheduler_address)  # the nanny restarted it


class StopError(Exception):
    """Stands for Ctrl-C in the middle of a sweep."""


def test_resume_after_an_interrupt_completes_exactly(
    spec: SweepSpec, serial: pa.Table, cluster, tmp_path: Path
) -> None:
    out = tmp_path / "d"
    seen: list[int] = []

    def stop_after_three(info: ChunkInfo) -> None:
        seen.append(info.chunk)
        if len(seen) == 3:
            raise StopError

    with pytest.raises(StopError):
        run_sweep(spec, out, scheduler=cluster.scheduler_address, progress=False, on_chunk=stop_after_three)
    assert len(list((out / "runs").glob("chunk=*/part-0.parquet"))) == 3
    # a stray temporary file of a write cut short, and a damaged chunk: neither counts as done
    (out / "runs" / f"chunk={seen[0]}" / ".part-0.parquet.x.tmp").write_bytes(b"half")
    (out / "runs" / f"chunk={seen[1]}" / "part-0.parquet").write_bytes(b"not parquet")
    with pytest.raises(SweepError, match="holds a sweep already"):
        run_sweep(spec, out, workers=0, progress=False)
    res = run_sweep(spec, out, scheduler=cluster.scheduler_address, progress=False, resume=True)
    assert res.chunks_skipped == 2 and res.chunks_run == 6
    assert read_results(out).equals(serial)
    # resuming with another sweep file is refused
    other = spec.source.with_name("other.toml")
    other.write_text(spec.source.read_text().replace("seed = 3", "seed = 4"))
    with pytest.raises(SweepError, match="holds another sweep"):
        run_sweep(load_sweep(other), out, workers=0, progress=False, resume=True)
