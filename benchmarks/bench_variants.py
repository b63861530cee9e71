"""Benchmark of the structure-keyed caches (issue 10): 1,000 parameter variants of the WRSM monitor.

In a fresh process (nothing derived yet), the appendix WRSM and 999 variants of it with every parameter
scaled by a random factor in [0.8, 1.2] (seeded) are each set up as an :class:`ObservabilityMonitor` and run
over one short simulated recording (the standstill-injection-ramp recording of ``tests/test_monitor.py``,
0.35 s at 10 kHz) with :func:`monitor_recording`. Reported: the set-up time of the first variant (derives
the rotor-frame determinant, the observability vector and their numeric functions) and the mean of the
others (cached on the model's structure, parameter values given as numbers), the run times, the cost of
``Model.with_parameters`` itself (validation of the new model, not part of the set-up), and the cache sizes
at the end (bounded). Target: a variant's set-up well under 1 % of the first.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
N_VARIANTS = 1000
SEED = 2026


def _measure() -> dict[str, object]:
    import numpy as np

    sys.path.insert(0, str(HERE.parent / "tests"))
    from driveobs.machines import get_machine
    from driveobs.monitor import MonitorConfig, ObservabilityMonitor, monitor_recording
    from driveobs.observability import conditions, determinant
    from test_monitor import _wrsm_recording

    rec = _wrsm_recording()
    base = get_machine("wrsm")
    cfg = MonitorConfig(Ts=float(rec.t[1] - rec.t[0]))
    rng = np.random.default_rng(SEED)
    values = base.parameter_values
    t_models: list[float] = []
    setup: list[float] = []
    runs: list[float] = []
    spread: list[float] = []
    for k in range(N_VARIANTS):
        t0 = time.perf_counter()
        model = base if k == 0 else base.with_parameters(**{n: v * rng.uniform(0.8, 1.2) for n, v in values.items()})
        t1 = time.perf_counter()
        ObservabilityMonitor(model, cfg)
        t2 = time.perf_counter()
        res = monitor_recording(rec, model, cfg)
        t3 = time.perf_counter()
        if k:
            t_models.append(t1 - t0)
        setup.append(t2 - t1)
        runs.append(t3 - t2)
        spread.append(float(np.nanmean(res.indicators["psi_Od"])))
    first, rest = setup[0], float(np.mean(setup[1:]))
    return {
        "variants": N_VARIANTS,
        "samples": len(rec),
        "setup_first_s": round(first, 3),
        "setup_variant_mean_s": round(rest, 6),
        "setup_variant_max_s": round(float(np.max(setup[1:])), 6),
        "setup_ratio_percent": round(100 * rest / first, 4),
        "target": "a variant's set-up well under 1 % of the first",
        "run_first_s": round(runs[0], 3),
        "run_variant_mean_s": round(float(np.mean(runs[1:])), 4),
        "with_parameters_mean_s": round(float(np.mean(t_models)), 5),
        "mean_psi_Od_min_max": [round(min(spread), 6), round(max(spread), 6)],
        "cache_entries": {
            "observability_vector": len(conditions._VECTORS),
            "rotor_frame_determinant": len(determinant._ROTOR_DETERMINANTS),
            "bound": conditions.CACHE_SIZE,
        },
    }


def run() -> dict[str, object]:
    """Measured in a fresh process, so that the first variant derives everything."""
    out = subprocess.run([sys.executable, __file__, "--child"], capture_output=True, text=True, check=False)
    if out.returncode != 0:
        return {"error": out.stderr[-4000:]}
    result: dict[str, object] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


if __name__ == "__main__":
    if sys.argv[1:] == ["--child"]:
        print(json.dumps(_measure()))
    else:
        print(json.dumps(run(), indent=2))
