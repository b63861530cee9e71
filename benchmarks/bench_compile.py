"""Benchmark: first use of a model, i.e. generating and compiling its kernels and EKF in a fresh cache.

For the paper's induction machine (``im``, 6 states) and the wound-rotor synchronous machine (``wrsm``,
5 states), each case runs in a new Python process with ``DRIVEOBS_CACHE`` pointing at an empty folder and
times, one after the other:

- ``compile_model_s``: :func:`driveobs.kernels.compile_model` (sympy: expand, differentiate, cse, print;
  the module written to the cache and imported);
- ``first_step_s``: the first call of the kernels' RK4 step and its Jacobian (numba compiles them);
- ``ekf_generate_s``: the EKF module of the Euler prediction generated (:func:`driveobs.estimation.ekf.ekf_module`,
  sympy: the unrolled EKF step), written and imported;
- ``first_ekf_s``: the first :func:`driveobs.estimation.run_ekf` with the Euler prediction (numba compiles
  the filter); ``ekf_generate_rk4_s`` and ``first_ekf_rk4_s`` the same with the RK4 prediction (a user
  whose configuration uses one method only pays for that one);
- ``total_s``: all of the above, what a user waits for on the first ``estimate`` of a new model.

Wall times depend on how busy the machine is (``load_average_1min``); the CPU time of each phase
(``cpu_s``, ``total_cpu_s``) varies much less and is the figure to compare between versions.

A second process on the same cache then repeats everything (``warm_total_s``): it must load the compiled
code from numba's cache, not compile again (``warm_numba_misses`` counts numba's cache misses and must
be 0). Also recorded: the size of every generated source file (``source_bytes``).

Run: ``python benchmarks/bench_compile.py`` (prints JSON).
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

MACHINES = ("im", "wrsm")


def _child(machine: str) -> dict[str, Any]:
    """Time the first use of ``machine`` in this process (run in a subprocess by :func:`run`)."""
    t_start, c_start = time.perf_counter(), time.process_time()
    import numpy as np

    from driveobs.estimation import EKFConfig, run_ekf
    from driveobs.estimation.ekf import ekf_module
    from driveobs.kernels import compile_model
    from driveobs.machines import get_machine

    res: dict[str, Any] = {"import_s": time.perf_counter() - t_start}
    cpu: dict[str, float] = {}

    def phase(name: str, fn: Any) -> Any:
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        res[name] = time.perf_counter() - t0
        cpu[name] = time.process_time() - c0
        return out

    model = get_machine(machine)
    k = phase("compile_model_s", lambda: compile_model(model))
    x = np.array([v.nominal for v in model.states], dtype=float)
    u = np.array([v.nominal for v in model.inputs], dtype=float)
    phase("first_step_s", lambda: (k.step_rk4(x, u, k.params, 1e-4), k.jac_rk4(x, u, k.params, 1e-4)))
    mod = ekf_module(k)
    phase("ekf_generate_s", lambda: mod.method_module("euler"))
    n_t, Ts = 200, 1e-4
    t = np.arange(n_t) * Ts
    uu = np.tile(u, (n_t, 1))
    xs = [x]
    for _ in range(n_t - 1):
        xs.append(k.step_rk4(xs[-1], u, k.params, Ts))
    yy = np.array([k.h(xi, k.params) for xi in xs])
    for method in ("euler", "rk4"):
        cfg = EKFConfig(
            Q=np.ones(k.n), R=np.eye(k.ny), P0=np.eye(k.n), x0=x, Ts=Ts, method=method, label=f"bench_{method}"
        )
        if method == "rk4":
            phase("ekf_generate_rk4_s", lambda: mod.method_module("rk4"))
        phase("first_ekf_s" if method == "euler" else "first_ekf_rk4_s", lambda cfg=cfg: run_ekf(k, t, uu, yy, cfg))
    res["total_s"] = time.perf_counter() - t_start
    res["total_cpu_s"] = time.process_time() - c_start
    res["cpu_s"] = {name: round(v, 2) for name, v in cpu.items()}
    res["load_average_1min"] = os.getloadavg()[0]
    dispatchers = [getattr(k.module, n) for n in ("step_rk4", "jac_rk4", "h")]
    dispatchers += [getattr(mod, n) for n in ("ekf_filter_euler", "ekf_filter_rk4")]
    res["numba_misses"] = int(sum(sum(d.stats.cache_misses.values()) for d in dispatchers))
    return {key: round(v, 2) if isinstance(v, float) else v for key, v in res.items()}


def _run_child(machine: str, cache: Path) -> dict[str, Any]:
    env = {**os.environ, "DRIVEOBS_CACHE": str(cache)}
    out = subprocess.run(
        [sys.executable, __file__, "--child", machine], env=env, capture_output=True, text=True, check=True
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def run() -> dict[str, Any]:
    results: dict[str, Any] = {}
    for machine in MACHINES:
        with tempfile.TemporaryDirectory(prefix="driveobs-bench-compile-") as tmp:
            cache = Path(tmp) / "kernels"
            cold = _run_child(machine, cache)
            warm = _run_child(machine, cache)
            cold["warm_total_s"] = warm["total_s"]
            cold["warm_total_cpu_s"] = warm["total_cpu_s"]
            cold["warm_numba_misses"] = warm["numba_misses"]
            cold["source_bytes"] = {
                p.stem.removeprefix("driveobs_").rsplit("_", 1)[0]: p.stat().st_size for p in sorted(cache.glob("*.py"))
            }
            results[machine] = cold
    return results


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        print(json.dumps(_child(sys.argv[2])))
    else:
        print(json.dumps(run(), indent=2))
