"""An observability monitor inside a drive's control loop (paper sections 3.3-3.4, IPMSM).

A salient PMSM is current-controlled (dq PI with the rotor angle) while its shaft is driven through
standstill. Every sample, :class:`driveobs.ObservabilityMonitor` is updated with the signals the controller
has; when it raises "observability not guaranteed" (``omega = omega_O``: standstill at constant current)
the controller adds a 500 Hz d-axis current injection, which the saliency turns into position information:
the monitor's windowed measure ``sigma_window`` rises and the flag is lowered while the shaft is still at
rest. The injection ends when the machine moves again. ``OUT/monitor_loop.png``.

Run: ``python examples/monitor_control_loop.py OUT [--small]``.
"""

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from driveobs import MonitorConfig, ObservabilityMonitor, get_machine
from driveobs.kernels import compile_model

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("out", type=Path)
parser.add_argument("--small", action="store_true", help="a shorter run (CI)")
args = parser.parse_args()
model, Ts, t_end = get_machine("ipmsm"), 1e-4, (0.8 if args.small else 2.0)
kern, par = compile_model(model), dict(zip(model.parameter_names, model.parameter_array()))
monitor = ObservabilityMonitor(model, MonitorConfig(Ts=Ts, injection_frequency=500.0))
kp, ki = par["L_d"] * 2 * math.pi * 300, par["R_s"] * 2 * math.pi * 300  # current PI, 300 Hz bandwidth
x, integ, injecting, log = np.array([0.0, 5.0, 0.0, 0.0]), np.zeros(2), False, []
for k in range(int(t_end / Ts)):
    t = k * Ts
    x[2] = 60.0 * min(1.0, max(0.0, abs(t - 0.5 * t_end) / (0.15 * t_end) - 0.5))  # shaft: 60 -> 0 -> 60 rad/s
    c, s = math.cos(x[3]), math.sin(x[3])
    i_dq = np.array([c * x[0] + s * x[1], -s * x[0] + c * x[1]])
    ref = np.array([1.0 * math.sin(2 * math.pi * 500.0 * t) if injecting else 0.0, 5.0])
    integ += ki * Ts * (ref - i_dq)
    v_dq = kp * (ref - i_dq) + integ
    u = np.array([c * v_dq[0] - s * v_dq[1], s * v_dq[0] + c * v_dq[1]])
    out = monitor.update(t, dict(zip(model.state_names, x)), dict(zip(model.input_names, u)))
    injecting = monitor.flag or (injecting and x[2] < 5.0)  # inject from the flag until the shaft moves
    log.append(
        (t, x[2], i_dq[0], out["omega_minus_omega_O"], out.get("sigma_window", math.nan), out["flag"], injecting)
    )
    x = kern.step_rk4(x, u, kern.params, Ts)
t, w, i_d, q, sw, flag, inj = np.array(log).T
print(f"flag raised during {np.nansum(flag) * Ts:.3f} s; injection on during {inj.sum() * Ts:.3f} s;", end=" ")
print(f"spans {monitor.spans}")
fig, ax = plt.subplots(4, 1, sharex=True, figsize=(8, 7))
for a, v, label in zip(ax, (w, i_d, sw, flag), ("omega (rad/s)", "i_d (A)", "sigma_window", "flag")):
    a.plot(t, v, lw=0.8)
    a.fill_between(t, 0, 1, where=inj > 0, color="tab:orange", alpha=0.2, transform=a.get_xaxis_transform())
    a.set_ylabel(label)
ax[-1].set_xlabel("t (s); orange: injection on")
args.out.mkdir(parents=True, exist_ok=True)
fig.savefig(args.out / "monitor_loop.png", dpi=110)
print(f"figure -> {args.out / 'monitor_loop.png'}")
