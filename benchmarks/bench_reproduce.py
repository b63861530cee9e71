"""Benchmark: the first and the second wall time of ``driveobs reproduce all``.

Both runs are separate processes (``python -m driveobs.cli reproduce all --out DIR --quiet``), as a user
would start them. The first gets a fresh, empty ``DRIVEOBS_CACHE``, so it generates and numba-compiles the
kernels, simulation loops and EKF modules of every model; the second reuses that cache and only loads the
compiled code. The difference is the one-time compilation cost. (Functions compiled with ``cache=True``
inside the driveobs package itself, such as the PI controller laws, keep their cache in the package's
``__pycache__`` and are not reset; they take a few seconds at most.)

Each run also reports the scenario's own stage times from its ``summary.json`` (simulation, EKFs,
indicators, figures).

Run: ``python benchmarks/bench_reproduce.py`` (prints JSON).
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


def _reproduce_all(out: Path, cache: Path) -> float:
    env = dict(os.environ, DRIVEOBS_CACHE=str(cache))
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "driveobs.cli", "reproduce", "all", "--out", str(out), "--quiet"],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"driveobs reproduce all failed ({proc.returncode}): {proc.stderr.strip()}")
    return wall


def _stages(out: Path) -> dict[str, Any]:
    stages: dict[str, Any] = {}
    for summary in sorted(out.glob("*/summary.json")):
        data = json.loads(summary.read_text(encoding="utf-8"))
        t = data.get("timings_s", {})
        stages[data["scenario"]] = {
            k: (round(v, 3) if isinstance(v, float) else {kk: round(vv, 3) for kk, vv in v.items()})
            for k, v in t.items()
        }
    return stages


def run() -> dict[str, Any]:
    """First (fresh compile cache) and second (warm cache) wall time of ``driveobs reproduce all``, s."""
    with tempfile.TemporaryDirectory(prefix="driveobs-bench-") as tmp:
        root = Path(tmp)
        cache = root / "cache"
        cache.mkdir()
        first = _reproduce_all(root / "first", cache)
        second = _reproduce_all(root / "second", cache)
        return {
            "command": "driveobs reproduce all --quiet",
            "first_wall_s": round(first, 2),
            "second_wall_s": round(second, 2),
            "one_time_compile_s": round(first - second, 2),
            "stages_first_s": _stages(root / "first"),
            "stages_second_s": _stages(root / "second"),
        }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
