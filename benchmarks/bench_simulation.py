"""Simulated seconds per wall second of the compiled simulation loop on the paper's two studies.

- ``wrsm-standstill-hf`` (section 5.1): appendix WRSM, speed imposed (0 on [0, 2) s, ramp to 100 rad/s on
  [2, 2.5) s, 100 rad/s to 3.5 s, ramp to 0 at 4 s, 0 to 6 s), dq PI to i_d = 2 A, i_q = 15 A and field PI
  to i_f = 4 A, i_f set-point + 0.5 A sin(2 pi 1000 t) on [1, 1.5] and [4.5, 5] s, Ts = 1e-4 s.
- ``im-zero-frequency`` (section 5.2): appendix IM in open loop, V/f voltages with boost whose frequency goes
  from 5 Hz down to 0 (DC) and back, a load-torque step, Ts = 5e-5 s.

The one-time cost (kernel generation or cache load, numba compilation of the loop) is measured separately
by a first short run and excluded from the rate. Each rate is the best of ``repeat`` full runs of
:func:`driveobs.simulation.simulate` (set-up, compiled loop and building the Recording). The accuracy of
the chosen integration step is reported against a run with a 4 times smaller step.

Run ``python benchmarks/bench_simulation.py`` to print the results as JSON.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np

from driveobs.machines import get_machine
from driveobs.recording import Recording
from driveobs.simulation import (
    CurrentPI,
    FieldPI,
    ImposedSpeed,
    Injection,
    InputProfile,
    PiecewiseLinear,
    simulate,
    v_over_f,
)

#: the controller's values of the appendix WRSM (the scenario's, not read from the model)
R_S, R_F, L_D, L_Q, L_F, M_F = 0.01, 6.5, 0.8e-3, 0.7e-3, 850e-3, 5.7e-3


def wrsm_case(substeps: int) -> dict[str, Any]:
    """``simulate`` arguments of the WRSM standstill-HF study."""
    Ts = 1e-4
    speed = PiecewiseLinear.from_points([(0, 0), (2, 0), (2.5, 100), (3.5, 100), (4, 0), (6, 0)])
    w_c = 2 * math.pi * 200  # stator loops: k_p = L w_c, integral zero at w_c / 4
    cur = CurrentPI(
        2.0,
        15.0,
        L_D * w_c,
        L_D * w_c**2 / 4,
        L_Q * w_c,
        L_Q * w_c**2 / 4,
        v_max=100.0,
        decoupling=True,
        L_d=L_D,
        L_q=L_Q,
        M_f=M_F,
    )
    # field loop near the sampling limit (w_c = 0.5/Ts) so that it follows the 1 kHz injection; no voltage
    # limit: 0.5 A at 1 kHz through L_f = 0.85 H takes about 2.7 kV
    fld = FieldPI(4.0, 0.5 * L_F / Ts, 0.5 * R_F / Ts)
    inj = Injection.sine("i_f_ref", 0.5, 1000.0, windows=((1.0, 1.5), (4.5, 5.0)))
    return dict(
        model=get_machine("wrsm"),
        t_end=6.0,
        Ts=Ts,
        substeps=substeps,
        x0={"theta": 0.0},
        drivers=[ImposedSpeed(speed)],
        controllers=[cur, fld],
        injections=[inj],
    )


def im_case(substeps: int) -> dict[str, Any]:
    """``simulate`` arguments of the IM zero-frequency study (open loop)."""
    freq = PiecewiseLinear.from_points([(0, 5), (2, 5), (3, 0), (5, 0), (6, 5), (8, 5)])
    # boost: R_s (2.8 mOhm) times about 320 A of magnetising current -> psi_r of about 0.03 Wb at DC
    src = v_over_f(freq, v_per_hz=0.2, v_boost=0.9)
    load = PiecewiseLinear.from_points([(0, 0), (0.5, 0), (1.0, 2.0), (8, 2.0)])
    return dict(
        model=get_machine("im_plant"),
        t_end=8.0,
        Ts=5e-5,
        substeps=substeps,
        drivers=[src, InputProfile("T_l", load)],
    )


def _rate(case: dict[str, Any], repeat: int) -> dict[str, Any]:
    args = dict(case)
    model = args.pop("model")
    t0 = time.perf_counter()
    simulate(model, **{**args, "t_end": 100 * args["Ts"]})
    first = time.perf_counter() - t0
    best = math.inf
    rec: Recording | None = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        rec = simulate(model, **args)
        best = min(best, time.perf_counter() - t0)
    assert rec is not None
    fine = simulate(model, **{**args, "substeps": 4 * args["substeps"]})
    err = {name: float(np.max(np.abs(rec[name] - fine[name]))) for name in model.state_names}
    return {
        "model": model.name,
        "t_end_s": args["t_end"],
        "Ts_s": args["Ts"],
        "substeps": args["substeps"],
        "samples": len(rec),
        "one_time_s": round(first, 3),
        "wall_s": round(best, 4),
        "sim_s_per_wall_s": round(args["t_end"] / best, 1),
        "max_state_error_vs_4x_finer_step": err,
    }


def run(repeat: int = 3) -> dict[str, Any]:
    """Simulated seconds per wall second of both studies (best of ``repeat``, one-time compile excluded)."""
    return {
        "target_sim_s_per_wall_s": 50.0,
        "wrsm-standstill-hf": _rate(wrsm_case(substeps=2), repeat),
        "im-zero-frequency": _rate(im_case(substeps=1), repeat),
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
