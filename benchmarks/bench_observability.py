"""Benchmark: observability maps and the numeric full-order measure along a recording (issue 4, section 4).

1. A map of one million operating points: the appendix induction machine over a 1000 x 1000 grid of the
   ``(omega_e, T_m)`` plane (:func:`driveobs.studies.maps.im_operating_map`): the rotating steady state solved from the
   model, the paper's indicator, ``Delta_y2``, and the smallest singular value and condition number of the
   full observability matrix (orders 0..5, 12 x 6) at every point. Target: under 2 s. Also reported without
   the numeric measure (indicator, steady state and ``Delta_y2`` only).
2. The full-order numeric measure along a recording of the 6-state IM (:func:`driveobs.observability.measures.
   measures_along`, V/f voltages at 5 Hz, 200 000 samples): Taylor jets of the compiled program, scaling,
   Jacobi SVD, rank, condition number and least observable direction at every sample. Target: at least
   100 000 samples per second. Reported with the input derivatives taken from the signals
   (Savitzky-Golay) and for the measure alone, on one thread and on all of numba's threads.

Times exclude the one-time compilation (a warm-up call first); each figure is the best of a few runs. Run:
``python benchmarks/bench_observability.py`` (prints JSON).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from driveobs.machines import get_machine
from driveobs.observability.measures import input_derivatives, measures_along, measures_at
from driveobs.simulation import simulate, v_over_f
from driveobs.studies.maps import Axis, im_operating_map

MAP_TARGET_S = 2.0
MEASURE_TARGET = 100_000.0


def _best(fn: Callable[[], Any], repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def map_benchmark(n: int = 1000) -> dict[str, Any]:
    """A map of ``n * n`` IM operating points (default one million)."""
    w, T = Axis("omega_e", -100.0, 100.0, n, "rad/s"), Axis("T_m", -100.0, 100.0, n, "N m")
    im_operating_map(omega_e=Axis("omega_e", -100.0, 100.0, 20, "rad/s"), T_m=Axis("T_m", -100.0, 100.0, 20, "N m"))
    full = _best(lambda: im_operating_map(omega_e=w, T_m=T), repeat=2)
    light = _best(lambda: im_operating_map(omega_e=w, T_m=T, numeric=False), repeat=2)
    return {
        "points": n * n,
        "seconds": round(full, 3),
        "points_per_s": round(n * n / full),
        "target_s": MAP_TARGET_S,
        "meets_target": full < MAP_TARGET_S,
        "seconds_without_numeric": round(light, 3),
        "measures": ["indicator", "omega_s", "darctan", "delta_y2", "sigma_min", "sigma_max", "condition", "rank"],
        "threads": numba.get_num_threads(),
    }


def measure_benchmark(n_samples: int = 200_000) -> dict[str, Any]:
    """The full-order measure along an IM recording of ``n_samples`` samples."""
    model = get_machine("im")
    Ts = 5e-5
    rec = simulate(
        model,
        t_end=n_samples * Ts,
        Ts=Ts,
        x0={"T_r": 2.0, "psi_ra": 0.03},
        drivers=[v_over_f(5.0, v_per_hz=0.2, v_boost=0.9)],
    )
    N = len(rec)
    X = np.stack([rec[s] for s in model.state_names], axis=1)
    U = np.stack([rec[s] for s in model.input_names], axis=1)
    UD = input_derivatives(rec.t, U, model.n - 1)
    measures_along(rec.window(0.0, 100 * Ts), model)  # compile / load
    out: dict[str, Any] = {"model": model.name, "states": model.n, "rows": 12, "samples": N}
    for threads in sorted({1, numba.get_num_threads()}):
        along = _best(lambda th=threads: measures_along(rec, model, threads=th))  # type: ignore[misc]
        alone = _best(lambda th=threads: measures_at(model, X, UD, threads=th))  # type: ignore[misc]
        out[f"threads_{threads}"] = {
            "samples_per_s_with_input_derivatives": round(N / along),
            "samples_per_s_measure_only": round(N / alone),
        }
    best = max(v["samples_per_s_with_input_derivatives"] for k, v in out.items() if k.startswith("threads_"))
    out["target_samples_per_s"] = MEASURE_TARGET
    out["meets_target_one_thread"] = out["threads_1"]["samples_per_s_with_input_derivatives"] >= MEASURE_TARGET
    out["meets_target"] = best >= MEASURE_TARGET
    return out


def run(n_map: int = 1000, n_samples: int = 200_000) -> dict[str, Any]:
    """Measure and return the figures (see the module docstring)."""
    return {"map_1M": map_benchmark(n_map), "measure_along_recording": measure_benchmark(n_samples)}


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
