"""``make bench``: every benchmark, one after the other; results printed and written to results/bench.json.

Benchmarks are not tests: they measure this machine (2 cores, shared) and report against the targets
in the issues; nothing here fails a build.
"""

from __future__ import annotations

import importlib
import json
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHES = [
    "bench_paper",
    "bench_simulation",
    "bench_ekf",
    "bench_reproduce",
    "bench_observability",
    "bench_io",
    "bench_compile",
    "bench_engine",
    "bench_variants",
    "bench_codegen",
    "bench_codegen_monitor",
    "bench_sweep",
    "bench_report",
    "bench_closedloop",
]


def main(argv: list[str]) -> int:
    sys.path.insert(0, str(HERE))
    chosen = argv or BENCHES
    out: dict[str, object] = {}
    for name in chosen:
        if not (HERE / f"{name}.py").exists():
            continue
        t0 = time.perf_counter()
        print(f"== {name}", flush=True)
        try:
            res = importlib.import_module(name).run()
        except Exception:  # a broken benchmark is reported, the others still run
            res = {"error": traceback.format_exc()}
        res["wall_s"] = round(time.perf_counter() - t0, 1)
        print(json.dumps(res, indent=2), flush=True)
        out[name] = res
    dest = HERE.parent / "results" / "bench.json"
    dest.parent.mkdir(parents=True, exist_ok=True)
    previous = json.loads(dest.read_text()) if dest.exists() else {}
    previous.update(out)
    dest.write_text(json.dumps(previous, indent=2))
    print(f"written {dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
