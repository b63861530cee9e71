"""Benchmark: reading and estimating a 10-million-sample induction-machine recording (issue 5, section 5).

A bench-like IM log (:func:`driveobs.studies.benchlike.im_bench` with its profiles repeated: V/f supply through
zero stator frequency every 8 s, two phase currents as ADC counts, voltages in mV, speed in 0.01 rpm) of
``DRIVEOBS_BENCH_IO_SAMPLES`` samples (default 10 000 000, 500 s at Ts = 5e-5 s) is generated in a temporary
folder and written as Parquet and as CSV. Then the whole command

    driveobs estimate LOG --mapping im_bench.toml --machine im --config examples/configs/im-6.2.toml \
        --window T0 T_END --out DIR

runs in a fresh process for each format (two EKFs with and without the speed, the paper's section-6.2
tuning; the monitor; every output file and figure). Reported, per format: the command's wall time (target:
under 20 s from Parquet, under 60 s from CSV) and peak resident memory (from ``wait4``), the wall time and
peak memory of each stage (from ``summary.json``: read, each EKF, indicators, write, figures), the size of
the output arrays (recording, estimates with their variances, indicators; target: peak under 3 times it),
and the EKF stage's samples per second against the same EKF run in memory in this process (target: the
EKF's own speed, see ``bench_ekf.py``). A first run on the shipped example fills numba's disk cache, so no
compilation is timed. The machine has two cores shared with other work: the CPU time of the command and of
each stage is reported next to the wall time, so that a loaded run can be told from a slow one.

Run: ``python benchmarks/bench_io.py`` (prints JSON); ``DRIVEOBS_BENCH_IO_FORMATS=parquet`` runs the Parquet
case only. On a machine shared with other work compare the stages' CPU times: the wall times of a loaded run
say little.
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

import numpy as np

from driveobs.estimation import EKFConfig, run_ekf
from driveobs.machines import get_machine
from driveobs.studies.benchlike import IM_LOG_START, im_bench
from driveobs.studies.estimate import EstimateConfig

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "examples" / "configs" / "im-6.2.toml"
SAMPLES = int(os.environ.get("DRIVEOBS_BENCH_IO_SAMPLES", "10000000"))
#: the formats run (``DRIVEOBS_BENCH_IO_FORMATS=parquet`` runs the Parquet case only)
FORMATS = tuple(f for f in os.environ.get("DRIVEOBS_BENCH_IO_FORMATS", "parquet,csv").split(",") if f)
TS = 5e-5


def estimate_args(recording: Path, mapping: Path, out: Path, window: tuple[float, float]) -> list[str]:
    """The ``driveobs estimate`` command line of the bench-like IM log (the section-6.2 configuration)."""
    return [
        "estimate",
        str(recording),
        "--mapping",
        str(mapping),
        "--machine",
        "im_paper",
        "--config",
        str(CONFIG),
        "--window",
        repr(window[0]),
        repr(window[1]),
        "--out",
        str(out),
    ]


def _command(recording: Path, mapping: Path, out: Path, window: tuple[float, float]) -> dict[str, Any]:
    """Run ``driveobs estimate`` in a fresh process; its wall time, peak memory and summary."""
    args = [sys.executable, "-m", "driveobs.cli", *estimate_args(recording, mapping, out, window)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    stdout = proc.stdout.read().decode() if proc.stdout else ""
    stderr = proc.stderr.read().decode() if proc.stderr else ""
    if status != 0:
        raise RuntimeError(f"driveobs estimate failed ({status}): {stderr.strip()}")
    summary = json.loads((out / "summary.json").read_text())
    return {
        "wall_s": wall,
        "cpu_s": usage.ru_utime + usage.ru_stime,
        "peak_rss_bytes": usage.ru_maxrss * 1024,
        "summary": summary,
        "stdout": stdout.strip(),
    }


def _output_bytes(out: Path, n: int) -> dict[str, int]:
    """Bytes of the output arrays of a run: every float64 column of its Parquet outputs, ``n`` rows each."""
    import pyarrow.parquet as pq

    sizes: dict[str, int] = {}
    for path in sorted(out.rglob("*.parquet")):
        cols = len(pq.read_schema(path).names)
        sizes[str(path.relative_to(out))] = 8 * n * cols
    return sizes


def _ekf_in_memory(n: int = 2_000_000) -> float:
    """Steps per second of the without-speed EKF of the configuration on an in-memory IM recording."""
    cfg_file = EstimateConfig.load(CONFIG)
    spec = next(f for f in cfg_file.filters if f.label == "without-speed")
    model = get_machine("im_paper")
    cfg = EKFConfig(
        Q=list(spec.Q),
        R=list(spec.R),
        P0=list(spec.P0),
        x0=[float(v) for _, v in spec.x0],  # type: ignore[arg-type]
        Ts=spec.Ts,
    )
    t = np.arange(n, dtype=np.float64) * spec.Ts
    w = 2 * np.pi * 8.0
    u = np.column_stack([2.0 * np.cos(w * t), 2.0 * np.sin(w * t)])
    y = np.column_stack([300.0 * np.cos(w * t - 0.3), 300.0 * np.sin(w * t - 0.3)])
    run_ekf(model, t[:1000], u[:1000], y[:1000], cfg)  # compiled (or loaded from the cache) first
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        run_ekf(model, t, u, y, cfg)
        best = min(best, time.perf_counter() - t0)
    return n / best


def run() -> dict[str, Any]:
    n = SAMPLES
    out: dict[str, Any] = {"samples": n, "Ts": TS, "duration_s": n * TS}
    with tempfile.TemporaryDirectory(prefix="driveobs-bench-io-") as tmp:
        d = Path(tmp)
        # warm-up on the shipped example: numba's disk cache is filled, nothing below compiles
        rec_dir = ROOT / "examples" / "recordings"
        _command(rec_dir / "im_bench.h5", rec_dir / "im_bench.toml", d / "warm", (5.0, 12.0))
        t0 = time.perf_counter()
        bench = im_bench((n - 1) * TS, repeat=True)
        out["generate_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        unknown = [f for f in FORMATS if f not in ("parquet", "csv")]
        if unknown:
            raise SystemExit(f"DRIVEOBS_BENCH_IO_FORMATS: unknown format {unknown[0]!r} (parquet, csv)")
        files = bench.write(d, FORMATS)
        out["write_inputs_s"] = time.perf_counter() - t0
        del bench
        mapping = next(f for f in files if f.suffix == ".toml")
        window = (IM_LOG_START, IM_LOG_START + (n - 1) * TS)
        ekf_speed = _ekf_in_memory()
        out["ekf_in_memory_steps_per_s"] = ekf_speed
        for fmt in FORMATS:
            path = d / f"im_bench.{fmt}"
            res = _command(path, mapping, d / f"out_{fmt}", window)
            s = res["summary"]
            sizes = _output_bytes(d / f"out_{fmt}", n)
            total = sum(sizes.values())
            stages = {
                st["stage"]: {
                    "wall_s": round(st["wall_s"], 3),
                    "cpu_s": round(st["cpu_s"], 3),
                    "peak_rss_GB": round((st["peak_rss_bytes"] or 0) / 1e9, 3),
                }
                for st in s["stages"]
            }
            ekf = {k.split(":", 1)[1]: n / v["wall_s"] for k, v in stages.items() if k.startswith("ekf:")}
            target = 20.0 if fmt == "parquet" else 60.0
            out[fmt] = {
                "file_MB": round(path.stat().st_size / 1e6, 1),
                "command_wall_s": round(res["wall_s"], 2),
                "command_cpu_s": round(res["cpu_s"], 2),
                "command_target_s": target,
                "command_within_target": res["wall_s"] < target,
                "peak_rss_GB": round(res["peak_rss_bytes"] / 1e9, 3),
                "output_arrays_GB": round(total / 1e9, 3),
                "peak_over_output_arrays": round(res["peak_rss_bytes"] / total, 2),
                "peak_within_3x": res["peak_rss_bytes"] < 3 * total,
                "stages": stages,
                "ekf_samples_per_s": {k: round(v) for k, v in ekf.items()},
                "ekf_stage_over_in_memory": {k: round(v / ekf_speed, 2) for k, v in ekf.items()},
                "output_arrays_bytes": sizes,
            }
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
