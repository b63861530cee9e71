"""Benchmark: the sensorless closed loops (issue "Sensorless in the loop").

- Simulated seconds per wall second of the closed loop per observer, on the shipped closed-loop scenarios
  (``run_closed_loop``: each observer's loop compiled first, in a warm-up of ten samples, then timed).
- The closed-loop map of the IM (``driveobs map im --kind closed-loop``): 400 operating points per observer
  on the machine's cores (target: within a minute per observer on 2 cores).
- motulator (Aalto) on the same IM drive in the same run, when its separate environment exists
  (``/work/venvs/motulator``, see ``benchmarks/motulator/README.md``; never a dependency of driveobs):
  motulator's 2.2-kW sensorless IM example against driveobs' closed loop of the same machine and tuning
  (``tests/test_motulator_anchor.py``), simulated seconds per wall second of both (target: ours >= 100x).

Run: ``python benchmarks/bench_closedloop.py`` (prints JSON).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
MOTULATOR = Path(os.environ.get("DRIVEOBS_MOTULATOR_VENV", "/work/venvs/motulator")) / "bin" / "python"
SCENARIOS = ("im-sensorless-regeneration", "pmsm-sensorless-standstill", "wrsm-sensorless-start")


def _scenarios() -> dict[str, Any]:
    from driveobs.studies.closedloop import load_closed_loop, run_closed_loop
    from driveobs.studies.scenario import list_scenarios

    out: dict[str, Any] = {}
    for name in SCENARIOS:
        if name not in list_scenarios():
            out[name] = {"missing": "not a shipped scenario"}
            continue
        sc = load_closed_loop(name)
        t0 = time.perf_counter()
        run = run_closed_loop(sc, progress=False)
        runs = {
            label: {
                "compile_s": round(r.timings_s.compile, 2),
                "simulate_s": round(r.timings_s.simulate, 3),
                "simulated_s_per_wall_s": round(r.timings_s.simulated_per_wall_second, 1),
            }
            for label, r in run.summary.runs.items()
        }
        out[name] = {"t_end_s": sc.t_end, "wall_s": round(time.perf_counter() - t0, 1), "runs": runs}
    return out


def _map() -> dict[str, Any]:
    from driveobs.studies.closedloop import load_closed_loop
    from driveobs.studies.maps.closedloop import closed_loop_map, default_closed_loop_envelope

    name = SCENARIOS[0]
    aw, aT = default_closed_loop_envelope(name)
    out: dict[str, Any] = {"points": aw.n * aT.n, "workers": os.cpu_count()}
    for label in [o.label for o in load_closed_loop(name).observers]:
        t0 = time.perf_counter()
        mp = closed_loop_map(name, aw, aT, observers=[label])
        wall = time.perf_counter() - t0
        out[label] = {
            "wall_s": round(wall, 1),
            "within_a_minute": wall < 60.0,
            "lost": int(mp.columns[f"lost_{label}"].sum()),
            "lost_sensored": int(mp.columns["lost_sensored"].sum()),
        }
    return out


def _motulator() -> dict[str, Any]:
    """motulator's IM example and ours on the same machine and tuning, in this run."""
    if not MOTULATOR.exists():
        return {"skipped": f"no motulator environment at {MOTULATOR.parent.parent}"}
    code = (
        "import sys, json; sys.path.insert(0, sys.argv[1]); import export_examples as e; r = e.im_example(); "
        "print(json.dumps({'wall_s': r['wall'], 't_stop': r['info']['t_stop']}))"
    )
    proc = subprocess.run(
        [str(MOTULATOR), "-c", code, str(ROOT / "benchmarks" / "motulator")], capture_output=True, text=True
    )
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "motulator failed"}
    theirs = json.loads(proc.stdout.strip().splitlines()[-1])
    sys.path.insert(0, str(ROOT / "tests"))
    from test_motulator_anchor import IM, example, im_closed_loop

    header, traj, _ = example(IM)
    _, _, run = im_closed_loop(header, float(max(traj["omega_e_ref"])))
    run()  # compiles
    t0 = time.perf_counter()
    rec = run()
    ours = time.perf_counter() - t0
    t_sim = float(rec.t[-1])
    a, b = theirs["t_stop"] / theirs["wall_s"], t_sim / ours
    return {
        "motulator_simulated_s_per_wall_s": round(a, 2),
        "driveobs_simulated_s_per_wall_s": round(b, 1),
        "ratio": round(b / a, 1),
        "target_ratio": 100.0,
    }


def run() -> dict[str, Any]:
    return {"scenarios": _scenarios(), "map_400_points": _map(), "motulator_im": _motulator()}


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
