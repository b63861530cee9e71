"""How accurate each filter's discretised prediction is at the recording's sample time."""

from __future__ import annotations

import numpy as np

from .context import Run
from .summary import PredictionCheck

__all__ = ["EULER_TOLERANCE", "prediction"]

#: the Euler prediction is called biased when its relative error over one time constant, rho Ts / 2, exceeds this
EULER_TOLERANCE = 0.01


def prediction(run: Run, samples: int = 400) -> dict[str, PredictionCheck]:
    """The prediction's accuracy of every filter, and a warning for a biased forward Euler.

    ``rho`` is the largest ``|lambda|`` of ``df/dx`` along the estimate (at ``samples`` evenly spread samples):
    forward Euler's local error is ``(rho Ts)^2 / 2`` per step (for a rotation at ``omega``: an amplitude
    growth of ``(omega Ts)^2 / 2`` and a phase lag of ``(omega Ts)^3 / 3`` per step), about ``rho Ts / 2``
    relative over one time constant (or one radian); RK4's, ``(rho Ts)^5 / 120`` per step, ``(rho Ts)^4 / 120``
    over one time constant."""
    from ...kernels import compile_model

    out: dict[str, PredictionCheck] = {}
    for f in run.filters:
        e = run.estimates[f.spec.label]
        k = compile_model(f.model)
        idx = np.unique(np.linspace(0, e.t.size - 1, min(samples, e.t.size)).astype(np.int64))
        U = np.zeros((idx.size, len(f.model.input_names)))  # the inputs at the samples used only
        for j, name in enumerate(f.model.input_names):
            U[:, j] = run.rec[name][idx]
        rho = 0.0
        for i, u_i in zip(idx, U, strict=True):
            A = k.dfdx(e.x_hat[i], u_i, k.params)
            if np.all(np.isfinite(A)):
                rho = max(rho, float(np.max(np.abs(np.linalg.eigvals(A)))))
        h = rho * f.config.Ts
        out[f.spec.label] = PredictionCheck(
            method=f.config.method,
            rho=rho,
            rho_Ts=h,
            samples=int(idx.size),
            meaning="rho = max |eigenvalue of df/dx| along the estimate",
            euler_error_per_step=h * h / 2,
            euler_error_per_time_constant=h / 2,
            rk4_error_per_step=h**5 / 120,
            rk4_error_per_time_constant=h**4 / 120,
            tolerance_per_time_constant=EULER_TOLERANCE,
        )
        if f.config.method == "euler" and h / 2 > EULER_TOLERANCE:
            run.warnings.append(
                f"filter {f.spec.label!r}: the forward-Euler prediction is biased at Ts = {f.config.Ts:g} s: the "
                f"fastest mode of the model along the estimate is {rho:.4g} rad/s (rho Ts = {h:.3g}), so Euler is "
                f"off by about {100 * h / 2:.2g} % per time constant ((rho Ts)^2/2 = {h * h / 2:.2g} per step; for a "
                f'rotation an amplitude growth of (omega Ts)^2/2 per step); RK4 (method = "rk4") would make it '
                f"{h**4 / 120:.2g} ({h**5 / 120:.2g} per step)"
            )
    return out
