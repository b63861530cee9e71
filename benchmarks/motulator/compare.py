"""driveobs against motulator on the exported runs: agreement and simulated seconds per wall second.

Run in driveobs' environment (reads only ``tests/data/motulator/``; motulator itself is not needed)::

    .venv/bin/python benchmarks/motulator/compare.py

motulator's wall time is the one recorded in each file's header by ``export_examples.py`` (its own run of the
example); driveobs' is measured here on the same scenario, after a first run that compiles the loop.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))

from test_motulator_anchor import (
    IM,
    PMSM,
    common_rows,
    example,
    im_closed_loop,
    im_plant_from,
    pmsm_from,
    roles,
    run_open_loop,
)


def timed(fn, repeat: int = 5):  # type: ignore[no-untyped-def]
    fn()  # compile
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def main() -> None:
    for name, build, load_as_state in ((IM, im_plant_from, False), (PMSM, pmsm_from, True)):
        header, traj, volt = example(name)
        plant = build(header)
        rec, wall = timed(
            lambda plant=plant, header=header, volt=volt, state=load_as_state: run_open_loop(
                plant, header, volt, load="T_l", load_as_state=state
            )
        )
        rows, k = common_rows(header, traj, rec)
        ia, ib = roles(plant).stator
        i_scale = float(np.max(np.hypot(traj["i_sa"][rows], traj["i_sb"][rows])))
        e_i = max(float(np.max(np.abs(np.asarray(rec[n])[k] - traj[n][rows]))) for n in (ia, ib)) / i_scale
        w = np.asarray(rec[roles(plant).speed])[k]
        e_w = float(np.max(np.abs(w - traj["omega_e"][rows])) / np.max(np.abs(traj["omega_e"][rows])))
        t_sim = float(np.asarray(rec["t"])[-1])
        print(
            f"{name}: open loop over {t_sim:.2f} s: max current error {100 * e_i:.3f} % of peak, speed "
            f"{100 * e_w:.4f} %; driveobs {t_sim / wall:.0f} sim s/wall s, motulator "
            f"{header['simulated_s_per_wall_s']:.2f} (closed loop, {header['wall_time_s']:.2f} s for "
            f"{header['t_stop']} s)"
        )

    header, traj, _ = example(IM)
    plant, _, run = im_closed_loop(header, float(np.max(traj["omega_e_ref"])))
    rec, wall = timed(run)
    rows, k = common_rows(header, traj, rec)
    w = np.asarray(rec[roles(plant).speed])[k]
    e_w = float(np.max(np.abs(w - traj["omega_e"][rows])) / np.max(traj["omega_e_ref"]))
    print(
        f"{IM}: sensorless closed loop (EKF, RK4) over {header['t_stop']} s: driveobs {header['t_stop'] / wall:.0f} "
        f"sim s/wall s, motulator {header['simulated_s_per_wall_s']:.2f}; largest speed difference "
        f"{100 * e_w:.1f} % of the reference (the speed controllers differ: 1-DOF against 2-DOF PI)"
    )


if __name__ == "__main__":
    main()
